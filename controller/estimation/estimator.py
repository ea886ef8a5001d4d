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

=====  ==========================================  =======================================
DOF    position                                    rate
=====  ==========================================  =======================================
x, y   position source (DVL/USBL), 2-state KF      same KF (constant-velocity model)
z      pressure: ``z = (P - P_surface)/(rho g)``   KF on [z, ż, b_a] fusing the vertical
                                                   acceleration when it is usable
φ, θ   attitude samples, 2-state KF (angle, rate)  board rates via ``T(φ, θ)`` when fresh,
                                                   else the KF's rate
ψ      compass heading, unwrapped, 2-state KF      as φ, θ
=====  ==========================================  =======================================

Accelerometer sign convention. ``on_accel`` takes the *specific force* ``f`` in the body
frame (m/s², gravity included), the quantity an accelerometer measures:
``f = R(Θ)ᵀ (a − g_n)`` with ``g_n = [0, 0, g]`` in NED (gravity points down, +z). At rest
and level the accelerometer therefore reads ``f = (0, 0, −g)``. The earth-frame kinematic
acceleration is ``a = R(Θ) f + [0, 0, g]``, whose third component is the vertical
acceleration (m/s², positive = accelerating downwards, i.e. ``z̈``). A board whose
accelerometer reads ``+g`` at rest (z-up sensor frame) must be converted by the service.

Depth filter. States ``[z, ż, b_a]`` (m, m/s, m/s²), ``b_a`` the bias of the vertical
acceleration. While the accelerometer is fresh *and* the attitude is valid (needed to
rotate ``f``), the acceleration drives the filter as a known input (zero-order hold):
``z̈ = a_z − b_a + n_a``; otherwise a constant-velocity model with white acceleration is
used. Pressure-depth is the only measurement. This gives a vertical velocity without
differentiating noisy depth.

Angle filters. ``[angle, rate]`` per Euler angle, constant-rate model, updated with the
measured angle; when board angular rates are fresh (and the attitude valid) their Euler
rates ``T(φ, θ) [p, q, r]`` also update the rate state, so the switch between the two
rate sources is smooth.

Validity. Each source has a staleness timeout and range checks (see
:class:`EstimatorConfig`). A sample that is non-finite, out of range, or older than the
previous accepted sample of its source is rejected and counted (:class:`Counter`) and
never enters a filter. A DOF is valid when the source it needs is :attr:`SourceStatus.OK`
at the asked time: depth needs pressure, roll/pitch need attitude, yaw needs heading, x/y
need position. When a stream resumes after being stale its filter restarts from the new
sample (rates from zero, or from the board's rates once they arrive).

Time handling. Filters are advanced to each sample's time; a sample stamped slightly
earlier than its filter's time (two sources feeding one filter, jitter) is applied at the
filter time (``dt`` clamped at 0). :meth:`~StateEstimator.estimate` extrapolates the filter
means to the loop time without changing the filters (so asking twice is harmless).
Invalid DOF hold their last filter value with zero rate (0 if never seen): never NaN, the
caller must use ``valid``.

Hot path. ``estimate(t)`` allocates nothing: it fills the arrays of one preallocated
:class:`EstimatorOutput` (returned every time, the same object) with one numba kernel.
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
from controller.dof import DOF_NAMES
from controller.estimation.filters import (
    _accel_ned_nb,
    _cr_init_nb,
    _cr_predict_nb,
    _cr_update_nb,
    _depth_predict_nb,
    _depth_update_nb,
    _euler_rates_nb,
    _extrapolate_nb,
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
        rates_from_board: the φ̇, θ̇, ψ̇ of valid angles come from the board's rates.
        accel_fused: the vertical acceleration drives the depth filter at ``t``.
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


class StateEstimator:
    """Fuses the board's sensor streams into η, η̇ and their validity (see module doc).

    Feed samples with the ``on_*`` methods (each returns True when the sample was
    accepted) and ask :meth:`estimate` once per control cycle.

    Args:
        cfg: the estimator's configuration.
    """

    def __init__(self, cfg: EstimatorConfig) -> None:
        self.cfg = cfg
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
        self._pqr = np.zeros(3)
        # depth filter [z, ż, b]
        self._xd = np.zeros(3)
        self._Pd = np.zeros((3, 3))
        self._Fd = np.zeros((3, 3))
        self._Td = np.zeros((3, 3))
        self._t_depth = -math.inf
        self._depth_init = False
        self.depth_resets = 0  # depth filter restarts on an implausible jump
        self._a_z = 0.0  # held vertical acceleration input (m/s²)
        self._accel_usable = False  # last accel sample could be rotated (attitude valid)
        # angle filters [angle, rate] x 3 and position filters x 2
        self._Xa = np.zeros((3, 2))
        self._Pa = np.zeros((3, 2, 2))
        self._t_ang = np.full(3, -math.inf)
        self._ang_init = [False, False, False]
        self._Xp = np.zeros((2, 2))
        self._Pp = np.zeros((2, 2, 2))
        self._t_pos = -math.inf
        self._last_heading = 0.0
        self._yaw_unwrapped = 0.0
        # surface capture ring of accepted pressure samples
        self._ring_t = np.full(SURFACE_RING, np.nan)
        self._ring_p = np.full(SURFACE_RING, np.nan)
        self._ring_i = 0
        self._surface_Pa = cfg.surface_pressure_Pa
        self._rho_g = cfg.water_density_kg_m3 * cfg.gravity_m_s2
        self._r_depth = (cfg.pressure_noise_Pa / self._rho_g) ** 2
        self._q_a = cfg.accel_noise_density_m_s2_rtHz**2
        self._q_b = cfg.accel_bias_density_m_s3_rtHz**2
        self._q_cv = cfg.depth_accel_density_m_s2_rtHz**2
        self._q_ang = cfg.angle_accel_density_rad_s2_rtHz**2
        self._q_pos = cfg.position_accel_density_m_s2_rtHz**2
        self._r_att = cfg.attitude_noise_rad**2
        self._r_head = cfg.heading_noise_rad**2
        self._r_rate = cfg.rates_noise_rad_s**2
        self._r_pos = cfg.position_noise_m**2
        self._v0 = cfg.initial_rate_sigma**2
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
        return float(self._Xa[i, 0] + self._Xa[i, 1] * max(t - self._t_ang[i], 0.0))

    # ------------------------------------------------------------------ inputs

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
        if not (restart or not self._depth_init):
            self._predict_depth(t)
            if abs(z - self._xd[0]) > cfg.depth_reset_innovation_m:
                self.depth_resets += 1
                log.warning(
                    "depth filter restarted: pressure-depth %.2f m is %.2f m from the "
                    "prediction", z, z - self._xd[0],
                )
                restart = True
        if restart or not self._depth_init:
            self._xd[0] = z
            self._xd[1] = 0.0
            self._xd[2] = 0.0
            self._Pd[:] = 0.0
            self._Pd[0, 0] = self._r_depth
            self._Pd[1, 1] = self._v0
            self._Pd[2, 2] = cfg.accel_bias_initial_sigma_m_s2**2
            self._t_depth = t
            self._depth_init = True
            return True
        _depth_update_nb(self._xd, self._Pd, z, self._r_depth)
        return True

    def _predict_depth(self, t: float) -> None:
        dt = t - self._t_depth
        if dt > 0.0:
            accel_on = self._accel_usable and self._is_ok(Source.ACCEL, t)
            _depth_predict_nb(
                self._xd,
                self._Pd,
                self._Fd,
                self._Td,
                dt,
                accel_on,
                self._a_z,
                self._q_a,
                self._q_b,
                self._q_cv,
            )
            self._t_depth = t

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
        self._angle_sample(0, t, roll_rad, self._r_att, restart)
        self._angle_sample(1, t, pitch_rad, self._r_att, restart)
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
        self._angle_sample(2, t, self._yaw_unwrapped, self._r_head, restart)
        return True

    def _angle_sample(self, i: int, t: float, value: float, r: float, restart: bool) -> None:
        if restart or not self._ang_init[i]:
            _cr_init_nb(self._Xa, self._Pa, i, value, 0.0, r, self._v0)
            self._t_ang[i] = t
            self._ang_init[i] = True
            return
        dt = t - self._t_ang[i]
        if dt > 0.0:
            _cr_predict_nb(self._Xa, self._Pa, i, dt, self._q_ang)
            self._t_ang[i] = t
        _cr_update_nb(self._Xa, self._Pa, i, 0, value, r)

    def on_angular_rate(self, t: float, p_rad_s: float, q_rad_s: float, r_rad_s: float) -> bool:
        """Body angular rates p, q, r (rad/s) at time ``t`` (s) (optional source).

        While fresh and with a valid attitude, their Euler rates ``T(φ, θ)[p, q, r]`` are
        the output rates and also update the rate states of the angle filters.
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
        for i, src in ((0, Source.ATTITUDE), (1, Source.ATTITUDE), (2, Source.HEADING)):
            if self._ang_init[i] and self._is_ok(src, t):
                dt = t - self._t_ang[i]
                if dt > 0.0:
                    _cr_predict_nb(self._Xa, self._Pa, i, dt, self._q_ang)
                    self._t_ang[i] = t
                _cr_update_nb(self._Xa, self._Pa, i, 1, float(e[i]), self._r_rate)
        return True

    def on_accel(self, t: float, ax_m_s2: float, ay_m_s2: float, az_m_s2: float) -> bool:
        """Specific force ``f`` (m/s², body frame, gravity included) at time ``t`` (s).

        Level and at rest the accelerometer reads ``(0, 0, −g)`` (z down). The vertical
        acceleration ``(R f)_z + g`` drives the depth filter when the attitude is valid.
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
        was_ok = self._is_ok(s, t)
        if self._frozen(s, t, ax_m_s2, ay_m_s2, az_m_s2):
            return self._reject(s, Counter.FROZEN)
        self._accept(s, t)
        raw = self._raw[s]
        raw[0], raw[1], raw[2], raw[3] = t, ax_m_s2, ay_m_s2, az_m_s2
        # advance the depth filter with the previous (held) acceleration first
        if self._depth_init and self._is_ok(Source.PRESSURE, t):
            if not was_ok:
                self._accel_usable = False  # the held input is stale: do not use it
            self._predict_depth(t)
        a = self._accel_ned
        if self._is_ok(Source.ATTITUDE, t):
            heading_ok = self._is_ok(Source.HEADING, t)
            psi = self._angle_at(2, t) if heading_ok else 0.0
            _accel_ned_nb(
                self._angle_at(0, t), self._angle_at(1, t), psi, raw[1:], self.cfg.gravity_m_s2,
                self._J, a,
            )  # fmt: skip
            if not heading_ok:
                a[0] = a[1] = math.nan
            self._a_z = float(a[2])
            self._accel_usable = True
        else:
            a[:] = math.nan
            self._accel_usable = False
        return True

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
        dt = t - self._t_pos
        for i, v in ((0, x_m), (1, y_m)):
            if restart:
                _cr_init_nb(self._Xp, self._Pp, i, v, 0.0, self._r_pos, self._v0)
            else:
                _cr_predict_nb(self._Xp, self._Pp, i, dt, self._q_pos)
                _cr_update_nb(self._Xp, self._Pp, i, 0, v, self._r_pos)
        self._t_pos = t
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
        self._xd[0] += shift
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
        o.rates_from_board = _extrapolate_nb(
            t,
            v,
            self._t_depth,
            self._xd,
            accel_on,
            self._a_z,
            self._t_ang,
            self._Xa,
            self._t_pos,
            self._Xp,
            att and st[4] is _OK,
            self._pqr,
            self._J,
            self._scratch3,
            o.eta,
            o.eta_dot,
        )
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
