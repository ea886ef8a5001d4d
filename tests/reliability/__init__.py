"""Reliability campaign (issue #8): fuzzing, the fault matrix, config corpus, soak."""
