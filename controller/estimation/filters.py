"""The estimator's filter algebra as numba kernels: written out, no allocation.

Constant-rate ``[angle, rate]`` filters (also used for x, y), the depth filter ``[z, ż, b_a]``
and the extrapolation of every filter to the loop time. Pure functions of their arrays.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.kinematics import STATUS_OK, jacobian_into_nb

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]




@njit(cache=True)
def _cr_predict_nb(X: FloatArray, P: FloatArray, i: int, dt: float, q: float) -> None:
    """Constant-rate model ``[angle, rate]`` of filter ``i``: predict by ``dt`` (s)."""
    if dt <= 0.0:
        return
    X[i, 0] += X[i, 1] * dt
    p00 = P[i, 0, 0]
    p01 = P[i, 0, 1]
    p11 = P[i, 1, 1]
    dt2 = dt * dt
    n00 = p00 + 2.0 * dt * p01 + dt2 * p11 + q * dt2 * dt / 3.0
    n01 = p01 + dt * p11 + q * dt2 / 2.0
    P[i, 0, 0] = n00
    P[i, 0, 1] = n01
    P[i, 1, 0] = n01
    P[i, 1, 1] = p11 + q * dt


@njit(cache=True)
def _cr_update_nb(X: FloatArray, P: FloatArray, i: int, k: int, z: float, r: float) -> None:
    """Scalar update of filter ``i`` with a direct measurement ``z`` of state ``k``."""
    s = P[i, k, k] + r
    k0 = P[i, 0, k] / s
    k1 = P[i, 1, k] / s
    nu = z - X[i, k]
    X[i, 0] += k0 * nu
    X[i, 1] += k1 * nu
    pk0 = P[i, k, 0]
    pk1 = P[i, k, 1]
    P[i, 0, 0] -= k0 * pk0
    P[i, 0, 1] -= k0 * pk1
    P[i, 1, 0] = P[i, 0, 1]
    P[i, 1, 1] -= k1 * pk1


@njit(cache=True)
def _cr_init_nb(
    X: FloatArray, P: FloatArray, i: int, value: float, rate: float, r: float, r_rate: float
) -> None:
    X[i, 0] = value
    X[i, 1] = rate
    P[i, 0, 0] = r
    P[i, 0, 1] = 0.0
    P[i, 1, 0] = 0.0
    P[i, 1, 1] = r_rate


@njit(cache=True)
def _depth_predict_nb(
    x: FloatArray,
    P: FloatArray,
    F: FloatArray,
    Tmp: FloatArray,
    dt: float,
    accel_on: bool,
    a_z: float,
    q_a: float,
    q_b: float,
    q_cv: float,
) -> None:
    """Predict the depth filter ``[z, ż, b]`` by ``dt`` (s).

    With the accelerometer (``accel_on``): ``z̈ = a_z − b + n_a``, ``ḃ = n_b``; without it:
    ``z̈ = n_cv`` and ``ḃ = n_b`` (the bias is then decoupled from z, ż).
    Q is the exact discretisation of the white noises.
    """
    if dt <= 0.0:
        return
    dt2 = dt * dt
    dt3 = dt2 * dt
    for i in range(3):
        for j in range(3):
            F[i, j] = 1.0 if i == j else 0.0
    F[0, 1] = dt
    if accel_on:
        u = a_z - x[2]
        x[0] += x[1] * dt + 0.5 * u * dt2
        x[1] += u * dt
        F[0, 2] = -0.5 * dt2
        F[1, 2] = -dt
        q = q_a
    else:
        x[0] += x[1] * dt
        q = q_cv
    # Tmp = F P
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += F[i, k] * P[k, j]
            Tmp[i, j] = acc
    # P = Tmp Fᵀ + Q
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += Tmp[i, k] * F[j, k]
            P[i, j] = acc
    P[0, 0] += q * dt3 / 3.0
    P[0, 1] += q * dt2 / 2.0
    P[1, 0] += q * dt2 / 2.0
    P[1, 1] += q * dt
    if accel_on:
        # bias random walk seen through the double integrator
        dt4 = dt3 * dt
        P[0, 0] += q_b * dt4 * dt / 20.0
        P[0, 1] += q_b * dt4 / 8.0
        P[1, 0] += q_b * dt4 / 8.0
        P[0, 2] -= q_b * dt3 / 6.0
        P[2, 0] -= q_b * dt3 / 6.0
        P[1, 1] += q_b * dt3 / 3.0
        P[1, 2] -= q_b * dt2 / 2.0
        P[2, 1] -= q_b * dt2 / 2.0
    P[2, 2] += q_b * dt


@njit(cache=True)
def _depth_update_nb(x: FloatArray, P: FloatArray, z: float, r: float) -> None:
    """Scalar update of the depth filter with a pressure-depth ``z`` (m), variance ``r``."""
    s = P[0, 0] + r
    nu = z - x[0]
    k0 = P[0, 0] / s
    k1 = P[1, 0] / s
    k2 = P[2, 0] / s
    x[0] += k0 * nu
    x[1] += k1 * nu
    x[2] += k2 * nu
    p0 = (P[0, 0], P[0, 1], P[0, 2])
    for j in range(3):
        P[0, j] -= k0 * p0[j]
        P[1, j] -= k1 * p0[j]
        P[2, j] -= k2 * p0[j]
    # keep P symmetric against round-off
    for i in range(3):
        for j in range(i + 1, 3):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m


@njit(cache=True)
def _euler_rates_nb(
    phi: float, theta: float, pqr: FloatArray, J: FloatArray, out: FloatArray
) -> int:
    """``out = T(φ, θ) @ [p, q, r]`` via ``kinematics.jacobian_into_nb``; STATUS_* code."""
    status = jacobian_into_nb(phi, theta, 0.0, J)
    if status != STATUS_OK:
        return status
    for i in range(3):
        out[i] = J[3 + i, 3] * pqr[0] + J[3 + i, 4] * pqr[1] + J[3 + i, 5] * pqr[2]
    return STATUS_OK


@njit(cache=True)
def _accel_ned_nb(
    phi: float, theta: float, psi: float, f: FloatArray, g: float, J: FloatArray, out: FloatArray
) -> None:
    """``out = R(φ, θ, ψ) f + [0, 0, g]`` (m/s², NED) via ``kinematics.jacobian_into_nb``."""
    jacobian_into_nb(phi, theta, psi, J)  # R is defined for every angle; T's status ignored
    for i in range(3):
        out[i] = J[i, 0] * f[0] + J[i, 1] * f[1] + J[i, 2] * f[2]
    out[2] += g


@njit(cache=True)
def _extrapolate_nb(
    t: float,
    valid: BoolArray,
    t_depth: float,
    xd: FloatArray,
    accel_on: bool,
    a_z: float,
    t_ang: FloatArray,
    Xa: FloatArray,
    t_pos: float,
    Xp: FloatArray,
    board_on: bool,
    pqr: FloatArray,
    J: FloatArray,
    scratch: FloatArray,
    eta: FloatArray,
    eta_dot: FloatArray,
) -> bool:
    """Fill ``eta``/``eta_dot`` with the filter means predicted to ``t``.

    Invalid DOF hold their filter value with zero rate. Returns True when the Euler rates
    came from the board's angular rates.
    """
    # x, y
    for i in range(2):
        if valid[i]:
            dt = max(t - t_pos, 0.0)
            eta[i] = Xp[i, 0] + Xp[i, 1] * dt
            eta_dot[i] = Xp[i, 1]
        else:
            eta[i] = Xp[i, 0]
            eta_dot[i] = 0.0
    # z
    if valid[2]:
        dt = max(t - t_depth, 0.0)
        if accel_on:
            u = a_z - xd[2]
            eta[2] = xd[0] + xd[1] * dt + 0.5 * u * dt * dt
            eta_dot[2] = xd[1] + u * dt
        else:
            eta[2] = xd[0] + xd[1] * dt
            eta_dot[2] = xd[1]
    else:
        eta[2] = xd[0]
        eta_dot[2] = 0.0
    # angles
    for i in range(3):
        if valid[3 + i]:
            dt = max(t - t_ang[i], 0.0)
            eta[3 + i] = Xa[i, 0] + Xa[i, 1] * dt
            eta_dot[3 + i] = Xa[i, 1]
        else:
            eta[3 + i] = Xa[i, 0]
            eta_dot[3 + i] = 0.0
    used = False
    if board_on and _euler_rates_nb(eta[3], eta[4], pqr, J, scratch) == STATUS_OK:
        used = True
        for i in range(3):
            if valid[3 + i]:
                eta_dot[3 + i] = scratch[i]
    return used
