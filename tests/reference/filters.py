"""The estimator's filter algebra as numba kernels: written out, no allocation.

One four-state filter per DOF, ``[p, v, d, b]``: position or angle ``p`` (m, rad), its
earth-frame rate ``v`` (m/s, rad/s), the acceleration the nominal model does not explain
``d`` (m/s², rad/s²) and, for x, y, z, the accelerometer's bias in that earth axis ``b``
(m/s²). The process model is ``p̈ = a_m + d`` with ``a_m`` the acceleration the nominal
model gives for the commanded wrench (:func:`controller.kinematics.nominal_accel_nb`),
``d`` and ``b`` random walks. Measurements are scalar: ``p`` (pressure-depth, position
fix, angle), ``v`` (board rates) and ``a_m + d + b`` (accelerometer). Also: the kernels of
the attitude algebra, and the extrapolation of every filter to the loop time. Pure
functions of their arrays.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.kinematics import STATUS_OK, jacobian_into_nb, nominal_accel_nb

_model_accel_nb = nominal_accel_nb  # the estimator's process model (controller.kinematics)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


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


# ---------------------------------------------------------------------------------------
# the four-state model-based filter [p, v, d, b] (one per DOF, rows of X (6, 4), P (6, 4, 4))
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _kf4_init_nb(
    X: FloatArray,
    P: FloatArray,
    i: int,
    p: float,
    v: float,
    var_p: float,
    var_v: float,
    var_d: float,
    var_b: float,
) -> None:
    """(Re)start filter ``i`` at ``p``, ``v``; ``d`` = 0; ``b`` kept (a sensor property)."""
    X[i, 0] = p
    X[i, 1] = v
    X[i, 2] = 0.0
    for r in range(4):
        for c in range(4):
            P[i, r, c] = 0.0
    P[i, 0, 0] = var_p
    P[i, 1, 1] = var_v
    P[i, 2, 2] = var_d
    P[i, 3, 3] = var_b


@njit(cache=True)
def _kf4_predict_nb(
    X: FloatArray,
    P: FloatArray,
    i: int,
    dt: float,
    a_m: float,
    q_v: float,
    q_d: float,
    q_b: float,
) -> None:
    """Predict filter ``i`` by ``dt`` (s) with the model acceleration ``a_m`` held.

    ``p̈ = a_m + d + w_v``, ``ḋ = w_d``, ``ḃ = w_b``; ``q_*`` are the white noises' PSDs.
    Q is the exact discretisation of the three noises through the chain.
    """
    if dt <= 0.0:
        return
    u = a_m + X[i, 2]
    dt2 = dt * dt
    dt3 = dt2 * dt
    X[i, 0] += X[i, 1] * dt + 0.5 * u * dt2
    X[i, 1] += u * dt
    # P = F P Fᵀ, F = [[1, dt, dt²/2, 0], [0, 1, dt, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    h = 0.5 * dt2
    # rows: T = F P
    for c in range(4):
        P[i, 0, c] = P[i, 0, c] + dt * P[i, 1, c] + h * P[i, 2, c]
        P[i, 1, c] = P[i, 1, c] + dt * P[i, 2, c]
    # columns: P = T Fᵀ
    for r in range(4):
        P[i, r, 0] = P[i, r, 0] + dt * P[i, r, 1] + h * P[i, r, 2]
        P[i, r, 1] = P[i, r, 1] + dt * P[i, r, 2]
    P[i, 0, 0] += q_v * dt3 / 3.0 + q_d * dt3 * dt2 / 20.0
    P[i, 0, 1] += q_v * dt2 / 2.0 + q_d * dt2 * dt2 / 8.0
    P[i, 1, 1] += q_v * dt + q_d * dt3 / 3.0
    P[i, 0, 2] += q_d * dt3 / 6.0
    P[i, 1, 2] += q_d * dt2 / 2.0
    P[i, 2, 2] += q_d * dt
    P[i, 3, 3] += q_b * dt
    P[i, 1, 0] = P[i, 0, 1]
    P[i, 2, 0] = P[i, 0, 2]
    P[i, 2, 1] = P[i, 1, 2]


@njit(cache=True)
def _kf4_update_nb(
    X: FloatArray,
    P: FloatArray,
    i: int,
    h0: float,
    h1: float,
    h2: float,
    h3: float,
    y: float,
    y_const: float,
    r: float,
) -> float:
    """Scalar update of filter ``i`` with ``y = h·x + y_const + noise(r)``; returns the
    innovation."""
    ph0 = P[i, 0, 0] * h0 + P[i, 0, 1] * h1 + P[i, 0, 2] * h2 + P[i, 0, 3] * h3
    ph1 = P[i, 1, 0] * h0 + P[i, 1, 1] * h1 + P[i, 1, 2] * h2 + P[i, 1, 3] * h3
    ph2 = P[i, 2, 0] * h0 + P[i, 2, 1] * h1 + P[i, 2, 2] * h2 + P[i, 2, 3] * h3
    ph3 = P[i, 3, 0] * h0 + P[i, 3, 1] * h1 + P[i, 3, 2] * h2 + P[i, 3, 3] * h3
    s = h0 * ph0 + h1 * ph1 + h2 * ph2 + h3 * ph3 + r
    if not s > 0.0:
        return 0.0
    nu = y - (h0 * X[i, 0] + h1 * X[i, 1] + h2 * X[i, 2] + h3 * X[i, 3] + y_const)
    k0 = ph0 / s
    k1 = ph1 / s
    k2 = ph2 / s
    k3 = ph3 / s
    X[i, 0] += k0 * nu
    X[i, 1] += k1 * nu
    X[i, 2] += k2 * nu
    X[i, 3] += k3 * nu
    # P -= K (P h)ᵀ, then symmetrise against round-off
    for c in range(4):
        pc = ph0 if c == 0 else (ph1 if c == 1 else (ph2 if c == 2 else ph3))
        P[i, 0, c] -= k0 * pc
        P[i, 1, c] -= k1 * pc
        P[i, 2, c] -= k2 * pc
        P[i, 3, c] -= k3 * pc
    for a in range(4):
        for b in range(a + 1, 4):
            m = 0.5 * (P[i, a, b] + P[i, b, a])
            P[i, a, b] = m
            P[i, b, a] = m
    return nu


@njit(cache=True)
def _extrapolate4_nb(
    t: float,
    valid: BoolArray,
    t_f: FloatArray,
    X: FloatArray,
    a_m: FloatArray,
    eta: FloatArray,
    eta_dot: FloatArray,
) -> None:
    """``eta``/``eta_dot`` = the filter means predicted to ``t`` with ``p̈ = a_m + d``;
    invalid DOF hold their value with zero rate."""
    for i in range(6):
        if valid[i]:
            dt = t - t_f[i]
            if dt < 0.0:
                dt = 0.0
            u = a_m[i] + X[i, 2]
            eta[i] = X[i, 0] + X[i, 1] * dt + 0.5 * u * dt * dt
            eta_dot[i] = X[i, 1] + u * dt
        else:
            eta[i] = X[i, 0]
            eta_dot[i] = 0.0
