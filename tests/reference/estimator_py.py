"""State estimation for the control service: η and η̇ from the board's sensor streams.

The estimator is pure: it never reads a clock and does no I/O. Every input carries its
own timestamp ``t`` (s, host monotonic clock, as stamped by the service when the frame
arrived) and :meth:`StateEstimator.estimate` is asked for the state at the loop time.
It knows nothing of the board protocol (``firmware_iface``): the service maps frames to
the ``on_*`` methods.

Conventions (as :mod:`controller.kinematics`): ``eta = [x, y, z, phi, theta, psi]``, NED,
z down (m, rad); ``eta_dot`` is the earth-frame rate (m/s, rad/s). Body frame x forward,
y starboard, z down.

What is estimated, and from what
--------------------------------

One four-state Kalman filter per DOF, ``[p, v, d, b]`` (:mod:`controller.estimation.filters`):
``p̈ = a_m + d``, where ``a_m`` is the acceleration the **nominal model** (``M``, ``D`` of
the vehicle file, :class:`NominalModel`) gives for the body wrench the service commanded
(:meth:`StateEstimator.on_command`, through the rotors' first-order lag), ``d`` what the
model does not explain (disturbance, model error; a random walk) and ``b`` the
accelerometer's bias in that earth axis (x, y, z only; a random walk, turned with the
vehicle's yaw since the bias is fixed in the body).

=====  ==========================================  =======================================
DOF    measurements of ``p``                       of ``v`` / of ``a_m + d + b``
=====  ==========================================  =======================================
x, y   position fix (DVL/USBL), latency handled    accelerometer ``(R f + g)_x,y`` when
                                                   attitude and heading are valid
z      pressure: ``z = (P - P_surface)/(rho g)``   accelerometer ``(R f + g)_z`` when the
                                                   attitude is valid
φ, θ   attitude samples                            board rates ``T(φ, θ)[p, q, r]``
ψ      compass heading, unwrapped                  as φ, θ
=====  ==========================================  =======================================

Without a model (or before the first command) ``a_m = 0``: a kinematic filter in which
``d`` carries the whole acceleration.

Accelerometer sign convention. ``on_accel`` takes the *specific force* ``f`` in the body
frame (m/s², gravity included), the quantity an accelerometer measures:
``f = R(Θ)ᵀ (a − g_n)`` with ``g_n = [0, 0, g]`` in NED (gravity points down, +z). At rest
and level the accelerometer therefore reads ``f = (0, 0, −g)``. The earth-frame kinematic
acceleration is ``a = R(Θ) f + [0, 0, g]``, whose third component is the vertical
acceleration (m/s², positive = accelerating downwards, i.e. ``z̈``). A board whose
accelerometer reads ``+g`` at rest (z-up sensor frame) must be converted by the service.
Its horizontal components carry ``g`` times the attitude error; their variance says so
(``accel_tilt_noise_rad``).

Validity. Each source has a staleness timeout and range checks (see
:class:`EstimatorConfig`). A sample that is non-finite, out of range, or older than the
previous accepted sample of its source is rejected and counted (:class:`Counter`) and
never enters a filter. A DOF is valid when the source it needs is :attr:`SourceStatus.OK`
at the asked time: depth needs pressure, roll/pitch need attitude, yaw needs heading, x/y
need position. When a stream resumes after being stale its filter restarts from the new
sample (rates from zero, or from the board's rates once they arrive).

Time handling. Filters are advanced to each sample's and each command's time; a sample
stamped earlier than its filter's time (a USBL fix 0.1 s old, a pressure sample's 5 ms)
is compared with the filter's state extrapolated back to the sample's time.
:meth:`~StateEstimator.estimate` extrapolates the filter means to the loop time without
changing the filters (so asking twice is harmless).
Invalid DOF hold their last filter value with zero rate (0 if never seen): never NaN, the
caller must use ``valid``.

Hot path. ``estimate(t)`` and ``on_command`` allocate nothing: they fill preallocated
arrays (the :class:`EstimatorOutput` returned every time is the same object) with numba
kernels.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt

from controller.config.estimation import (
    SURFACE_RING,
    EstimatorConfig,
)
from controller.config.vehicle import VehicleConfig
from controller.dof import DOF_NAMES
from controller.estimation.filters import (
    _accel_ned_nb,
    _euler_rates_nb,
    _extrapolate4_nb,
    _kf4_init_nb,
    _kf4_predict_nb,
    _kf4_update_nb,
    _model_accel_nb,
)
from controller.estimation.health import Counter, Source, SourceStatus
from controller.kinematics import STATUS_OK, wrap_to_pi

__all__ = [
    "EstimatorOutput",
    "StateEstimator",
    "SurfaceCaptureError",
]

log = logging.getLogger("rov.estimation")

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


_HEADING_TOL_RAD = 1e-6  # slack on the (−π, π] check of compass headings (rad)


class SurfaceCaptureError(ValueError):
    """The surface pressure cannot be captured (too few samples, spread, implausible)."""


class EstimatorOutput:
    """The estimate at one time. Preallocated once; :meth:`StateEstimator.estimate` refills it.

    Attributes:
        t: time of the estimate (s).
        eta: ``[x, y, z, φ, θ, ψ]`` (m, rad), shape (6,). ψ is continuous (unwrapped), it
            may leave (−π, π].
        eta_dot: earth-frame rates (m/s, rad/s), shape (6,).
        valid: per-DOF validity (bool, shape (6,)) of both ``eta`` and ``eta_dot``.
        status: per-source :class:`SourceStatus`, indexed by :class:`Source`.
        rates_from_board: the board's rates are fresh and fused into φ̇, θ̇, ψ̇.
        accel_fused: the vertical acceleration is fused into the depth filter at ``t``.
        counters: int64 (6, 6), ``counters[Source, Counter]`` (a view, live).
        raw: float64 (6, 4), the last *accepted* sample per source ``[t, v1, v2, v3]``
            (a view, live; NaN until the first one): pressure ``[t, P_Pa, T_C, z_m]``,
            attitude ``[t, φ, θ, nan]``, heading ``[t, heading, ψ unwrapped, nan]``, accel
            ``[t, fx, fy, fz]``, rates ``[t, p, q, r]``, position ``[t, x, y, nan]``.
        specific_force: last accepted ``f`` (m/s², body), shape (3,) (view of ``raw``).
        accel_ned: ``R f + [0, 0, g]`` at the last accel sample (m/s², NED), shape (3,);
            NaN where the needed angles were invalid then.
        surface_pressure_Pa: the surface pressure in use (Pa).
    """

    __slots__ = (
        "accel_fused",
        "accel_ned",
        "counters",
        "eta",
        "eta_dot",
        "rates_from_board",
        "raw",
        "specific_force",
        "status",
        "surface_pressure_Pa",
        "t",
        "valid",
    )

    def __init__(self, counters: npt.NDArray[np.int64], raw: FloatArray, accel_ned: FloatArray):
        self.t = math.nan
        self.eta: FloatArray = np.zeros(6)
        self.eta_dot: FloatArray = np.zeros(6)
        self.valid: BoolArray = np.zeros(6, dtype=np.bool_)
        self.status: list[SourceStatus] = [SourceStatus.NEVER_SEEN] * len(Source)
        self.rates_from_board = False
        self.accel_fused = False
        self.counters = counters
        self.raw = raw
        self.specific_force: FloatArray = raw[Source.ACCEL, 1:]
        self.accel_ned = accel_ned
        self.surface_pressure_Pa = math.nan


_OK = SourceStatus.OK
_STALE = SourceStatus.STALE
_OOR = SourceStatus.OUT_OF_RANGE
_FROZEN = SourceStatus.FROZEN
_NEVER = SourceStatus.NEVER_SEEN


class NominalModel:
    """What the estimator knows of the vehicle: the nominal ``M`` (diagonal) and ``D`` of
    ``config/ariana-i.toml`` and the rotors' time constant (the commanded wrench reaches the
    water through it).

    Args:
        mass_diag: ``M_ii`` (kg, kg·m²), (6,).
        damping_linear: (N·s/m, N·m·s/rad), (6,).
        damping_quadratic: (N·s²/m², N·m·s²/rad²), (6,).
        rotor_time_constant_s: first-order lag of the wrench (s), ≥ 0 (0: none).
    """

    def __init__(
        self,
        mass_diag: npt.ArrayLike,
        damping_linear: npt.ArrayLike,
        damping_quadratic: npt.ArrayLike,
        rotor_time_constant_s: float = 0.0,
    ) -> None:
        self.mass = np.array(mass_diag, dtype=float)
        self.d_lin = np.array(damping_linear, dtype=float)
        self.d_quad = np.array(damping_quadratic, dtype=float)
        self.lag_s = float(rotor_time_constant_s)
        if self.mass.shape != (6,) or not (self.mass > 0.0).all():
            raise ValueError("mass_diag must be 6 positive values")
        if not (math.isfinite(self.lag_s) and self.lag_s >= 0.0):
            raise ValueError("rotor_time_constant_s must be finite and >= 0")

    @classmethod
    def from_vehicle(cls, vehicle: VehicleConfig) -> NominalModel:
        """The vehicle file's model; the lag is the thrusters' mean time constant."""
        lag = float(np.mean([t.time_constant_s for t in vehicle.thrusters]))
        return cls(vehicle.mass_diag, vehicle.damping_linear, vehicle.damping_quadratic, lag)


#: Filter indices per source (rows of the [p, v, d, b] filters).
_X, _Y, _Z, _ROLL, _PITCH, _YAW = range(6)


class StateEstimator:
    """Fuses the board's sensor streams into η, η̇ and their validity (see module doc).

    Feed samples with the ``on_*`` methods (each returns True when the sample was
    accepted), the commanded body wrench with :meth:`on_command`, and ask
    :meth:`estimate` once per control cycle.

    Args:
        cfg: the estimator's configuration.
        model: the nominal vehicle model for the process model; ``None`` (or
            ``cfg.command_model`` false): the filters run without it (``a_m = 0``).
    """

    def __init__(self, cfg: EstimatorConfig, model: NominalModel | None = None) -> None:
        self.cfg = cfg
        self.model = model if cfg.command_model else None
        self._timeout = [
            cfg.pressure_timeout_s,
            cfg.attitude_timeout_s,
            cfg.heading_timeout_s,
            cfg.accel_timeout_s,
            cfg.rates_timeout_s,
            cfg.position_timeout_s,
        ]  # indexed by Source
        n = len(Source)
        self._seen = [False] * n
        self._last_good_t = [-math.inf] * n
        self._last_rejected = [False] * n
        self._last_frozen = [False] * n
        self._last_vals = np.full((n, 3), np.nan)  # last raw values, for freeze detection
        self._repeats = [0] * n
        self._same_since = [-math.inf] * n
        self._counters = np.zeros((n, len(Counter)), dtype=np.int64)
        self._raw = np.full((n, 4), np.nan)
        self._accel_ned = np.full(3, np.nan)
        self._J = np.zeros((6, 6))
        self._scratch3 = np.zeros(3)
        self._scratch6 = np.zeros(6)
        self._pqr = np.zeros(3)
        # the [p, v, d, b] filters, one per DOF (rows x, y, z, φ, θ, ψ)
        self._Xf = np.zeros((6, 4))
        self._Pf = np.zeros((6, 4, 4))
        self._t_f = np.full(6, -math.inf)  # time each filter has been predicted to (s)
        self._init = np.zeros(6, dtype=np.bool_)
        self.depth_resets = 0  # depth filter restarts on an implausible jump
        self._accel_usable = False  # last accel sample could be rotated (attitude valid)
        # the process model's input: the commanded wrench (body), its lagged copy, a_m
        self._tau_cmd = np.zeros(6)  # N, N·m: the last command, acting since _t_cmd
        self._tau_eff = np.zeros(6)  # N, N·m: what the rotors deliver (first-order lag)
        self._t_cmd = -math.inf
        self._a_m = np.zeros(6)  # m/s², rad/s²: model acceleration, held between commands
        self.commands = 0  # commands taken by the process model
        self._bias_psi = 0.0  # yaw (rad) at which the x, y bias states were last turned
        self._last_heading = 0.0
        self._yaw_unwrapped = 0.0
        # surface capture ring of accepted pressure samples
        self._ring_t = np.full(SURFACE_RING, np.nan)
        self._ring_p = np.full(SURFACE_RING, np.nan)
        self._ring_i = 0
        self._surface_Pa = cfg.surface_pressure_Pa
        self._rho_g = cfg.water_density_kg_m3 * cfg.gravity_m_s2
        self._r_depth = (cfg.pressure_noise_Pa / self._rho_g) ** 2
        self._r_att = cfg.attitude_noise_rad**2
        self._r_head = cfg.heading_noise_rad**2
        self._r_rate = cfg.rates_noise_rad_s**2
        self._r_pos = cfg.position_noise_m**2
        self._r_acc_z = cfg.accel_noise_m_s2**2
        tilt = cfg.gravity_m_s2 * cfg.accel_tilt_noise_rad  # m/s² of g through a tilt error
        self._r_acc_xy = cfg.accel_noise_m_s2**2 + tilt**2
        self._v0 = cfg.initial_rate_sigma**2
        self._d0 = cfg.disturbance_initial_sigma**2
        self._b0 = cfg.accel_bias_initial_sigma_m_s2**2
        lin = (0, 1, 2)
        q_lin, q_ang = cfg.translation_accel_density_m_s2_rtHz, cfg.angle_accel_density_rad_s2_rtHz
        if self.model is None:
            q_ang = cfg.kinematic_angle_accel_density_rad_s2_rtHz
        self._q_v = np.array([q_lin**2 if i in lin else q_ang**2 for i in range(6)])
        # without fresh gyros the angle filters have only the angles to follow what the model
        # does not predict (the vehicle turned by hand, a collision): kinematic noise then
        self._q_v_kin = cfg.kinematic_angle_accel_density_rad_s2_rtHz**2
        self._q_d = np.array([
            cfg.translation_disturbance_density_m_s3_rtHz**2 if i in lin
            else cfg.angle_disturbance_density_rad_s3_rtHz**2 for i in range(6)
        ])  # fmt: skip
        self._q_b = np.array([cfg.accel_bias_density_m_s3_rtHz**2] * 3 + [0.0] * 3)
        self._out = EstimatorOutput(self._counters, self._raw, self._accel_ned)
        self._out.surface_pressure_Pa = self._surface_Pa

    # ------------------------------------------------------------------ bookkeeping

    def _admit(self, s: int, t: float) -> bool:
        c = self._counters
        c[s, Counter.RECEIVED] += 1
        self._seen[s] = True
        if not math.isfinite(t):
            c[s, Counter.NON_FINITE] += 1
            self._last_rejected[s] = True
            return False
        if t < self._last_good_t[s]:
            c[s, Counter.OUT_OF_ORDER] += 1
            return False
        return True

    def _reject(self, s: int, counter: Counter) -> bool:
        self._counters[s, counter] += 1
        self._last_rejected[s] = True
        self._last_frozen[s] = counter is Counter.FROZEN
        return False

    def _frozen(self, s: int, t: float, v0: float, v1: float = 0.0, v2: float = 0.0) -> bool:
        """True when the stream has repeated one value exactly for ``frozen_after_s``."""
        limit = self.cfg.frozen_after_s
        if limit <= 0.0:
            return False
        last = self._last_vals[s]
        if last[0] == v0 and last[1] == v1 and last[2] == v2:
            self._repeats[s] += 1
        else:
            last[0], last[1], last[2] = v0, v1, v2
            self._repeats[s] = 0
            self._same_since[s] = t
        return self._repeats[s] >= 2 and t - self._same_since[s] >= limit

    def _accept(self, s: int, t: float) -> bool:
        """Count an accepted sample; True when the source (re)starts (never or stale)."""
        restart = t - self._last_good_t[s] > self._timeout[s]
        self._counters[s, Counter.ACCEPTED] += 1
        self._last_good_t[s] = t
        self._last_rejected[s] = False
        self._last_frozen[s] = False
        return restart

    def _is_ok(self, s: int, t: float) -> bool:
        return t - self._last_good_t[s] <= self._timeout[s]

    def status(self, source: Source, t: float) -> SourceStatus:
        """Status of ``source`` at time ``t`` (s)."""
        if not self._seen[source]:
            return _NEVER
        if self._last_frozen[source]:
            return SourceStatus.FROZEN
        if t - self._last_good_t[source] <= self._timeout[source]:
            return _OK
        return _OOR if self._last_rejected[source] else _STALE

    def _angle_at(self, i: int, t: float) -> float:
        """Filter ``i``'s position/angle predicted to ``t`` (s) without changing it."""
        k = 3 + i
        dt = max(t - self._t_f[k], 0.0)
        u = self._a_m[k] + self._Xf[k, 2]
        return float(self._Xf[k, 0] + self._Xf[k, 1] * dt + 0.5 * u * dt * dt)

    # ------------------------------------------------------------------ filter plumbing

    def _advance(self, i: int, t: float) -> None:
        """Predict filter ``i`` to ``t`` (s) if ``t`` is ahead of it."""
        dt = t - self._t_f[i]
        if dt > 0.0:
            q_v = self._q_v[i]
            if i >= 3 and not self._is_ok(Source.RATES, t):
                q_v = self._q_v_kin
            _kf4_predict_nb(self._Xf, self._Pf, i, dt, self._a_m[i], q_v, self._q_d[i],
                            self._q_b[i])  # fmt: skip
            self._t_f[i] = t

    def _start(self, i: int, t: float, p: float, v: float, var_p: float, var_v: float) -> None:
        _kf4_init_nb(self._Xf, self._Pf, i, p, v, var_p, var_v, self._d0,
                     self._b0 if i < 3 and not self._init[i] else self._Pf[i, 3, 3])  # fmt: skip
        if i >= 3:
            self._Pf[i, 3, 3] = 0.0  # angles have no accelerometer bias
            self._Xf[i, 3] = 0.0
        self._t_f[i] = t
        self._init[i] = True

    def _measure(self, i: int, t: float, kind: int, y: float, r: float) -> float:
        """Fuse ``y`` taken at ``t`` (s) into filter ``i``: ``kind`` 0 = position/angle,
        1 = rate, 2 = acceleration. A sample older than the filter is compared with the
        filter's state extrapolated back to its time. Returns the innovation."""
        lag = self._t_f[i] - t
        if lag <= 0.0:
            self._advance(i, t)
            lag = 0.0
        a = float(self._a_m[i])
        X, P = self._Xf, self._Pf
        if kind == 0:  # p(t) = p − v Δ + ½ (a_m + d) Δ²
            return float(_kf4_update_nb(X, P, i, 1.0, -lag, 0.5 * lag * lag, 0.0, y,
                                        0.5 * a * lag * lag, r))  # fmt: skip
        if kind == 1:  # v(t) = v − (a_m + d) Δ
            return float(_kf4_update_nb(X, P, i, 0.0, 1.0, -lag, 0.0, y, -a * lag, r))
        return float(_kf4_update_nb(X, P, i, 0.0, 0.0, 1.0, 1.0, y, a, r))  # a_m + d + b

    # ------------------------------------------------------------------ inputs

    def on_command(self, t: float, tau_body: FloatArray) -> bool:
        """The body wrench (N, N·m) the service commanded at ``t`` (s), acting from ``t``.

        The filters are predicted to ``t`` under the previous command; the wrench then
        reaches the water through the rotors' first-order lag, and the nominal model turns
        it into the model acceleration ``a_m`` held until the next command. Non-finite
        values count as zero. Ignored without a model. No allocation.
        """
        if self.model is None or not math.isfinite(t) or t < self._t_cmd:
            return False
        init = self._init
        for i in range(6):
            if init[i]:
                self._advance(i, t)
        m = self.model
        if math.isfinite(self._t_cmd):
            dt = t - self._t_cmd
            alpha = 1.0 - math.exp(-dt / m.lag_s) if m.lag_s > 0.0 else 1.0
            eff = self._tau_eff
            np.subtract(self._tau_cmd, eff, out=self._scratch6)
            self._scratch6 *= alpha
            eff += self._scratch6
        np.copyto(self._tau_cmd, tau_body)
        np.nan_to_num(self._tau_cmd, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        self._t_cmd = t
        self.commands += 1
        X = self._Xf
        eta, eta_dot = self._out.eta, self._out.eta_dot  # scratch until estimate() refills
        for i in range(6):
            eta[i] = X[i, 0] if init[i] else 0.0
            eta_dot[i] = X[i, 1] if init[i] else 0.0
        if _model_accel_nb(eta, eta_dot, self._tau_eff, m.mass, m.d_lin, m.d_quad, self._J,
                           self._scratch6, self._a_m) != STATUS_OK:  # fmt: skip
            self._a_m[:] = 0.0
        return True

    def on_pressure(self, t: float, pressure_Pa: float, temperature_C: float) -> bool:
        """Absolute pressure (Pa) and sensor temperature (°C) at time ``t`` (s).

        Rejected unless finite, ``pressure_min_Pa ≤ P ≤ pressure_max_Pa`` and
        ``temperature_min_C ≤ T ≤ temperature_max_C`` (a wild temperature flags a
        corrupted sample). Depth ``z = (P − P_surface)/(ρ g)`` (m, down).
        """
        s = Source.PRESSURE
        if not self._admit(s, t):
            return False
        cfg = self.cfg
        if not (math.isfinite(pressure_Pa) and math.isfinite(temperature_C)):
            return self._reject(s, Counter.NON_FINITE)
        if not (
            cfg.pressure_min_Pa <= pressure_Pa <= cfg.pressure_max_Pa
            and cfg.temperature_min_C <= temperature_C <= cfg.temperature_max_C
        ):
            return self._reject(s, Counter.OUT_OF_RANGE)
        if self._frozen(s, t, pressure_Pa):
            return self._reject(s, Counter.FROZEN)
        restart = self._accept(s, t)
        z = (pressure_Pa - self._surface_Pa) / self._rho_g
        raw = self._raw[s]
        raw[0], raw[1], raw[2], raw[3] = t, pressure_Pa, temperature_C, z
        k = self._ring_i % SURFACE_RING
        self._ring_t[k] = t
        self._ring_p[k] = pressure_Pa
        self._ring_i += 1
        jump = z - self._angle_like(_Z, t) if self._init[_Z] else 0.0
        if not restart and abs(jump) > cfg.depth_reset_innovation_m:
            self.depth_resets += 1
            log.warning(
                "depth filter restarted: pressure-depth %.2f m is %.2f m from the prediction",
                z, jump,
            )  # fmt: skip
            restart = True
        if restart or not self._init[_Z]:
            self._start(_Z, t, z, 0.0, self._r_depth, self._v0)
            return True
        self._measure(_Z, t, 0, z, self._r_depth)
        return True

    def _angle_like(self, i: int, t: float) -> float:
        """Filter ``i``'s position at ``t`` (s), forwards or backwards, without changing it."""
        dt = t - self._t_f[i]
        u = self._a_m[i] + self._Xf[i, 2]
        return float(self._Xf[i, 0] + self._Xf[i, 1] * dt + 0.5 * u * dt * dt)

    def on_attitude(self, t: float, roll_rad: float, pitch_rad: float) -> bool:
        """Roll φ and pitch θ (rad) at time ``t`` (s); rejected beyond the configured limits."""
        s = Source.ATTITUDE
        if not self._admit(s, t):
            return False
        if not (math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
            return self._reject(s, Counter.NON_FINITE)
        if abs(roll_rad) > self.cfg.roll_limit_rad or abs(pitch_rad) > self.cfg.pitch_limit_rad:
            return self._reject(s, Counter.OUT_OF_RANGE)
        if self._frozen(s, t, roll_rad, pitch_rad):
            return self._reject(s, Counter.FROZEN)
        restart = self._accept(s, t)
        raw = self._raw[s]
        raw[0], raw[1], raw[2] = t, roll_rad, pitch_rad
        self._angle_sample(_ROLL, t, roll_rad, self._r_att, restart)
        self._angle_sample(_PITCH, t, pitch_rad, self._r_att, restart)
        return True

    def on_heading(self, t: float, heading_rad: float) -> bool:
        """Compass heading (rad) in (−π, π] at time ``t`` (s).

        Unwrapped into a continuous yaw ψ: each heading is taken on the branch nearest to
        the previous one, so a turn through ±180° continues past ±π. Headings outside
        [−π, π] (by more than 1e-6 rad; e.g. degrees, or [0, 2π)) are rejected.
        """
        s = Source.HEADING
        if not self._admit(s, t):
            return False
        if not math.isfinite(heading_rad):
            return self._reject(s, Counter.NON_FINITE)
        if abs(heading_rad) > math.pi + _HEADING_TOL_RAD:
            return self._reject(s, Counter.OUT_OF_RANGE)
        first = self._counters[s, Counter.ACCEPTED] == 0
        if self._frozen(s, t, heading_rad):
            return self._reject(s, Counter.FROZEN)
        restart = self._accept(s, t)
        if first:
            self._yaw_unwrapped = heading_rad
        else:
            self._yaw_unwrapped += wrap_to_pi(heading_rad - self._last_heading)
        self._last_heading = heading_rad
        raw = self._raw[s]
        raw[0], raw[1], raw[2] = t, heading_rad, self._yaw_unwrapped
        self._angle_sample(_YAW, t, self._yaw_unwrapped, self._r_head, restart)
        return True

    def _angle_sample(self, i: int, t: float, value: float, r: float, restart: bool) -> None:
        if restart or not self._init[i]:
            rate = 0.0
            if self._is_ok(Source.RATES, t) and math.isfinite(self._raw[Source.RATES, 0]):
                rate = float(self._board_euler_rates(t)[i - 3])
            self._start(i, t, value, rate, r, self._v0)
            return
        self._measure(i, t, 0, value, r)

    def _board_euler_rates(self, t: float) -> FloatArray:
        """T(φ, θ)[p, q, r] of the last board rates at the angles at ``t`` (zeros if T is
        singular or the attitude unknown)."""
        e = self._scratch3
        e[:] = 0.0
        if self._init[_ROLL] and self._init[_PITCH]:
            phi, theta = self._angle_at(0, t), self._angle_at(1, t)
            if _euler_rates_nb(phi, theta, self._pqr, self._J, e) != STATUS_OK:
                e[:] = 0.0
        return e

    def on_angular_rate(self, t: float, p_rad_s: float, q_rad_s: float, r_rad_s: float) -> bool:
        """Body angular rates p, q, r (rad/s) at time ``t`` (s) (optional source).

        While fresh and with a valid attitude, their Euler rates ``T(φ, θ)[p, q, r]`` are
        fused into the rate states of the angle filters (a direct measurement of ``v``).
        """
        s = Source.RATES
        if not self._admit(s, t):
            return False
        if not (math.isfinite(p_rad_s) and math.isfinite(q_rad_s) and math.isfinite(r_rad_s)):
            return self._reject(s, Counter.NON_FINITE)
        lim = self.cfg.rate_limit_rad_s
        if abs(p_rad_s) > lim or abs(q_rad_s) > lim or abs(r_rad_s) > lim:
            return self._reject(s, Counter.OUT_OF_RANGE)
        if self._frozen(s, t, p_rad_s, q_rad_s, r_rad_s):
            return self._reject(s, Counter.FROZEN)
        self._accept(s, t)
        raw = self._raw[s]
        raw[0], raw[1], raw[2], raw[3] = t, p_rad_s, q_rad_s, r_rad_s
        pqr = self._pqr
        pqr[0], pqr[1], pqr[2] = p_rad_s, q_rad_s, r_rad_s
        if not self._is_ok(Source.ATTITUDE, t):
            return True
        phi, theta = self._angle_at(0, t), self._angle_at(1, t)
        e = self._scratch3
        if _euler_rates_nb(phi, theta, pqr, self._J, e) != STATUS_OK:
            return True
        e0, e1, e2 = float(e[0]), float(e[1]), float(e[2])
        for i, src, v in ((_ROLL, Source.ATTITUDE, e0), (_PITCH, Source.ATTITUDE, e1),
                          (_YAW, Source.HEADING, e2)):  # fmt: skip
            if self._init[i] and self._is_ok(src, t):
                self._measure(i, t, 1, v, self._r_rate)
        return True

    def on_accel(self, t: float, ax_m_s2: float, ay_m_s2: float, az_m_s2: float) -> bool:
        """Specific force ``f`` (m/s², body frame, gravity included) at time ``t`` (s).

        Level and at rest the accelerometer reads ``(0, 0, −g)`` (z down). The earth-frame
        acceleration ``R f + [0, 0, g]`` is fused as a measurement of ``a_m + d + b``: its
        z component when the attitude is valid, x and y when the heading is valid too.
        Rejected if non-finite or any component exceeds ``accel_limit_m_s2``.
        """
        s = Source.ACCEL
        if not self._admit(s, t):
            return False
        if not (math.isfinite(ax_m_s2) and math.isfinite(ay_m_s2) and math.isfinite(az_m_s2)):
            return self._reject(s, Counter.NON_FINITE)
        lim = self.cfg.accel_limit_m_s2
        if abs(ax_m_s2) > lim or abs(ay_m_s2) > lim or abs(az_m_s2) > lim:
            return self._reject(s, Counter.OUT_OF_RANGE)
        if self._frozen(s, t, ax_m_s2, ay_m_s2, az_m_s2):
            return self._reject(s, Counter.FROZEN)
        self._accept(s, t)
        raw = self._raw[s]
        raw[0], raw[1], raw[2], raw[3] = t, ax_m_s2, ay_m_s2, az_m_s2
        a = self._accel_ned
        if not self._is_ok(Source.ATTITUDE, t):
            a[:] = math.nan
            self._accel_usable = False
            return True
        heading_ok = self._is_ok(Source.HEADING, t)
        psi = self._angle_at(2, t) if heading_ok else 0.0
        _accel_ned_nb(
            self._angle_at(0, t), self._angle_at(1, t), psi, raw[1:], self.cfg.gravity_m_s2,
            self._J, a,
        )  # fmt: skip
        if not heading_ok:
            a[0] = a[1] = math.nan
        self._accel_usable = True
        if self._init[_Z] and self._is_ok(Source.PRESSURE, t):
            self._measure(_Z, t, 2, float(a[2]), self._r_acc_z)
        if heading_ok and self._is_ok(Source.POSITION, t):
            self._rotate_bias(float(self._Xf[_YAW, 0]))
            for i in (_X, _Y):
                if self._init[i]:
                    self._measure(i, t, 2, float(a[i]), self._r_acc_xy)
        return True

    def _rotate_bias(self, psi: float) -> None:
        """The accelerometer's bias is fixed in the body: when the vehicle turns, its earth
        x, y components turn with it. Rotate the x and y filters' ``b`` (and mix their
        variances) by the yaw change since the last call."""
        d = psi - self._bias_psi
        self._bias_psi = psi
        if d == 0.0 or not (self._init[_X] and self._init[_Y]):
            return
        c, s = math.cos(d), math.sin(d)
        X, P = self._Xf, self._Pf
        bx, by = X[_X, 3], X[_Y, 3]
        X[_X, 3] = c * bx - s * by
        X[_Y, 3] = s * bx + c * by
        px, py = P[_X, 3, 3], P[_Y, 3, 3]
        P[_X, 3, 3] = c * c * px + s * s * py
        P[_Y, 3, 3] = s * s * px + c * c * py

    def on_position(self, t: float, x_m: float, y_m: float) -> bool:
        """NED position x, y (m) from a DVL/USBL at time ``t`` (s) (optional source)."""
        s = Source.POSITION
        if not self._admit(s, t):
            return False
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            return self._reject(s, Counter.NON_FINITE)
        lim = self.cfg.position_limit_m
        if abs(x_m) > lim or abs(y_m) > lim:
            return self._reject(s, Counter.OUT_OF_RANGE)
        if self._frozen(s, t, x_m, y_m):
            return self._reject(s, Counter.FROZEN)
        restart = self._accept(s, t)
        raw = self._raw[s]
        raw[0], raw[1], raw[2] = t, x_m, y_m
        for i, v in ((_X, x_m), (_Y, y_m)):
            if restart or not self._init[i]:
                self._start(i, t, v, 0.0, self._r_pos, self._v0)
            else:
                self._measure(i, t, 0, v, self._r_pos)
        return True
    # ------------------------------------------------------------------ surface pressure

    @property
    def surface_pressure_Pa(self) -> float:
        """The surface pressure used for depth (Pa)."""
        return self._surface_Pa

    def set_surface_pressure(self, pressure_Pa: float) -> None:
        """Use ``pressure_Pa`` (Pa) as surface pressure; the depth state shifts accordingly.

        Raises:
            SurfaceCaptureError: if not finite or outside ``[pressure_min_Pa, 110 kPa]``.
        """
        if not (math.isfinite(pressure_Pa) and self.cfg.pressure_min_Pa <= pressure_Pa <= 110e3):
            raise SurfaceCaptureError(
                f"surface pressure {pressure_Pa!r} Pa is not plausible (expected "
                f"{self.cfg.pressure_min_Pa:.0f} Pa to 110000 Pa)"
            )
        old = self._surface_Pa
        self._surface_Pa = float(pressure_Pa)
        self._out.surface_pressure_Pa = self._surface_Pa
        shift = (old - self._surface_Pa) / self._rho_g
        self._Xf[_Z, 0] += shift
        self._raw[Source.PRESSURE, 3] += shift
        log.info("surface pressure set to %.1f Pa (was %.1f Pa)", self._surface_Pa, old)

    def capture_surface_pressure(self, t: float, window_s: float | None = None) -> float:
        """Capture the surface pressure: mean of the accepted samples in ``[t − window, t]``.

        Call it while the vehicle floats at the surface. Uses at most the last 512 samples.

        Args:
            t: end of the window (s).
            window_s: window length (s); default ``surface_capture_window_s``.

        Returns:
            The captured surface pressure (Pa), now in use.

        Raises:
            SurfaceCaptureError: fewer than ``surface_capture_min_samples`` samples in the
                window, a spread (max − min) above ``surface_capture_max_spread_Pa`` (the
                vehicle is moving or not at the surface), or an implausible mean.
        """
        w = self.cfg.surface_capture_window_s if window_s is None else window_s
        if not (math.isfinite(w) and w > 0.0):
            raise SurfaceCaptureError(f"window_s must be > 0 s (got {w!r})")
        sel = (self._ring_t >= t - w) & (self._ring_t <= t)
        n = int(np.count_nonzero(sel))
        need = self.cfg.surface_capture_min_samples
        if n < need:
            raise SurfaceCaptureError(
                f"surface capture: {n} accepted pressure samples in the last {w:g} s, need {need}"
            )
        p = self._ring_p[sel]
        spread = float(p.max() - p.min())
        if spread > self.cfg.surface_capture_max_spread_Pa:
            raise SurfaceCaptureError(
                f"surface capture: pressure spread {spread:.0f} Pa over {w:g} s exceeds "
                f"{self.cfg.surface_capture_max_spread_Pa:.0f} Pa (not still at the surface?)"
            )
        mean = float(p.mean())
        self.set_surface_pressure(mean)
        return mean

    # ------------------------------------------------------------------ output

    def estimate(self, t: float) -> EstimatorOutput:
        """The state at loop time ``t`` (s): filter means predicted to ``t``.

        Returns the same preallocated :class:`EstimatorOutput` every call (copy what you
        keep). Cost: a few µs (no allocation).
        """
        o = self._out
        o.t = t
        st = o.status
        for s in range(6):
            if not self._seen[s]:
                st[s] = _NEVER
            elif self._last_frozen[s]:
                st[s] = _FROZEN
            elif t - self._last_good_t[s] <= self._timeout[s]:
                st[s] = _OK
            elif self._last_rejected[s]:
                st[s] = _OOR
            else:
                st[s] = _STALE
        att = st[1] is _OK
        pos = st[5] is _OK
        v = o.valid
        v[0] = pos
        v[1] = pos
        v[2] = st[0] is _OK
        v[3] = att
        v[4] = att
        v[5] = st[2] is _OK
        accel_on = self._accel_usable and st[3] is _OK
        o.accel_fused = accel_on and v[2]
        for i in range(6):
            if not self._init[i]:
                v[i] = False
        _extrapolate4_nb(t, v, self._t_f, self._Xf, self._a_m, o.eta, o.eta_dot)
        o.rates_from_board = att and st[4] is _OK
        return o

    @property
    def output(self) -> EstimatorOutput:
        """The last estimate (the object :meth:`estimate` refills)."""
        return self._out

    def invalid_dofs(self, t: float) -> tuple[str, ...]:
        """Names of the DOF that cannot be estimated at ``t`` (s) (see :meth:`invalid_reason`)."""
        need = self._dof_sources()
        return tuple(
            n for n, s in zip(DOF_NAMES, need, strict=True) if self.status(s, t) is not _OK
        )

    def invalid_reason(self, t: float) -> str:
        """Why DOF are invalid at ``t`` (s), one clause per source; ``""`` when all are valid.

        Not for the hot path (builds strings).
        """
        clauses = []
        groups = (
            (Source.POSITION, "x, y"),
            (Source.PRESSURE, "z"),
            (Source.ATTITUDE, "roll, pitch"),
            (Source.HEADING, "yaw"),
        )
        for s, dofs in groups:
            st = self.status(s, t)
            if st is _OK:
                continue
            name = s.name.lower()
            if st is _NEVER:
                why = f"no {name} sample received"
                if s is Source.POSITION:
                    why = "no position source (DVL/USBL) has reported; x/y are not dead-reckoned"
            else:
                age = t - self._last_good_t[s]
                last = "none accepted" if math.isinf(age) else f"last accepted {age:.3f} s ago"
                why = f"{name} {st.value} ({last}, timeout {self._timeout[s]:g} s)"
            clauses.append(f"{dofs}: {why}")
        return "; ".join(clauses)

    @staticmethod
    def _dof_sources() -> tuple[Source, ...]:
        P, A, H = Source.POSITION, Source.ATTITUDE, Source.HEADING
        return (P, P, Source.PRESSURE, A, A, H)
