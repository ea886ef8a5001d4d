"""Supervision: modes, arming, failsafes and what the drivers report."""
