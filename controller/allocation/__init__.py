"""Allocation: a body-frame wrench to thruster forces and propeller speeds."""

from controller.allocation.allocator import ThrustAllocator

__all__ = ["ThrustAllocator"]
