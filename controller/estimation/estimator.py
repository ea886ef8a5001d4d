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

Hot path. Every ``on_*`` call and ``estimate(t)`` is one compiled call
(:mod:`controller.estimation.kernels`, which holds the whole sample path: bookkeeping and
filters) on preallocated state arrays; nothing is allocated (the :class:`EstimatorOutput`
returned every time is the same object). The batch simulator runs the same kernels.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt

from controller.config.estimation import EstimatorConfig
from controller.config.vehicle import VehicleConfig
from controller.dof import DOF_NAMES
from controller.estimation import kernels as K  # noqa: N812 (the kernels module, short)
from controller.estimation.health import Source, SourceStatus

__all__ = [
    "EstimatorOutput",
    "StateEstimator",
    "SurfaceCaptureError",
]

log = logging.getLogger("rov.estimation")

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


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
        disturbance: the filters' ``d`` (m/s², rad/s², earth frame, shape (6,)): the
            acceleration the nominal model does not explain, with the commanded wrench
            (the whole acceleration without a model); 0 on an invalid DOF.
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
        "disturbance",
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

    def __init__(self, counters: npt.NDArray[np.int64], raw: FloatArray, accel_ned: FloatArray,
                 eta: FloatArray, eta_dot: FloatArray, valid: BoolArray,
                 disturbance: FloatArray) -> None:  # fmt: skip
        self.t = math.nan
        self.eta: FloatArray = eta
        self.eta_dot: FloatArray = eta_dot
        self.valid: BoolArray = valid
        self.disturbance: FloatArray = disturbance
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


#: SourceStatus by the kernels' ST_* code
_STATUS_OF_CODE = (SourceStatus.OK, SourceStatus.STALE, SourceStatus.OUT_OF_RANGE,
                   SourceStatus.FROZEN, SourceStatus.NEVER_SEEN)  # fmt: skip
assert [_STATUS_OF_CODE[c] for c in (K.ST_OK, K.ST_STALE, K.ST_OUT_OF_RANGE, K.ST_FROZEN,
                                     K.ST_NEVER_SEEN)] == list(_STATUS_OF_CODE)  # fmt: skip


class StateEstimator:
    """Fuses the board's sensor streams into η, η̇ and their validity (see module doc).

    Feed samples with the ``on_*`` methods (each returns True when the sample was
    accepted), the commanded body wrench with :meth:`on_command`, and ask
    :meth:`estimate` once per control cycle. Each is one compiled call on the state
    arrays :attr:`state` (:mod:`controller.estimation.kernels`).

    Args:
        cfg: the estimator's configuration.
        model: the nominal vehicle model for the process model; ``None`` (or
            ``cfg.command_model`` false): the filters run without it (``a_m = 0``).
    """

    def __init__(self, cfg: EstimatorConfig, model: NominalModel | None = None) -> None:
        self.cfg = cfg
        self.model = model if cfg.command_model else None
        m = self.model
        #: the kernels' state tuple (see :mod:`controller.estimation.kernels`)
        self.state: K.EstimatorState = K.new_state(
            cfg, None if m is None else m.mass, None if m is None else m.d_lin,
            None if m is None else m.d_quad, 0.0 if m is None else m.lag_s)  # fmt: skip
        #: the kernels' output tuple ``(eta, eta_dot, valid, ostat, disturbance)``
        self.out_arrays: K.EstimatorOut = K.new_output()
        E = self.state
        self._F, self._N, self._S, self._Q = E[0], E[1], E[2], E[3]
        self._Xf, self._ring = E[6], E[13]
        eta, eta_dot, valid, self._ostat, dist = self.out_arrays
        self._ostat_bytes = b""  # the codes the output's statuses were last filled from
        self._out = EstimatorOutput(E[4], E[5], E[12][K.V3_ACCEL_NED], eta, eta_dot, valid,
                                    dist)  # fmt: skip
        self._out.surface_pressure_Pa = cfg.surface_pressure_Pa

    # ------------------------------------------------------------------ counters

    @property
    def commands(self) -> int:
        """Commands taken by the process model."""
        return int(self._N[K.N_COMMANDS])

    @property
    def depth_resets(self) -> int:
        """Depth filter restarts on an implausible pressure jump."""
        return int(self._N[K.N_DEPTH_RESETS])

    def status(self, source: Source, t: float) -> SourceStatus:
        """Status of ``source`` at time ``t`` (s)."""
        Q, S = self._Q, self._S
        if not Q[source, K.Q_SEEN]:
            return _NEVER
        if Q[source, K.Q_FROZEN]:
            return SourceStatus.FROZEN
        if t - S[source, K.S_LAST_GOOD] <= S[source, K.S_TIMEOUT]:
            return _OK
        return _OOR if Q[source, K.Q_REJECTED] else _STALE

    # ------------------------------------------------------------------ inputs

    def on_command(self, t: float, tau_body: FloatArray) -> bool:
        """The body wrench (N, N·m) the service commanded at ``t`` (s), acting from ``t``.

        The filters are predicted to ``t`` under the previous command; the wrench then
        reaches the water through the rotors' first-order lag, and the nominal model turns
        it into the model acceleration ``a_m`` held until the next command. Non-finite
        values count as zero. Ignored without a model. No allocation.
        """
        return bool(K.est_command_nb(self.state, t, tau_body))

    def on_pressure(self, t: float, pressure_Pa: float, temperature_C: float) -> bool:
        """Absolute pressure (Pa) and sensor temperature (°C) at time ``t`` (s).

        Rejected unless finite, ``pressure_min_Pa ≤ P ≤ pressure_max_Pa`` and
        ``temperature_min_C ≤ T ≤ temperature_max_C`` (a wild temperature flags a
        corrupted sample). Depth ``z = (P − P_surface)/(ρ g)`` (m, down). A depth that
        jumps more than ``depth_reset_innovation_m`` from the prediction restarts the depth
        filter (logged, counted in :attr:`depth_resets`).
        """
        resets = self._N[K.N_DEPTH_RESETS]
        ok = bool(K.est_pressure_nb(self.state, t, pressure_Pa, temperature_C))
        if self._N[K.N_DEPTH_RESETS] != resets:
            self.log_depth_reset()
        return ok

    def log_depth_reset(self) -> None:
        """Log the depth filter's last restart (a caller that fused the pressure sample
        through the kernels saw :attr:`depth_resets` change)."""
        log.warning(
            "depth filter restarted: pressure-depth %.2f m is %.2f m from the prediction",
            self._out.raw[Source.PRESSURE, 3], self._F[K.F_LAST_JUMP],
        )  # fmt: skip

    def on_attitude(self, t: float, roll_rad: float, pitch_rad: float) -> bool:
        """Roll φ and pitch θ (rad) at time ``t`` (s); rejected beyond the configured limits."""
        return bool(K.est_attitude_nb(self.state, t, roll_rad, pitch_rad))

    def on_heading(self, t: float, heading_rad: float) -> bool:
        """Compass heading (rad) in (−π, π] at time ``t`` (s).

        Unwrapped into a continuous yaw ψ: each heading is taken on the branch nearest to
        the previous one, so a turn through ±180° continues past ±π. Headings outside
        [−π, π] (by more than 1e-6 rad; e.g. degrees, or [0, 2π)) are rejected.
        """
        return bool(K.est_heading_nb(self.state, t, heading_rad))

    def on_angular_rate(self, t: float, p_rad_s: float, q_rad_s: float, r_rad_s: float) -> bool:
        """Body angular rates p, q, r (rad/s) at time ``t`` (s) (optional source).

        While fresh and with a valid attitude, their Euler rates ``T(φ, θ)[p, q, r]`` are
        fused into the rate states of the angle filters (a direct measurement of ``v``).
        """
        return bool(K.est_rates_nb(self.state, t, p_rad_s, q_rad_s, r_rad_s))

    def on_accel(self, t: float, ax_m_s2: float, ay_m_s2: float, az_m_s2: float) -> bool:
        """Specific force ``f`` (m/s², body frame, gravity included) at time ``t`` (s).

        Level and at rest the accelerometer reads ``(0, 0, −g)`` (z down). The earth-frame
        acceleration ``R f + [0, 0, g]`` is fused as a measurement of ``a_m + d + b``: its
        z component when the attitude is valid, x and y when the heading is valid too (the
        x, y bias states turned with the yaw first: the bias is fixed in the body).
        Rejected if non-finite or any component exceeds ``accel_limit_m_s2``.
        """
        return bool(K.est_accel_nb(self.state, t, ax_m_s2, ay_m_s2, az_m_s2))

    def on_position(self, t: float, x_m: float, y_m: float) -> bool:
        """NED position x, y (m) from a DVL/USBL at time ``t`` (s) (optional source)."""
        return bool(K.est_position_nb(self.state, t, x_m, y_m))

    # ------------------------------------------------------------------ surface pressure

    @property
    def surface_pressure_Pa(self) -> float:
        """The surface pressure used for depth (Pa)."""
        return float(self._F[K.F_SURFACE])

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
        F = self._F
        old = float(F[K.F_SURFACE])
        F[K.F_SURFACE] = float(pressure_Pa)
        self._out.surface_pressure_Pa = float(pressure_Pa)
        shift = (old - float(pressure_Pa)) / F[K.F_RHO_G]
        self._Xf[2, 0] += shift
        self._out.raw[Source.PRESSURE, 3] += shift
        log.info("surface pressure set to %.1f Pa (was %.1f Pa)", pressure_Pa, old)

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
        ring_t, ring_p = self._ring[0], self._ring[1]
        sel = (ring_t >= t - w) & (ring_t <= t)
        n = int(np.count_nonzero(sel))
        need = self.cfg.surface_capture_min_samples
        if n < need:
            raise SurfaceCaptureError(
                f"surface capture: {n} accepted pressure samples in the last {w:g} s, need {need}"
            )
        p = ring_p[sel]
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
        keep). One compiled call, no allocation.
        """
        K.est_estimate_nb(self.state, self.out_arrays, t)
        o = self._out
        o.t = t
        code = self._ostat
        b = code.tobytes()
        if b != self._ostat_bytes:  # the statuses and flags, refilled when one changed
            self._ostat_bytes = b
            st = o.status
            for s in range(6):
                st[s] = _STATUS_OF_CODE[code[s]]
            o.accel_fused = bool(code[K.O_ACCEL_FUSED])
            o.rates_from_board = bool(code[K.O_RATES_FROM_BOARD])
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
                age = t - float(self._S[s, K.S_LAST_GOOD])
                last = "none accepted" if math.isinf(age) else f"last accepted {age:.3f} s ago"
                why = f"{name} {st.value} ({last}, timeout {self._S[s, K.S_TIMEOUT]:g} s)"
            clauses.append(f"{dofs}: {why}")
        return "; ".join(clauses)

    @staticmethod
    def _dof_sources() -> tuple[Source, ...]:
        P, A, H = Source.POSITION, Source.ATTITUDE, Source.HEADING
        return (P, P, Source.PRESSURE, A, A, H)
