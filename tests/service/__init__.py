"""Tests of the control-service groundwork: estimation, references, modes."""
