"""Degree-of-freedom names and order, shared by every module.

Earth frame η = [x, y, z, roll φ, pitch θ, yaw ψ] (NED, z down; m, rad); body frame
ν = [surge u, sway v, heave w, p, q, r] (m/s, rad/s).
"""

DOF_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
N_DOF = 6
