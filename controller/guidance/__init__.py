"""Guidance: what the vehicle is asked to follow (references, setpoints)."""
