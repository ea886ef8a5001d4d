"""The estimator's whole sample path as numba kernels: one compiled call per sample.

:class:`~controller.estimation.estimator.StateEstimator` keeps every piece of its state in
the arrays of an :data:`EstimatorState` tuple and each ``on_*`` / ``estimate`` call is one
call of a kernel here, which does the bookkeeping (admission, range and freeze checks,
counters, staleness, restarts) and the filter algebra (:mod:`controller.estimation.filters`)
without leaving compiled code. The batch simulator (:mod:`hil_sim.batch`) calls the same
kernels from its episode kernel, so a campaign runs the service's estimator, not a copy.

The arithmetic and the order of operations are the Python estimator's as it was before it
was compiled (``tests/reference/estimator_py.py``; a test feeds both the same streams).

State tuple ``E = (F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring)``:

* ``F`` float64 (F_SIZE,): scalars, ``F_*`` (configuration and state);
* ``N`` int64 (N_SIZE,): integer scalars, ``N_*``;
* ``S`` float64 (6, S_SIZE): per source ``S_*`` (timeout, last accepted time, freeze check);
* ``Q`` int64 (6, Q_SIZE): per source flags ``Q_*`` (seen, last rejected, frozen, repeats);
* ``C`` int64 (6, 6): counters ``[Source, Counter]``;
* ``raw`` float64 (6, 4): the last accepted sample per source ``[t, v1, v2, v3]``;
* ``X`` (6, 4), ``P`` (6, 4, 4), ``t_f`` (6,), ``init`` bool (6,): the ``[p, v, d, b]``
  filters, one per DOF;
* ``Mo`` float64 (MO_SIZE, 6): the process model's rows ``MO_*`` (commanded and delivered
  wrench, model acceleration, nominal M and D, process noises, scratch);
* ``J`` (6, 6) scratch; ``v3`` (3, 3): accel in NED, the board's p, q, r, scratch;
* ``ring`` (2, SURFACE_RING): accepted pressure samples' times and values.

Output tuple ``O = (eta, eta_dot, valid, ostat)``: ``ostat`` int64 (8,) holds the six
sources' status codes (``ST_*``), then ``accel_fused`` and ``rates_from_board``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.config.estimation import SURFACE_RING, EstimatorConfig
from controller.estimation.filters import (
    _accel_ned_nb,
    _euler_rates_nb,
    _extrapolate4_nb,
    _kf4_init_nb,
    _kf4_predict_nb,
    _kf4_update_nb,
    _model_accel_nb,
)
from controller.estimation.health import Counter, Source
from controller.kinematics import STATUS_OK

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# F: float scalars
(F_T_CMD, F_LAG, F_BIAS_PSI, F_LAST_HEADING, F_YAW, F_SURFACE, F_RHO_G, F_R_DEPTH, F_R_ATT,
 F_R_HEAD, F_R_RATE, F_R_POS, F_R_ACC_Z, F_R_ACC_XY, F_V0, F_D0, F_B0, F_Q_V_KIN,
 F_FROZEN_AFTER, F_ROLL_LIM, F_PITCH_LIM, F_RATE_LIM, F_ACCEL_LIM, F_POS_LIM, F_P_MIN, F_P_MAX,
 F_TEMP_MIN, F_TEMP_MAX, F_DEPTH_RESET, F_GRAVITY, F_LAST_JUMP, F_SIZE) = range(32)  # fmt: skip
# N: integer scalars
N_HAS_MODEL, N_ACCEL_USABLE, N_RING_I, N_COMMANDS, N_DEPTH_RESETS, N_SIZE = range(6)
# S: per-source floats
S_TIMEOUT, S_LAST_GOOD, S_SAME_SINCE, S_V0, S_V1, S_V2, S_SIZE = range(7)
# Q: per-source integers
Q_SEEN, Q_REJECTED, Q_FROZEN, Q_REPEATS, Q_SIZE = range(5)
# Mo: process-model rows
(MO_TAU_CMD, MO_TAU_EFF, MO_A_M, MO_MASS, MO_D_LIN, MO_D_QUAD, MO_Q_V, MO_Q_D, MO_Q_B,
 MO_SCRATCH, MO_ETA, MO_ETA_DOT, MO_SIZE) = range(13)  # fmt: skip
# v3 rows
V3_ACCEL_NED, V3_PQR, V3_SCRATCH = range(3)
# status codes (ostat[0:6]); ostat[6] accel_fused, ostat[7] rates_from_board
ST_OK, ST_STALE, ST_OUT_OF_RANGE, ST_FROZEN, ST_NEVER_SEEN = range(5)
O_ACCEL_FUSED, O_RATES_FROM_BOARD, O_SIZE = 6, 7, 8

# sample kinds of :func:`est_sample_nb` (= Source)
K_PRESSURE, K_ATTITUDE, K_HEADING, K_ACCEL, K_RATES, K_POSITION = range(6)
assert tuple(Source) == (K_PRESSURE, K_ATTITUDE, K_HEADING, K_ACCEL, K_RATES, K_POSITION)

_HEADING_TOL_RAD = 1e-6  # slack on the (−π, π] check of compass headings (rad)

_PR, _AT, _HD, _AC, _RT, _PS = (int(s) for s in Source)
_RECEIVED, _ACCEPTED, _OOR, _NONFINITE, _OOO, _FRZ = (int(c) for c in Counter)
_X, _Y, _Z, _ROLL, _PITCH, _YAW = range(6)

EstimatorState = tuple[FloatArray, IntArray, FloatArray, IntArray, IntArray, FloatArray,
                       FloatArray, FloatArray, FloatArray, BoolArray, FloatArray, FloatArray,
                       FloatArray, FloatArray]  # fmt: skip
EstimatorOut = tuple[FloatArray, FloatArray, BoolArray, IntArray, FloatArray]


def new_state(cfg: EstimatorConfig, mass: FloatArray | None, d_lin: FloatArray | None,
              d_quad: FloatArray | None, lag_s: float) -> EstimatorState:  # fmt: skip
    """The state arrays of a fresh estimator; ``mass is None``: no process model."""
    n = len(Source)
    F = np.zeros(F_SIZE)
    N = np.zeros(N_SIZE, dtype=np.int64)
    S = np.zeros((n, S_SIZE))
    Q = np.zeros((n, Q_SIZE), dtype=np.int64)
    C = np.zeros((n, len(Counter)), dtype=np.int64)
    raw = np.full((n, 4), np.nan)
    X = np.zeros((6, 4))
    P = np.zeros((6, 4, 4))
    t_f = np.full(6, -math.inf)
    init = np.zeros(6, dtype=np.bool_)
    Mo = np.zeros((MO_SIZE, 6))
    J = np.zeros((6, 6))
    v3 = np.zeros((3, 3))
    v3[V3_ACCEL_NED] = np.nan
    ring = np.full((2, SURFACE_RING), np.nan)
    S[:, S_TIMEOUT] = (cfg.pressure_timeout_s, cfg.attitude_timeout_s, cfg.heading_timeout_s,
                       cfg.accel_timeout_s, cfg.rates_timeout_s,
                       cfg.position_timeout_s)  # fmt: skip
    S[:, S_LAST_GOOD] = -math.inf
    S[:, S_SAME_SINCE] = -math.inf
    S[:, S_V0:S_V2 + 1] = np.nan
    has_model = mass is not None and cfg.command_model
    N[N_HAS_MODEL] = int(has_model)
    if mass is not None and d_lin is not None and d_quad is not None:
        Mo[MO_MASS], Mo[MO_D_LIN], Mo[MO_D_QUAD] = mass, d_lin, d_quad
    F[F_T_CMD] = -math.inf
    F[F_LAG] = lag_s
    F[F_SURFACE] = cfg.surface_pressure_Pa
    rho_g = cfg.water_density_kg_m3 * cfg.gravity_m_s2
    F[F_RHO_G] = rho_g
    F[F_R_DEPTH] = (cfg.pressure_noise_Pa / rho_g) ** 2
    F[F_R_ATT] = cfg.attitude_noise_rad**2
    F[F_R_HEAD] = cfg.heading_noise_rad**2
    F[F_R_RATE] = cfg.rates_noise_rad_s**2
    F[F_R_POS] = cfg.position_noise_m**2
    F[F_R_ACC_Z] = cfg.accel_noise_m_s2**2
    tilt = cfg.gravity_m_s2 * cfg.accel_tilt_noise_rad  # m/s² of g through a tilt error
    F[F_R_ACC_XY] = cfg.accel_noise_m_s2**2 + tilt**2
    F[F_V0] = cfg.initial_rate_sigma**2
    F[F_D0] = cfg.disturbance_initial_sigma**2
    F[F_B0] = cfg.accel_bias_initial_sigma_m_s2**2
    F[F_Q_V_KIN] = cfg.kinematic_angle_accel_density_rad_s2_rtHz**2
    F[F_FROZEN_AFTER] = cfg.frozen_after_s
    F[F_ROLL_LIM], F[F_PITCH_LIM] = cfg.roll_limit_rad, cfg.pitch_limit_rad
    F[F_RATE_LIM], F[F_ACCEL_LIM] = cfg.rate_limit_rad_s, cfg.accel_limit_m_s2
    F[F_POS_LIM] = cfg.position_limit_m
    F[F_P_MIN], F[F_P_MAX] = cfg.pressure_min_Pa, cfg.pressure_max_Pa
    F[F_TEMP_MIN], F[F_TEMP_MAX] = cfg.temperature_min_C, cfg.temperature_max_C
    F[F_DEPTH_RESET] = cfg.depth_reset_innovation_m
    F[F_GRAVITY] = cfg.gravity_m_s2
    q_lin, q_ang = cfg.translation_accel_density_m_s2_rtHz, cfg.angle_accel_density_rad_s2_rtHz
    if not has_model:
        q_ang = cfg.kinematic_angle_accel_density_rad_s2_rtHz
    Mo[MO_Q_V] = [q_lin**2] * 3 + [q_ang**2] * 3
    Mo[MO_Q_D] = ([cfg.translation_disturbance_density_m_s3_rtHz**2] * 3
                  + [cfg.angle_disturbance_density_rad_s3_rtHz**2] * 3)  # fmt: skip
    Mo[MO_Q_B] = [cfg.accel_bias_density_m_s3_rtHz**2] * 3 + [0.0] * 3
    return (F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring)


def new_output() -> EstimatorOut:
    """The output arrays ``(eta, eta_dot, valid, ostat, disturbance)``."""
    return (np.zeros(6), np.zeros(6), np.zeros(6, dtype=np.bool_),
            np.full(O_SIZE, ST_NEVER_SEEN, dtype=np.int64), np.zeros(6))  # fmt: skip


# ------------------------------------------------------------------------ bookkeeping


@njit(cache=True, inline="always")
def _wrap_to_pi(a: float) -> float:
    """:func:`controller.kinematics.wrap_to_pi`, compiled (the same operations)."""
    w = np.fmod(a + math.pi, 2.0 * math.pi)  # C fmod, as math.fmod (numba lacks it)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


@njit(cache=True, inline="always")
def _admit(S: FloatArray, Q: IntArray, C: IntArray, s: int, t: float) -> bool:
    C[s, _RECEIVED] += 1
    Q[s, Q_SEEN] = 1
    if not math.isfinite(t):
        C[s, _NONFINITE] += 1
        Q[s, Q_REJECTED] = 1
        return False
    if t < S[s, S_LAST_GOOD]:
        C[s, _OOO] += 1
        return False
    return True


@njit(cache=True, inline="always")
def _reject(Q: IntArray, C: IntArray, s: int, counter: int) -> bool:
    C[s, counter] += 1
    Q[s, Q_REJECTED] = 1
    Q[s, Q_FROZEN] = 1 if counter == _FRZ else 0
    return False


@njit(cache=True, inline="always")
def _frozen(F: FloatArray, S: FloatArray, Q: IntArray, s: int, t: float, v0: float, v1: float,
            v2: float) -> bool:  # fmt: skip
    """True when the stream has repeated one value exactly for ``frozen_after_s``."""
    limit = F[F_FROZEN_AFTER]
    if limit <= 0.0:
        return False
    if S[s, S_V0] == v0 and S[s, S_V1] == v1 and S[s, S_V2] == v2:
        Q[s, Q_REPEATS] += 1
    else:
        S[s, S_V0], S[s, S_V1], S[s, S_V2] = v0, v1, v2
        Q[s, Q_REPEATS] = 0
        S[s, S_SAME_SINCE] = t
    return Q[s, Q_REPEATS] >= 2 and t - S[s, S_SAME_SINCE] >= limit


@njit(cache=True, inline="always")
def _accept(S: FloatArray, Q: IntArray, C: IntArray, s: int, t: float) -> bool:
    """Count an accepted sample; True when the source (re)starts (never or stale)."""
    restart = t - S[s, S_LAST_GOOD] > S[s, S_TIMEOUT]
    C[s, _ACCEPTED] += 1
    S[s, S_LAST_GOOD] = t
    Q[s, Q_REJECTED] = 0
    Q[s, Q_FROZEN] = 0
    return restart


@njit(cache=True, inline="always")
def _is_ok(S: FloatArray, s: int, t: float) -> bool:
    return t - S[s, S_LAST_GOOD] <= S[s, S_TIMEOUT]


@njit(cache=True, inline="always")
def _angle_at(X: FloatArray, t_f: FloatArray, Mo: FloatArray, i: int, t: float) -> float:
    """Filter ``3 + i``'s angle predicted to ``t`` (s) without changing it (not backwards)."""
    a_m = Mo[MO_A_M]
    k = 3 + i
    dt = max(t - t_f[k], 0.0)
    u = a_m[k] + X[k, 2]
    return X[k, 0] + X[k, 1] * dt + 0.5 * u * dt * dt


@njit(cache=True, inline="always")
def _angle_like(X: FloatArray, t_f: FloatArray, Mo: FloatArray, i: int, t: float) -> float:
    """Filter ``i``'s position at ``t`` (s), forwards or backwards, without changing it."""
    a_m = Mo[MO_A_M]
    dt = t - t_f[i]
    u = a_m[i] + X[i, 2]
    return X[i, 0] + X[i, 1] * dt + 0.5 * u * dt * dt


# ------------------------------------------------------------------------ filter plumbing


@njit(cache=True, inline="always")
def _advance(F: FloatArray, S: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
             Mo: FloatArray, i: int, t: float) -> None:  # fmt: skip
    """Predict filter ``i`` to ``t`` (s) if ``t`` is ahead of it."""
    dt = t - t_f[i]
    if dt > 0.0:
        q_v = Mo[MO_Q_V, i]
        if i >= 3 and not _is_ok(S, _RT, t):
            q_v = F[F_Q_V_KIN]
        _kf4_predict_nb(X, P, i, dt, Mo[MO_A_M, i], q_v, Mo[MO_Q_D, i], Mo[MO_Q_B, i])
        t_f[i] = t


@njit(cache=True, inline="always")
def _start(F: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray, init: BoolArray, i: int,
           t: float, p: float, v: float, var_p: float, var_v: float) -> None:  # fmt: skip
    var_b = F[F_B0] if i < 3 and not init[i] else P[i, 3, 3]
    _kf4_init_nb(X, P, i, p, v, var_p, var_v, F[F_D0], var_b)
    if i >= 3:
        P[i, 3, 3] = 0.0  # angles have no accelerometer bias
        X[i, 3] = 0.0
    t_f[i] = t
    init[i] = True


@njit(cache=True, inline="always")
def _measure(F: FloatArray, S: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
             Mo: FloatArray, i: int, t: float, kind: int, y: float, r: float) -> float:  # fmt: skip
    """Fuse ``y`` taken at ``t`` (s) into filter ``i``: ``kind`` 0 = position/angle,
    1 = rate, 2 = acceleration. A sample older than the filter is compared with the
    filter's state extrapolated back to its time. Returns the innovation."""
    lag = t_f[i] - t
    if lag <= 0.0:
        _advance(F, S, X, P, t_f, Mo, i, t)
        lag = 0.0
    a = Mo[MO_A_M, i]
    if kind == 0:  # p(t) = p − v Δ + ½ (a_m + d) Δ²
        return _kf4_update_nb(X, P, i, 1.0, -lag, 0.5 * lag * lag, 0.0, y, 0.5 * a * lag * lag, r)
    if kind == 1:  # v(t) = v − (a_m + d) Δ
        return _kf4_update_nb(X, P, i, 0.0, 1.0, -lag, 0.0, y, -a * lag, r)
    return _kf4_update_nb(X, P, i, 0.0, 0.0, 1.0, 1.0, y, a, r)  # a_m + d + b


@njit(cache=True, inline="always")
def _board_euler_rates(X: FloatArray, t_f: FloatArray, init: BoolArray, Mo: FloatArray,
                       J: FloatArray, v3: FloatArray, t: float) -> None:  # fmt: skip
    """``v3[SCRATCH]`` = T(φ, θ)[p, q, r] of the last board rates at the angles at ``t``
    (zeros if T is singular or the attitude unknown)."""
    e = v3[V3_SCRATCH]
    e[:] = 0.0
    if init[_ROLL] and init[_PITCH]:
        phi, theta = _angle_at(X, t_f, Mo, 0, t), _angle_at(X, t_f, Mo, 1, t)
        if _euler_rates_nb(phi, theta, v3[V3_PQR], J, e) != STATUS_OK:
            e[:] = 0.0


@njit(cache=True, inline="always")
def _angle_sample(F: FloatArray, S: FloatArray, raw: FloatArray, X: FloatArray, P: FloatArray,
                  t_f: FloatArray, init: BoolArray, Mo: FloatArray, J: FloatArray,
                  v3: FloatArray, i: int, t: float, value: float, r: float,
                  restart: bool) -> None:  # fmt: skip
    if restart or not init[i]:
        rate = 0.0
        if _is_ok(S, _RT, t) and math.isfinite(raw[_RT, 0]):
            _board_euler_rates(X, t_f, init, Mo, J, v3, t)
            rate = v3[V3_SCRATCH, i - 3]
        _start(F, X, P, t_f, init, i, t, value, rate, r, F[F_V0])
        return
    _measure(F, S, X, P, t_f, Mo, i, t, 0, value, r)


# ------------------------------------------------------------------------ inputs


@njit(cache=True)
def est_command_nb(E: EstimatorState, t: float, tau_body: FloatArray) -> bool:  # fmt: skip
    """:func:`est_command_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_command_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, tau_body)


@njit(cache=True, inline="always")
def est_command_flat(F: FloatArray, N: IntArray, S: FloatArray, _Q: IntArray, _C: IntArray,
                     _raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                     init: BoolArray, Mo: FloatArray, J: FloatArray, _v3: FloatArray,
                     _ring: FloatArray, t: float, tau_body: FloatArray) -> bool:  # fmt: skip
    """:meth:`StateEstimator.on_command`: the body wrench (N, N·m) commanded at ``t`` (s)."""
    if N[N_HAS_MODEL] == 0 or not math.isfinite(t) or t < F[F_T_CMD]:
        return False
    for i in range(6):
        if init[i]:
            _advance(F, S, X, P, t_f, Mo, i, t)
    cmd, eff = Mo[MO_TAU_CMD], Mo[MO_TAU_EFF]
    if math.isfinite(F[F_T_CMD]):
        dt = t - F[F_T_CMD]
        lag = F[F_LAG]
        alpha = 1.0 - math.exp(-dt / lag) if lag > 0.0 else 1.0
        for i in range(6):
            eff[i] += (cmd[i] - eff[i]) * alpha
    for i in range(6):
        v = tau_body[i]
        cmd[i] = v if math.isfinite(v) else 0.0
    F[F_T_CMD] = t
    N[N_COMMANDS] += 1
    eta, eta_dot = Mo[MO_ETA], Mo[MO_ETA_DOT]
    for i in range(6):
        eta[i] = X[i, 0] if init[i] else 0.0
        eta_dot[i] = X[i, 1] if init[i] else 0.0
    a_m = Mo[MO_A_M]
    if _model_accel_nb(eta, eta_dot, eff, Mo[MO_MASS], Mo[MO_D_LIN], Mo[MO_D_QUAD], J,
                       Mo[MO_SCRATCH], a_m) != STATUS_OK:  # fmt: skip
        a_m[:] = 0.0
    return True


@njit(cache=True)
def est_pressure_nb(E: EstimatorState, t: float,
                   pressure_Pa: float, temperature_C: float) -> bool:  # fmt: skip
    """:func:`est_pressure_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_pressure_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t,
                             pressure_Pa, temperature_C)


@njit(cache=True, inline="always")
def est_pressure_flat(F: FloatArray, N: IntArray, S: FloatArray, Q: IntArray, C: IntArray,
                      raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                      init: BoolArray, Mo: FloatArray, _J: FloatArray, _v3: FloatArray,
                      ring: FloatArray, t: float, pressure_Pa: float,
                      temperature_C: float) -> bool:  # fmt: skip
    """:meth:`StateEstimator.on_pressure`. A depth-filter restart on an implausible jump
    counts in ``N[N_DEPTH_RESETS]`` with the jump in ``F[F_LAST_JUMP]`` (m)."""
    s = _PR
    if not _admit(S, Q, C, s, t):
        return False
    if not (math.isfinite(pressure_Pa) and math.isfinite(temperature_C)):
        return _reject(Q, C, s, _NONFINITE)
    if not (F[F_P_MIN] <= pressure_Pa <= F[F_P_MAX]
            and F[F_TEMP_MIN] <= temperature_C <= F[F_TEMP_MAX]):  # fmt: skip
        return _reject(Q, C, s, _OOR)
    if _frozen(F, S, Q, s, t, pressure_Pa, 0.0, 0.0):
        return _reject(Q, C, s, _FRZ)
    restart = _accept(S, Q, C, s, t)
    z = (pressure_Pa - F[F_SURFACE]) / F[F_RHO_G]
    raw[s, 0], raw[s, 1], raw[s, 2], raw[s, 3] = t, pressure_Pa, temperature_C, z
    k = N[N_RING_I] % SURFACE_RING
    ring[0, k] = t
    ring[1, k] = pressure_Pa
    N[N_RING_I] += 1
    jump = z - _angle_like(X, t_f, Mo, _Z, t) if init[_Z] else 0.0
    if not restart and abs(jump) > F[F_DEPTH_RESET]:
        N[N_DEPTH_RESETS] += 1
        F[F_LAST_JUMP] = jump
        restart = True
    if restart or not init[_Z]:
        _start(F, X, P, t_f, init, _Z, t, z, 0.0, F[F_R_DEPTH], F[F_V0])
        return True
    _measure(F, S, X, P, t_f, Mo, _Z, t, 0, z, F[F_R_DEPTH])
    return True


@njit(cache=True)
def est_attitude_nb(E: EstimatorState, t: float, roll_rad: float,
                    pitch_rad: float) -> bool:  # fmt: skip
    """:func:`est_attitude_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_attitude_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t,
                             roll_rad, pitch_rad)


@njit(cache=True, inline="always")
def est_attitude_flat(F: FloatArray, _N: IntArray, S: FloatArray, Q: IntArray, C: IntArray,
                      raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                      init: BoolArray, Mo: FloatArray, J: FloatArray, v3: FloatArray,
                      _ring: FloatArray, t: float, roll_rad: float,
                      pitch_rad: float) -> bool:  # fmt: skip
    """:meth:`StateEstimator.on_attitude`."""
    s = _AT
    if not _admit(S, Q, C, s, t):
        return False
    if not (math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
        return _reject(Q, C, s, _NONFINITE)
    if abs(roll_rad) > F[F_ROLL_LIM] or abs(pitch_rad) > F[F_PITCH_LIM]:
        return _reject(Q, C, s, _OOR)
    if _frozen(F, S, Q, s, t, roll_rad, pitch_rad, 0.0):
        return _reject(Q, C, s, _FRZ)
    restart = _accept(S, Q, C, s, t)
    raw[s, 0], raw[s, 1], raw[s, 2] = t, roll_rad, pitch_rad
    _angle_sample(F, S, raw, X, P, t_f, init, Mo, J, v3, _ROLL, t, roll_rad, F[F_R_ATT], restart)
    _angle_sample(F, S, raw, X, P, t_f, init, Mo, J, v3, _PITCH, t, pitch_rad, F[F_R_ATT], restart)
    return True


@njit(cache=True)
def est_heading_nb(E: EstimatorState, t: float, heading_rad: float) -> bool:  # fmt: skip
    """:func:`est_heading_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_heading_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, heading_rad)


@njit(cache=True, inline="always")
def est_heading_flat(F: FloatArray, _N: IntArray, S: FloatArray, Q: IntArray, C: IntArray,
                     raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                     init: BoolArray, Mo: FloatArray, J: FloatArray, v3: FloatArray,
                     _ring: FloatArray, t: float, heading_rad: float) -> bool:  # fmt: skip
    """:meth:`StateEstimator.on_heading`: a heading in (−π, π], unwrapped into ψ."""
    s = _HD
    if not _admit(S, Q, C, s, t):
        return False
    if not math.isfinite(heading_rad):
        return _reject(Q, C, s, _NONFINITE)
    if abs(heading_rad) > math.pi + _HEADING_TOL_RAD:
        return _reject(Q, C, s, _OOR)
    first = C[s, _ACCEPTED] == 0
    if _frozen(F, S, Q, s, t, heading_rad, 0.0, 0.0):
        return _reject(Q, C, s, _FRZ)
    restart = _accept(S, Q, C, s, t)
    if first:
        F[F_YAW] = heading_rad
    else:
        F[F_YAW] += _wrap_to_pi(heading_rad - F[F_LAST_HEADING])
    F[F_LAST_HEADING] = heading_rad
    raw[s, 0], raw[s, 1], raw[s, 2] = t, heading_rad, F[F_YAW]
    _angle_sample(F, S, raw, X, P, t_f, init, Mo, J, v3, _YAW, t, F[F_YAW], F[F_R_HEAD], restart)
    return True


@njit(cache=True)
def est_rates_nb(E: EstimatorState, t: float,
                   p_rad_s: float, q_rad_s: float, r_rad_s: float) -> bool:  # fmt: skip
    """:func:`est_rates_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_rates_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, p_rad_s,
                          q_rad_s, r_rad_s)


@njit(cache=True, inline="always")
def est_rates_flat(F: FloatArray, _N: IntArray, S: FloatArray, Q: IntArray, C: IntArray,
                   raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                   init: BoolArray, Mo: FloatArray, J: FloatArray, v3: FloatArray,
                   _ring: FloatArray, t: float, p_rad_s: float, q_rad_s: float,
                   r_rad_s: float) -> bool:  # fmt: skip
    """:meth:`StateEstimator.on_angular_rate`: body rates p, q, r (rad/s)."""
    s = _RT
    if not _admit(S, Q, C, s, t):
        return False
    if not (math.isfinite(p_rad_s) and math.isfinite(q_rad_s) and math.isfinite(r_rad_s)):
        return _reject(Q, C, s, _NONFINITE)
    lim = F[F_RATE_LIM]
    if abs(p_rad_s) > lim or abs(q_rad_s) > lim or abs(r_rad_s) > lim:
        return _reject(Q, C, s, _OOR)
    if _frozen(F, S, Q, s, t, p_rad_s, q_rad_s, r_rad_s):
        return _reject(Q, C, s, _FRZ)
    _accept(S, Q, C, s, t)
    raw[s, 0], raw[s, 1], raw[s, 2], raw[s, 3] = t, p_rad_s, q_rad_s, r_rad_s
    pqr = v3[V3_PQR]
    pqr[0], pqr[1], pqr[2] = p_rad_s, q_rad_s, r_rad_s
    if not _is_ok(S, _AT, t):
        return True
    phi, theta = _angle_at(X, t_f, Mo, 0, t), _angle_at(X, t_f, Mo, 1, t)
    e = v3[V3_SCRATCH]
    if _euler_rates_nb(phi, theta, pqr, J, e) != STATUS_OK:
        return True
    e0, e1, e2 = e[0], e[1], e[2]
    r = F[F_R_RATE]
    if init[_ROLL] and _is_ok(S, _AT, t):
        _measure(F, S, X, P, t_f, Mo, _ROLL, t, 1, e0, r)
    if init[_PITCH] and _is_ok(S, _AT, t):
        _measure(F, S, X, P, t_f, Mo, _PITCH, t, 1, e1, r)
    if init[_YAW] and _is_ok(S, _HD, t):
        _measure(F, S, X, P, t_f, Mo, _YAW, t, 1, e2, r)
    return True


@njit(cache=True, inline="always")
def _rotate_bias(F: FloatArray, X: FloatArray, P: FloatArray, init: BoolArray, psi: float) -> None:
    """The accelerometer's bias is fixed in the body: when the vehicle turns, its earth
    x, y components turn with it (the x and y filters' ``b`` and their variances)."""
    d = psi - F[F_BIAS_PSI]
    F[F_BIAS_PSI] = psi
    if d == 0.0 or not (init[_X] and init[_Y]):
        return
    c, s = math.cos(d), math.sin(d)
    bx, by = X[_X, 3], X[_Y, 3]
    X[_X, 3] = c * bx - s * by
    X[_Y, 3] = s * bx + c * by
    px, py = P[_X, 3, 3], P[_Y, 3, 3]
    P[_X, 3, 3] = c * c * px + s * s * py
    P[_Y, 3, 3] = s * s * px + c * c * py


@njit(cache=True)
def est_accel_nb(E: EstimatorState, t: float, ax: float, ay: float, az: float) -> bool:  # fmt: skip
    """:func:`est_accel_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_accel_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, ax, ay, az)


@njit(cache=True, inline="always")
def est_accel_flat(F: FloatArray, N: IntArray, S: FloatArray, Q: IntArray, C: IntArray,
                   raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                   init: BoolArray, Mo: FloatArray, J: FloatArray, v3: FloatArray,
                   _ring: FloatArray, t: float, ax: float, ay: float,
                   az: float) -> bool:  # fmt: skip
    """:meth:`StateEstimator.on_accel`: specific force (m/s², body, gravity included)."""
    s = _AC
    if not _admit(S, Q, C, s, t):
        return False
    if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
        return _reject(Q, C, s, _NONFINITE)
    lim = F[F_ACCEL_LIM]
    if abs(ax) > lim or abs(ay) > lim or abs(az) > lim:
        return _reject(Q, C, s, _OOR)
    if _frozen(F, S, Q, s, t, ax, ay, az):
        return _reject(Q, C, s, _FRZ)
    _accept(S, Q, C, s, t)
    raw[s, 0], raw[s, 1], raw[s, 2], raw[s, 3] = t, ax, ay, az
    a = v3[V3_ACCEL_NED]
    if not _is_ok(S, _AT, t):
        a[:] = math.nan
        N[N_ACCEL_USABLE] = 0
        return True
    heading_ok = _is_ok(S, _HD, t)
    psi = _angle_at(X, t_f, Mo, 2, t) if heading_ok else 0.0
    _accel_ned_nb(_angle_at(X, t_f, Mo, 0, t), _angle_at(X, t_f, Mo, 1, t), psi, raw[s, 1:],
                  F[F_GRAVITY], J, a)  # fmt: skip
    if not heading_ok:
        a[0] = math.nan
        a[1] = math.nan
    N[N_ACCEL_USABLE] = 1
    if init[_Z] and _is_ok(S, _PR, t):
        _measure(F, S, X, P, t_f, Mo, _Z, t, 2, a[2], F[F_R_ACC_Z])
    if heading_ok and _is_ok(S, _PS, t):
        _rotate_bias(F, X, P, init, X[_YAW, 0])
        if init[_X]:
            _measure(F, S, X, P, t_f, Mo, _X, t, 2, a[0], F[F_R_ACC_XY])
        if init[_Y]:
            _measure(F, S, X, P, t_f, Mo, _Y, t, 2, a[1], F[F_R_ACC_XY])
    return True


@njit(cache=True)
def est_position_nb(E: EstimatorState, t: float, x_m: float, y_m: float) -> bool:  # fmt: skip
    """:func:`est_position_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_position_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, x_m, y_m)


@njit(cache=True, inline="always")
def est_position_flat(F: FloatArray, _N: IntArray, S: FloatArray, Q: IntArray, C: IntArray,
                      raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                      init: BoolArray, Mo: FloatArray, _J: FloatArray, _v3: FloatArray,
                      _ring: FloatArray, t: float, x_m: float, y_m: float) -> bool:  # fmt: skip
    """:meth:`StateEstimator.on_position`: NED x, y (m) from a DVL/USBL."""
    s = _PS
    if not _admit(S, Q, C, s, t):
        return False
    if not (math.isfinite(x_m) and math.isfinite(y_m)):
        return _reject(Q, C, s, _NONFINITE)
    lim = F[F_POS_LIM]
    if abs(x_m) > lim or abs(y_m) > lim:
        return _reject(Q, C, s, _OOR)
    if _frozen(F, S, Q, s, t, x_m, y_m, 0.0):
        return _reject(Q, C, s, _FRZ)
    restart = _accept(S, Q, C, s, t)
    raw[s, 0], raw[s, 1], raw[s, 2] = t, x_m, y_m
    r = F[F_R_POS]
    if restart or not init[_X]:
        _start(F, X, P, t_f, init, _X, t, x_m, 0.0, r, F[F_V0])
    else:
        _measure(F, S, X, P, t_f, Mo, _X, t, 0, x_m, r)
    if restart or not init[_Y]:
        _start(F, X, P, t_f, init, _Y, t, y_m, 0.0, r, F[F_V0])
    else:
        _measure(F, S, X, P, t_f, Mo, _Y, t, 0, y_m, r)
    return True


@njit(cache=True, inline="always")
def est_sample_flat(F: FloatArray, N: IntArray, S: FloatArray, Q: IntArray, C: IntArray,
                    raw: FloatArray, X: FloatArray, P: FloatArray, t_f: FloatArray,
                    init: BoolArray, Mo: FloatArray, J: FloatArray, v3: FloatArray,
                    ring: FloatArray, kind: int, t: float, a: float, b: float,
                    c: float) -> bool:  # fmt: skip
    """One sample of source ``kind`` (``K_*``) at ``t`` (s): pressure (Pa, °C), attitude
    (φ, θ), heading (rad, true, (−π, π]), accel (f, m/s²), rates (p, q, r), position
    (x, y, m). Returns True when accepted."""
    if kind == K_PRESSURE:
        return est_pressure_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, a, b)
    if kind == K_ATTITUDE:
        return est_attitude_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, a, b)
    if kind == K_HEADING:
        return est_heading_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, a)
    if kind == K_ACCEL:
        return est_accel_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, a, b, c)
    if kind == K_RATES:
        return est_rates_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, a, b, c)
    if kind == K_POSITION:
        return est_position_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, t, a, b)
    return False


@njit(cache=True)
def est_sample_nb(E: EstimatorState, kind: int, t: float, a: float, b: float, c: float) -> bool:
    """:func:`est_sample_flat` on the state tuple."""
    F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring = E
    return est_sample_flat(F, N, S, Q, C, raw, X, P, t_f, init, Mo, J, v3, ring, kind, t, a, b, c)


# ------------------------------------------------------------------------ output


@njit(cache=True, inline="always")
def est_estimate_flat(N: IntArray, S: FloatArray, Q: IntArray, X: FloatArray, t_f: FloatArray,
                      init: BoolArray, Mo: FloatArray, eta: FloatArray, eta_dot: FloatArray,
                      v: BoolArray, st: IntArray, dist: FloatArray,
                      t: float) -> None:  # fmt: skip
    """:meth:`StateEstimator.estimate`: the state at loop time ``t`` (s) into the outputs;
    ``dist`` the filters' ``d`` (0 on an invalid DOF)."""
    for s in range(6):
        if Q[s, Q_SEEN] == 0:
            st[s] = ST_NEVER_SEEN
        elif Q[s, Q_FROZEN] != 0:
            st[s] = ST_FROZEN
        elif t - S[s, S_LAST_GOOD] <= S[s, S_TIMEOUT]:
            st[s] = ST_OK
        elif Q[s, Q_REJECTED] != 0:
            st[s] = ST_OUT_OF_RANGE
        else:
            st[s] = ST_STALE
    att = st[_AT] == ST_OK
    pos = st[_PS] == ST_OK
    v[0] = pos
    v[1] = pos
    v[2] = st[_PR] == ST_OK
    v[3] = att
    v[4] = att
    v[5] = st[_HD] == ST_OK
    accel_on = N[N_ACCEL_USABLE] != 0 and st[_AC] == ST_OK
    st[O_ACCEL_FUSED] = 1 if accel_on and v[2] else 0
    for i in range(6):
        if not init[i]:
            v[i] = False
    _extrapolate4_nb(t, v, t_f, X, Mo[MO_A_M], eta, eta_dot)
    for i in range(6):
        dist[i] = X[i, 2] if v[i] else 0.0
    st[O_RATES_FROM_BOARD] = 1 if att and st[_RT] == ST_OK else 0


@njit(cache=True)
def est_estimate_nb(E: EstimatorState, O: EstimatorOut, t: float) -> None:
    """:func:`est_estimate_flat` on the state and output tuples."""
    est_estimate_flat(E[1], E[2], E[3], E[6], E[8], E[9], E[10], O[0], O[1], O[2], O[3], O[4],
                      t)  # fmt: skip


def warm_estimator_kernels(cfg: EstimatorConfig) -> None:
    """Compile (or load from the cache) every kernel here, on a throwaway state."""
    E = new_state(cfg, np.ones(6), np.ones(6), np.ones(6), 0.1)
    O = new_output()
    for k in range(6):
        est_sample_nb(E, k, 0.0, 0.0, 0.0, 0.0)
    est_command_nb(E, 0.0, np.zeros(6))
    est_estimate_nb(E, O, 0.0)
