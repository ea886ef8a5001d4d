"""Tests of the plant model: kinematics, dynamics, integrator, disturbances."""
