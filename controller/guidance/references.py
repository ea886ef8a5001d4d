"""Reference trajectories η_d(t), η̇_d(t), η̈_d(t) for the tracking controller.

The paper's Assumption 2 asks for a reference that is bounded with known first and second
derivatives: every generator here gives all three, the derivatives *exact* (analytic
derivatives of the position, never finite differences), into preallocated arrays:

    ref.sample(t, eta_d, eta_d_dot, eta_d_ddot)      # t in s; arrays (6,) float64, filled

Conventions: ``eta = [x, y, z, phi, theta, psi]`` NED, z down (m, rad); rates in m/s,
rad/s; accelerations m/s², rad/s². Time ``t`` is the caller's clock (s); each generator
is anchored at ``t0_s`` (its own time origin). Yaw references are continuous (unwrapped):
they may leave (−π, π], like the estimator's yaw.

Generators: :class:`Hold`, :class:`PaperHeave`, :class:`Waypoints` (minimum-jerk quintic
between waypoints), :class:`Helix`, and :class:`SetpointFollower` (a new target at any
time, reached by a minimum-jerk move from the current reference state within speed and
acceleration limits; targets outside bounds are refused, never clamped).
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.config.guidance import SetpointConfig
from controller.dof import DOF_NAMES
from controller.kinematics import wrap_to_pi

__all__ = [
    "Helix",
    "Hold",
    "PaperHeave",
    "Reference",
    "SetpointConfig",
    "SetpointFollower",
    "SetpointOutOfBoundsError",
    "Waypoints",
    "min_jerk_duration",
    "quintic_coefficients",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Peak speed of a rest-to-rest minimum-jerk move of length d in time T: 1.875 d/T.
MIN_JERK_PEAK_SPEED = 15.0 / 8.0
#: Peak |acceleration| of the same move: (10/√3) d/T² ≈ 5.7735 d/T².
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)

_YAW = 5


def _vec6(a: npt.ArrayLike, name: str) -> FloatArray:
    v = np.array(a, dtype=np.float64)
    if v.shape != (6,):
        raise ValueError(f"{name} must have shape (6,), got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    return v


class Reference(ABC):
    """A reference trajectory: η_d and its exact first and second time derivatives."""

    @abstractmethod
    def sample(
        self, t: float, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        """Fill ``eta_d`` (m, rad), ``eta_d_dot`` (m/s, rad/s), ``eta_d_ddot`` (m/s², rad/s²).

        Args:
            t: time (s), same clock as the generator's ``t0_s``.
            eta_d, eta_d_dot, eta_d_ddot: float64 arrays (6,), overwritten.
        """

    def sample_series(
        self, t: FloatArray, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        """:meth:`sample` at each of the times ``t`` (n,) (s) into the rows of ``eta_d``,
        ``eta_d_dot``, ``eta_d_ddot`` (n, 6): the same values, for a batch run that knows
        its cycle times in advance (subclasses may do it in one compiled call)."""
        for i in range(t.shape[0]):
            self.sample(float(t[i]), eta_d[i], eta_d_dot[i], eta_d_ddot[i])


class Hold(Reference):
    """Constant reference ``eta_d = eta`` (m, rad), zero rates."""

    def __init__(self, eta: npt.ArrayLike) -> None:
        self.eta = _vec6(eta, "eta")

    def sample(
        self, t: float, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        eta_d[:] = self.eta
        eta_d_dot[:] = 0.0
        eta_d_ddot[:] = 0.0

    def sample_series(
        self, t: FloatArray, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        eta_d[:] = self.eta
        eta_d_dot[:] = 0.0
        eta_d_ddot[:] = 0.0


class PaperHeave(Reference):
    """The paper's reference (Section V): ``z_d = z_0 + A (1 − cos ω τ)``, ``τ = t − t0_s``.

    The other DOF hold ``hold`` (and ``z_0 = hold[2]``; the paper: all zero). Before
    ``t0_s`` the reference holds ``hold`` at rest. Note that the paper's reference starts
    with ``z̈_d(0) = A ω²`` (0.099 m/s² for the defaults): the acceleration steps at ``t0_s``.

    Args:
        amplitude_m: A (m); the paper: 1 m (z goes 0 → 2 m → 0).
        omega_rad_s: ω (rad/s); the paper: 0.1π (period 20 s).
        hold: η held in the other DOF (m, rad), shape (6,).
        t0_s: time origin (s).
    """

    def __init__(
        self,
        amplitude_m: float = 1.0,
        omega_rad_s: float = 0.1 * math.pi,
        hold: npt.ArrayLike = (0.0,) * 6,
        t0_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(amplitude_m) and math.isfinite(omega_rad_s) and omega_rad_s > 0):
            raise ValueError("amplitude_m must be finite and omega_rad_s finite and > 0")
        self.amplitude_m = float(amplitude_m)
        self.omega_rad_s = float(omega_rad_s)
        self.hold = _vec6(hold, "hold")
        self.t0_s = float(t0_s)

    def sample(
        self, t: float, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        eta_d[:] = self.hold
        eta_d_dot[:] = 0.0
        eta_d_ddot[:] = 0.0
        tau = t - self.t0_s
        if tau <= 0.0:
            return
        a, w = self.amplitude_m, self.omega_rad_s
        c, s = math.cos(w * tau), math.sin(w * tau)
        eta_d[2] += a * (1.0 - c)
        eta_d_dot[2] = a * w * s
        eta_d_ddot[2] = a * w * w * c


# --------------------------------------------------------------------------- quintics


def quintic_coefficients(
    p0: FloatArray,
    v0: FloatArray,
    a0: FloatArray,
    p1: FloatArray,
    duration_s: float,
    out: FloatArray | None = None,
) -> FloatArray:
    """Coefficients ``c[:, k]`` of ``p(τ) = Σ c_k τ^k`` from (p0, v0, a0) to (p1, 0, 0) in T.

    The minimum-jerk quintic (Flash and Hogan 1985) with given start state and rest at
    the end, per DOF. With ``v0 = a0 = 0`` it is ``p0 + (p1 − p0)(10s³ − 15s⁴ + 6s⁵)``,
    ``s = τ/T``.

    Args:
        p0, v0, a0: start position, velocity, acceleration (6,) (m, m/s, m/s² | rad...).
        p1: end position (6,).
        duration_s: T > 0 (s).
        out: optional (6, 6) array to fill.

    Returns:
        (6, 6) coefficients, row per DOF, column k for τ^k.
    """
    T = float(duration_s)
    if not (math.isfinite(T) and T > 0.0):
        raise ValueError(f"duration_s must be finite and > 0 (got {duration_s!r})")
    c = np.empty((6, 6)) if out is None else out
    h = p1 - p0 - v0 * T - 0.5 * a0 * T * T
    dv = -v0 - a0 * T
    da = -a0
    c[:, 0] = p0
    c[:, 1] = v0
    c[:, 2] = 0.5 * a0
    c[:, 3] = (10.0 * h - 4.0 * dv * T + 0.5 * da * T * T) / T**3
    c[:, 4] = (-15.0 * h + 7.0 * dv * T - da * T * T) / T**4
    c[:, 5] = (6.0 * h - 3.0 * dv * T + 0.5 * da * T * T) / T**5
    return c


@njit(cache=True)
def _quintic_eval_nb(
    C: FloatArray, tau: float, p: FloatArray, v: FloatArray, a: FloatArray
) -> None:
    """Evaluate the quintics ``C`` (6, 6) at ``tau`` (Horner): position, rate, acceleration."""
    for i in range(6):
        c0, c1, c2, c3, c4, c5 = C[i, 0], C[i, 1], C[i, 2], C[i, 3], C[i, 4], C[i, 5]
        p[i] = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        v[i] = c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5)))
        a[i] = 2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5))


@njit(cache=True)
def _waypoints_series_nb(
    times: FloatArray, C: FloatArray, T: FloatArray, etas: FloatArray, t: FloatArray,
    p: FloatArray, v: FloatArray, a: FloatArray,
) -> None:
    """:meth:`Waypoints.sample` at each ``t[i]`` into row ``i`` of ``p``, ``v``, ``a``: the
    segment by bisection, the quintic ``C[k]`` (6, 6) at ``min(max(τ, 0), T[k])``."""
    n_seg = C.shape[0]
    for i in range(t.shape[0]):
        k = np.searchsorted(times, t[i], side="right") - 1
        if k < 0 or k >= n_seg:
            row = 0 if k < 0 else etas.shape[0] - 1
            for j in range(6):
                p[i, j] = etas[row, j]
                v[i, j] = 0.0
                a[i, j] = 0.0
            continue
        tau = t[i] - times[k]
        if tau >= T[k]:
            _quintic_eval_nb(C[k], T[k], p[i], v[i], a[i])
            for j in range(6):
                v[i, j] = 0.0
                a[i, j] = 0.0
        else:
            _quintic_eval_nb(C[k], max(tau, 0.0), p[i], v[i], a[i])


def warm_reference_kernels() -> None:
    """Compile (or load from numba's cache) this module's kernels, off the control loop."""
    z = np.zeros(6)
    _quintic_eval_nb(np.zeros((6, 6)), 0.0, z, z.copy(), z.copy())
    _eval_segment(np.zeros((6, 6)), 1.0, 0.0, z, z.copy(), z.copy())


@njit(cache=True)
def _eval_segment(
    C: FloatArray, T: float, tau: float, p: FloatArray, v: FloatArray, a: FloatArray
) -> None:
    """One segment's quintic ``C`` at ``tau`` (s from its start) into ``p``, ``v``, ``a``;
    from ``T`` on at rest at its end (one compiled call: the loop's per-cycle sample)."""
    if tau >= T:  # at rest at the end: exactly p1, zero rate and acceleration
        _quintic_eval_nb(C, T, p, v, a)
        for i in range(6):
            v[i] = 0.0
            a[i] = 0.0
    else:
        _quintic_eval_nb(C, max(tau, 0.0), p, v, a)


def min_jerk_duration(distance: FloatArray, max_speed: FloatArray, max_accel: FloatArray) -> float:
    """Shortest T (s) of a synchronised rest-to-rest minimum-jerk move within the limits.

    Per DOF ``T ≥ 1.875 |d|/v_max`` and ``T ≥ sqrt(5.7735 |d|/a_max)``; the move is as
    slow as its slowest DOF. Returns 0 for a zero move.
    """
    d = np.abs(distance)
    t_v = MIN_JERK_PEAK_SPEED * d / max_speed
    t_a = np.sqrt(MIN_JERK_PEAK_ACCEL * d / max_accel)
    return float(max(t_v.max(), t_a.max()))


class Waypoints(Reference):
    """Waypoints joined by minimum-jerk quintics: rest (zero rate and acceleration) at each.

    Before the first waypoint's time the reference holds it; after the last, it holds
    the last. Yaw goes the short way between consecutive waypoints (the waypoint yaws are
    made continuous: a waypoint at −170° after one at 170° is reached through 180°).

    Args:
        points: ``[(time_s, eta), ...]`` with times relative to ``t0_s`` and strictly
            increasing, or with ``durations=True``, ``[(duration_s, eta), ...]`` where each
            duration is the time from the previous waypoint (for the first: from ``t0_s``).
            ``eta`` (6,) in m, rad. At least one point.
        t0_s: time origin (s).
        durations: interpret the times as durations.
    """

    def __init__(
        self,
        points: Sequence[tuple[float, npt.ArrayLike]],
        *,
        t0_s: float = 0.0,
        durations: bool = False,
    ) -> None:
        if len(points) < 1:
            raise ValueError("Waypoints needs at least one point")
        times: list[float] = []
        acc = 0.0
        for k, (tk, _) in enumerate(points):
            tk = float(tk)
            if not math.isfinite(tk):
                raise ValueError(f"waypoint {k}: time must be finite (got {tk!r})")
            if durations:
                if tk < 0.0 or (k > 0 and tk == 0.0):
                    raise ValueError(f"waypoint {k}: duration must be > 0 s (got {tk!r})")
                acc += tk
                tk = acc
            elif k > 0 and not tk > times[-1]:
                raise ValueError(
                    f"waypoint {k}: time {tk!r} s must be > the previous one ({times[-1]!r} s)"
                )
            times.append(tk)
        etas = np.array([_vec6(e, f"waypoint {k} eta") for k, (_, e) in enumerate(points)])
        for k in range(1, len(etas)):  # continuous yaw, the short way
            etas[k, _YAW] = etas[k - 1, _YAW] + wrap_to_pi(etas[k, _YAW] - etas[k - 1, _YAW])
        self.t0_s = float(t0_s)
        self.times_s = tuple(t + self.t0_s for t in times)
        self.etas = etas
        zero = np.zeros(6)
        self._C = [
            quintic_coefficients(etas[k], zero, zero, etas[k + 1], times[k + 1] - times[k])
            for k in range(len(etas) - 1)
        ]
        self._T = [times[k + 1] - times[k] for k in range(len(etas) - 1)]

    @property
    def end_time_s(self) -> float:
        """Time of the last waypoint (s)."""
        return self.times_s[-1]

    def sample(
        self, t: float, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        k = bisect.bisect_right(self.times_s, t) - 1
        if k < 0 or k >= len(self._C):
            eta_d[:] = self.etas[0 if k < 0 else -1]
            eta_d_dot[:] = 0.0
            eta_d_ddot[:] = 0.0
            return
        _eval_segment(self._C[k], self._T[k], t - self.times_s[k], eta_d, eta_d_dot, eta_d_ddot)

    def sample_series(
        self, t: FloatArray, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        if not self._C:
            eta_d[:] = self.etas[0]
            eta_d_dot[:] = 0.0
            eta_d_ddot[:] = 0.0
            return
        _waypoints_series_nb(np.array(self.times_s), np.array(self._C), np.array(self._T),
                             self.etas, np.ascontiguousarray(t, dtype=np.float64), eta_d,
                             eta_d_dot, eta_d_ddot)  # fmt: skip


class Helix(Reference):
    """A helix about a vertical axis, at constant speed.

    ``x = x_c + R cos(χ)``, ``y = y_c + R sin(χ)``, ``z = z_0 + w τ`` with
    ``χ = χ_0 + Ω τ``, ``τ = t − t0_s``. Ω > 0 turns clockwise seen from above (NED).
    Yaw either faces along the path (tangent: ``ψ = χ + sign(Ω) π/2``, continuous, rate Ω)
    or is held at a fixed value. The helix is defined for all t (also before ``t0_s``):
    it starts at speed, so join it with a :class:`SetpointFollower` or :class:`Waypoints`.

    Args:
        centre_m: ``(x_c, y_c, z_0)`` (m): the axis and the depth at ``τ = 0``.
        radius_m: R > 0 (m).
        vertical_speed_m_s: w (m/s), positive = descending.
        angular_rate_rad_s: Ω (rad/s); nonzero when the yaw is tangent.
        phase_rad: χ_0 (rad), the bearing of the vehicle from the axis at ``τ = 0``.
        yaw_rad: fixed yaw (rad), or None for tangent yaw.
        roll_rad, pitch_rad: held (rad).
        t0_s: time origin (s).
    """

    def __init__(
        self,
        centre_m: Sequence[float],
        radius_m: float,
        vertical_speed_m_s: float,
        angular_rate_rad_s: float,
        *,
        phase_rad: float = 0.0,
        yaw_rad: float | None = None,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
        t0_s: float = 0.0,
    ) -> None:
        c = np.array(centre_m, dtype=np.float64)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise ValueError(f"centre_m must be 3 finite numbers, got {centre_m!r}")
        nums = (radius_m, vertical_speed_m_s, angular_rate_rad_s, phase_rad, roll_rad, pitch_rad)
        if not all(math.isfinite(v) for v in nums):
            raise ValueError("Helix parameters must be finite")
        if not radius_m > 0.0:
            raise ValueError(f"radius_m must be > 0 (got {radius_m!r})")
        if yaw_rad is None and angular_rate_rad_s == 0.0:
            raise ValueError("tangent yaw needs angular_rate_rad_s != 0 (or give yaw_rad)")
        if yaw_rad is not None and not math.isfinite(yaw_rad):
            raise ValueError("yaw_rad must be finite")
        self.centre_m = c
        self.radius_m = float(radius_m)
        self.vertical_speed_m_s = float(vertical_speed_m_s)
        self.angular_rate_rad_s = float(angular_rate_rad_s)
        self.phase_rad = float(phase_rad)
        self.yaw_rad = None if yaw_rad is None else float(yaw_rad)
        self.roll_rad = float(roll_rad)
        self.pitch_rad = float(pitch_rad)
        self.t0_s = float(t0_s)

    def sample(
        self, t: float, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        tau = t - self.t0_s
        R, w = self.radius_m, self.angular_rate_rad_s
        chi = self.phase_rad + w * tau
        c, s = math.cos(chi), math.sin(chi)
        eta_d[0] = self.centre_m[0] + R * c
        eta_d[1] = self.centre_m[1] + R * s
        eta_d[2] = self.centre_m[2] + self.vertical_speed_m_s * tau
        eta_d[3] = self.roll_rad
        eta_d[4] = self.pitch_rad
        eta_d_dot[0] = -R * w * s
        eta_d_dot[1] = R * w * c
        eta_d_dot[2] = self.vertical_speed_m_s
        eta_d_dot[3] = 0.0
        eta_d_dot[4] = 0.0
        eta_d_ddot[0] = -R * w * w * c
        eta_d_ddot[1] = -R * w * w * s
        eta_d_ddot[2] = 0.0
        eta_d_ddot[3] = 0.0
        eta_d_ddot[4] = 0.0
        eta_d_ddot[5] = 0.0
        if self.yaw_rad is None:
            eta_d[5] = chi + math.copysign(0.5 * math.pi, w)
            eta_d_dot[5] = w
        else:
            eta_d[5] = self.yaw_rad
            eta_d_dot[5] = 0.0


# --------------------------------------------------------------------------- setpoints


class SetpointOutOfBoundsError(ValueError):
    """A setpoint target lies outside the configured bounds (it is refused, not clamped).

    Attributes:
        dof: name of the first offending DOF (``"x"`` … ``"yaw"``), or ``"eta"`` for a
            malformed/non-finite target.
        value: the refused value (m or rad).
        low, high: the admissible interval.
    """

    def __init__(self, dof: str, value: float, low: float, high: float, unit: str) -> None:
        self.dof = dof  # first offending DOF
        self.value = value
        self.low = low
        self.high = high
        where = f"{value:g} {unit} is outside [{low:g}, {high:g}] {unit}"
        if not math.isfinite(value):
            where = f"{value:g} is not finite"
        super().__init__(f"setpoint refused: {dof} = {where}")


_PEAK_CHECK_POINTS = 101  # samples of a planned move checked against the limits
_STRETCH = 1.15  # duration grid: geometric steps of 15 %...
_STRETCH_STEPS = 32  # ... at most 32 of them (x 88)


class SetpointFollower(Reference):
    """Moves smoothly to a target that may change at any time (MAVLink setpoints).

    On :meth:`set_target` the reference plans from its *current* state (position, rate and
    acceleration at that instant, so the reference stays C²) to the target at rest, all
    DOF arriving together:

    1. one minimum-jerk quintic, with the shortest duration on a grid (from the
       rest-to-rest closed form :func:`min_jerk_duration`, at least ``min_duration_s``,
       then in steps of 15 %) whose sampled speed and acceleration stay within
       ``max_speed``/``max_accel`` in every DOF;
    2. if no single quintic complies (typically: moving fast away from the new target),
       a braking quartic to rest (``p_s = p0 + v0 T/2 + a0 T²/12``: monotone velocity
       decay) followed by a rest-to-rest minimum-jerk move to the target.

    :attr:`within_limits` says whether the plan met the limits (it can fail only when the
    reference state itself was outside them). A move started in motion may overshoot its
    target slightly; only targets are bounded. Planning costs up to about a millisecond:
    call it per new setpoint, not per control cycle.

    Args:
        cfg: bounds and limits.
        initial_eta: start (and first target) (6,), at rest (m, rad); must be in bounds.
        t0_s: time of the start (s).
    """

    def __init__(self, cfg: SetpointConfig, initial_eta: npt.ArrayLike, t0_s: float = 0.0) -> None:
        self.cfg = cfg
        self._vmax = np.array(cfg.max_speed)
        self._amax = np.array(cfg.max_accel)
        eta0 = self._check_target(_vec6(initial_eta, "initial_eta"))
        self._target = eta0.copy()
        zero = np.zeros(6)
        # plan: list of (t_start_s, duration_s, coefficients (6, 6)); held after the last
        self._plan: list[tuple[float, float, FloatArray]] = [
            (float(t0_s), 1.0, quintic_coefficients(eta0, zero, zero, eta0, 1.0))
        ]
        self._p = np.zeros(6)
        self._v = np.zeros(6)
        self._a = np.zeros(6)
        self._taus = np.linspace(0.0, 1.0, _PEAK_CHECK_POINTS)
        self._vpow = np.arange(1.0, 6.0)
        self._apow = np.array([2.0, 6.0, 12.0, 20.0])
        self.within_limits = True

    @property
    def target(self) -> FloatArray:
        """The current target (6,) (m, rad; yaw continuous, as reached). A copy."""
        return self._target.copy()

    @property
    def arrival_time_s(self) -> float:
        """When the current move ends (s)."""
        t, T, _ = self._plan[-1]
        return t + T

    def _check_target(self, eta: FloatArray) -> FloatArray:
        cfg = self.cfg
        for i in range(3):
            lo, hi = cfg.position_min_m[i], cfg.position_max_m[i]
            if not lo <= eta[i] <= hi:
                raise SetpointOutOfBoundsError(DOF_NAMES[i], float(eta[i]), lo, hi, "m")
        for i, lim in ((3, cfg.roll_limit_rad), (4, cfg.pitch_limit_rad)):
            if not abs(eta[i]) <= lim:
                raise SetpointOutOfBoundsError(DOF_NAMES[i], float(eta[i]), -lim, lim, "rad")
        return eta

    def set_target(
        self, t: float, eta_target: npt.ArrayLike, mask: npt.ArrayLike | None = None
    ) -> float:
        """Start moving at ``t`` (s) towards ``eta_target`` (6,) (m, rad).

        Args:
            t: time of the request (s).
            eta_target: the new target; yaw any value (reached the short way).
            mask: optional (6,) bools: only these DOF take the new target, the others keep
                the previous one (their entries of ``eta_target`` are ignored).

        Returns:
            The duration of the move (s), from ``t`` to arrival.

        Raises:
            SetpointOutOfBoundsError: a target outside the bounds, or non-finite (the
                current move goes on unchanged).
            ValueError: wrong shapes.
        """
        raw = np.array(eta_target, dtype=np.float64)
        if raw.shape != (6,):
            raise ValueError(f"eta_target must have shape (6,), got {raw.shape}")
        m = np.ones(6, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if m.shape != (6,):
            raise ValueError(f"mask must have shape (6,), got {m.shape}")
        new = np.where(m, raw, self._target)
        bad = np.flatnonzero(~np.isfinite(new))
        if bad.size:
            i = int(bad[0])
            raise SetpointOutOfBoundsError(DOF_NAMES[i], float(new[i]), -math.inf, math.inf, "")
        self._check_target(new)
        t = float(t)
        p0, v0, a0 = self._p.copy(), self._v.copy(), self._a.copy()
        self.sample(t, p0, v0, a0)
        if m[_YAW]:
            new[_YAW] = p0[_YAW] + wrap_to_pi(float(new[_YAW] - p0[_YAW]))
        t_min = max(min_jerk_duration(new - p0, self._vmax, self._amax), self.cfg.min_duration_s)
        direct = self._search(p0, v0, a0, new, t_min)
        if direct is not None:
            T, C = direct
            self._plan = [(t, T, C)]
            self.within_limits = True
        else:
            self._plan_with_brake(t, p0, v0, a0, new)
        self._target = new
        return self.arrival_time_s - t

    def _search(
        self, p0: FloatArray, v0: FloatArray, a0: FloatArray, p1: FloatArray, T: float
    ) -> tuple[float, FloatArray] | None:
        for _ in range(_STRETCH_STEPS):
            C = quintic_coefficients(p0, v0, a0, p1, T)
            if self._worst_ratio(C, T) <= 1.0 + 1e-9:
                return T, C
            T *= _STRETCH
        return None

    def _plan_with_brake(
        self, t: float, p0: FloatArray, v0: FloatArray, a0: FloatArray, p1: FloatArray
    ) -> None:
        # braking time: at least what the speed and acceleration to shed ask for
        T = max(
            float(np.max(1.5 * np.abs(v0) / self._amax)),
            float(np.max(np.sqrt(np.abs(a0) / self._amax))),
            self.cfg.min_duration_s,
        )
        best: tuple[float, float, FloatArray] | None = None
        for _ in range(_STRETCH_STEPS):
            p_s = p0 + 0.5 * v0 * T + a0 * T * T / 12.0
            C = quintic_coefficients(p0, v0, a0, p_s, T)
            worst = self._worst_ratio(C, T)
            if best is None or worst < best[0]:
                best = (worst, T, C)
            if worst <= 1.0 + 1e-9:
                break
            T *= _STRETCH
        assert best is not None
        worst, T_s, C_s = best
        p_s = C_s[:, 0] + T_s * (C_s[:, 1] + T_s * (C_s[:, 2] + T_s * (
            C_s[:, 3] + T_s * (C_s[:, 4] + T_s * C_s[:, 5]))))  # fmt: skip
        zero = np.zeros(6)
        T_g = max(min_jerk_duration(p1 - p_s, self._vmax, self._amax), self.cfg.min_duration_s)
        C_g = quintic_coefficients(p_s, zero, zero, p1, T_g)
        self._plan = [(t, T_s, C_s), (t + T_s, T_g, C_g)]
        self.within_limits = worst <= 1.0 + 1e-9

    def _worst_ratio(self, C: FloatArray, T: float) -> float:
        """Largest sampled |v|/v_max or |a|/a_max over the quintic ``C`` on [0, T]."""
        tau = self._taus * T
        v = np.polynomial.polynomial.polyval(tau, (C[:, 1:] * self._vpow).T)
        a = np.polynomial.polynomial.polyval(tau, (C[:, 2:] * self._apow).T)
        rv = np.abs(v).max(axis=1) / self._vmax
        ra = np.abs(a).max(axis=1) / self._amax
        return float(max(rv.max(), ra.max()))

    def sample(
        self, t: float, eta_d: FloatArray, eta_d_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        plan = self._plan
        k = 0
        while k + 1 < len(plan) and t >= plan[k + 1][0]:
            k += 1
        t0, T, C = plan[k]
        _eval_segment(C, T, t - t0, eta_d, eta_d_dot, eta_d_ddot)
