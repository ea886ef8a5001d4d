"""Seeded, reproducible environmental disturbances for the Ariana-I plant.

The paper (Section V) says only: "the disturbance signal which is acted on the heave
motion is produced by a random source. Other disturbance forces are in the range of
+-5 N and moments in the range of +-1 N*m". This module makes that concrete:

- **Random wrench**: one first-order Gauss-Markov (Ornstein-Uhlenbeck) process per DOF,
  ``dX = -(X - mean)/T dt + sigma sqrt(2/T) dW``, with stationary standard deviation
  ``sigma`` and time constant ``T`` (s). It is advanced with the *exact* discretisation
  ``X_k+1 = mean + a (X_k - mean) + sigma sqrt(1 - a^2) xi``, ``a = exp(-dt/T)``, so its
  statistics do not depend on the step ``dt``. The process starts from its stationary
  distribution. The *output* is clipped to ``+-bound``; the internal process is not
  (clipping the state would make it stick to the bounds).
- **Tether**: a constant plus slowly sinusoidal pull ``F(t)`` (N) applied at an attachment
  point ``r`` (m, body frame), in body or NED axes; wrench ``[F_b; r x F_b]``.
- **Ocean current** (NED, m/s): constant + step + slow sinusoid, consumed by the plant
  (``hil_sim.plant``, input slice ``U_CURRENT``), not part of ``P``.

Sign convention: ``sample`` returns ``P`` as it appears in the paper's model
``M nu_dot + C nu + D nu + g + P = tau``, i.e. ``P`` is *subtracted* from ``tau``. The random
processes are symmetric, so their sign is immaterial; the tether's physical pull ``F``
contributes ``P = -[F_b; r x F_b]``.

Randomness comes only from ``numpy.random.default_rng(seed)``: the same settings, seed and
sequence of ``(t, dt)`` calls give bit-identical outputs. Without a tether, :meth:`sample`
draws the random wrench :data:`SERIES_STEPS` steps ahead in one compiled call
(:meth:`DisturbanceGenerator.random_wrench_series`) and hands the steps out one by one: the
same numbers as one draw per step (one ``standard_normal`` call for n steps gives the
numbers n calls give), at a tenth of the cost of the per-step numpy arithmetic; a change of
``dt`` replays the steps used from the saved generator state and goes on from there.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.kinematics import rzyx

__all__ = [
    "SERIES_STEPS",
    "CurrentSettings",
    "DisturbanceGenerator",
    "DisturbanceSettings",
    "RandomWrenchSettings",
    "TetherFrame",
    "TetherSettings",
]

FloatArray = npt.NDArray[np.float64]
Vec3 = tuple[float, float, float]

_ZERO3: Vec3 = (0.0, 0.0, 0.0)

#: steps of the random wrench :meth:`DisturbanceGenerator.sample` draws at once (1 s at 1 kHz)
SERIES_STEPS = 1000


@njit(cache=True)
def _ou_nb(state: npt.NDArray[np.float64], mean: npt.NDArray[np.float64],
           a: npt.NDArray[np.float64], c: npt.NDArray[np.float64],
           bound: npt.NDArray[np.float64], xi: npt.NDArray[np.float64],
           out: npt.NDArray[np.float64]) -> None:  # fmt: skip
    """``out[k] = clip(state_k)``; ``state_{k+1} = mean + a (state_k − mean) + c ξ_k``: the
    arithmetic of :meth:`DisturbanceGenerator.sample`, in its order."""
    for k in range(out.shape[0]):
        for i in range(6):
            s = state[i]
            b = bound[i]
            out[k, i] = -b if s < -b else (b if s > b else s)
            state[i] = mean[i] + a[i] * (s - mean[i]) + c[i] * xi[k, i]


def _vec3(value: Vec3, name: str, *, nonneg: bool = False, allow_inf: bool = False) -> None:
    if len(value) != 3:
        raise ValueError(f"{name} must have 3 entries, got {len(value)}")
    for i, v in enumerate(value):
        f = float(v)
        if math.isnan(f) or (math.isinf(f) and not allow_inf):
            raise ValueError(f"{name}[{i}] must be finite, got {v!r}")
        if nonneg and f < 0.0:
            raise ValueError(f"{name}[{i}] must be >= 0, got {v!r}")


def _positive_time(value: float, name: str, *, allow_inf: bool) -> None:
    f = float(value)
    if math.isnan(f) or f <= 0.0 or (math.isinf(f) and not allow_inf):
        kind = "positive" if allow_inf else "positive finite"
        raise ValueError(f"{name} must be a {kind} time in s, got {value!r}")


@dataclass(frozen=True)
class RandomWrenchSettings:
    """Per-DOF Gauss-Markov processes for the random part of ``P`` (body frame).

    Index order: forces (surge X, sway Y, heave Z) and moments (roll K, pitch M, yaw N).

    Attributes:
        force_std_N: stationary standard deviation of the forces (N), >= 0.
        force_time_constant_s: correlation time constants of the forces (s), > 0.
        force_bound_N: output clip ``|P_i| <= bound`` of the forces (N), >= 0 (inf: none).
        moment_std_Nm: stationary standard deviation of the moments (N*m), >= 0.
        moment_time_constant_s: correlation time constants of the moments (s), > 0.
        moment_bound_Nm: output clip of the moments (N*m), >= 0 (inf: none).
        force_mean_N: process means of the forces (N); ``|mean| <= bound``.
        moment_mean_Nm: process means of the moments (N*m); ``|mean| <= bound``.
    """

    force_std_N: Vec3
    force_time_constant_s: Vec3
    force_bound_N: Vec3
    moment_std_Nm: Vec3
    moment_time_constant_s: Vec3
    moment_bound_Nm: Vec3
    force_mean_N: Vec3 = _ZERO3
    moment_mean_Nm: Vec3 = _ZERO3

    def __post_init__(self) -> None:
        for name in ("force_std_N", "moment_std_Nm"):
            _vec3(getattr(self, name), name, nonneg=True)
        for name in ("force_bound_N", "moment_bound_Nm"):
            _vec3(getattr(self, name), name, nonneg=True, allow_inf=True)
        for name in ("force_mean_N", "moment_mean_Nm"):
            _vec3(getattr(self, name), name)
        for name in ("force_time_constant_s", "moment_time_constant_s"):
            values = getattr(self, name)
            _vec3(values, name, nonneg=True)
            for i, v in enumerate(values):
                _positive_time(v, f"{name}[{i}]", allow_inf=False)
        mean = np.array(self.force_mean_N + self.moment_mean_Nm, dtype=np.float64)
        bound = np.array(self.force_bound_N + self.moment_bound_Nm, dtype=np.float64)
        if (np.abs(mean) > bound).any():
            raise ValueError(f"|mean| must not exceed bound: mean {mean}, bound {bound}")

    @classmethod
    def paper(cls) -> RandomWrenchSettings:
        """The paper's ranges: surge/sway forces within +-5 N, moments within +-1 N*m.

        The paper gives no statistics, so these are choices: std = half the bound (clip at
        2 sigma, about 4.6 % of the time), time constant 2 s. Heave ("a random source", no
        range given): std 5 N, clipped at +-15 N, time constant 2 s.
        """
        return cls(
            force_std_N=(2.5, 2.5, 5.0),  # N
            force_time_constant_s=(2.0, 2.0, 2.0),  # s
            force_bound_N=(5.0, 5.0, 15.0),  # N
            moment_std_Nm=(0.5, 0.5, 0.5),  # N*m
            moment_time_constant_s=(2.0, 2.0, 2.0),  # s
            moment_bound_Nm=(1.0, 1.0, 1.0),  # N*m
        )


class TetherFrame(enum.Enum):
    """Axes in which the tether force is given."""

    BODY = "body"
    NED = "ned"


@dataclass(frozen=True)
class TetherSettings:
    """Tether (umbilical) pull ``F(t) = force_N + variation_amplitude_N sin(2 pi t / T)``.

    Attributes:
        force_N: constant part of the physical pull on the vehicle (N), (3,).
        attachment_body_m: attachment point in the body frame (m), (3,); the moment is
            ``r x F_b`` (N*m).
        frame: axes of ``force_N`` and ``variation_amplitude_N``; with ``NED`` the force is
            rotated into the body frame with the vehicle attitude passed to ``sample``.
        variation_amplitude_N: amplitude of the slow sinusoidal part (N), (3,).
        variation_period_s: its period ``T`` (s), > 0 (inf: constant pull).
    """

    force_N: Vec3
    attachment_body_m: Vec3 = _ZERO3
    frame: TetherFrame = TetherFrame.BODY
    variation_amplitude_N: Vec3 = _ZERO3
    variation_period_s: float = math.inf

    def __post_init__(self) -> None:
        _vec3(self.force_N, "force_N")
        _vec3(self.attachment_body_m, "attachment_body_m")
        _vec3(self.variation_amplitude_N, "variation_amplitude_N")
        _positive_time(self.variation_period_s, "variation_period_s", allow_inf=True)
        if not isinstance(self.frame, TetherFrame):
            raise ValueError(f"frame must be a TetherFrame, got {self.frame!r}")


@dataclass(frozen=True)
class CurrentSettings:
    """Ocean current in NED: ``v_c(t) = velocity + [t >= t_step] step + amp sin(2 pi t / T)``.

    Attributes:
        velocity_ned_mps: constant part (m/s), (3,).
        step_time_s: time of the step (s); inf: no step.
        step_delta_ned_mps: step added at ``t >= step_time_s`` (m/s), (3,).
        sine_amplitude_ned_mps: amplitude of the slow sinusoid (m/s), (3,).
        sine_period_s: its period (s), > 0; inf: no sinusoid.
    """

    velocity_ned_mps: Vec3 = _ZERO3
    step_time_s: float = math.inf
    step_delta_ned_mps: Vec3 = _ZERO3
    sine_amplitude_ned_mps: Vec3 = _ZERO3
    sine_period_s: float = math.inf

    def __post_init__(self) -> None:
        _vec3(self.velocity_ned_mps, "velocity_ned_mps")
        _vec3(self.step_delta_ned_mps, "step_delta_ned_mps")
        _vec3(self.sine_amplitude_ned_mps, "sine_amplitude_ned_mps")
        if math.isnan(float(self.step_time_s)):
            raise ValueError("step_time_s must not be NaN")
        _positive_time(self.sine_period_s, "sine_period_s", allow_inf=True)


@dataclass(frozen=True)
class DisturbanceSettings:
    """All disturbance settings. ``None`` disables a component.

    Attributes:
        random_wrench: Gauss-Markov processes (N, N*m) or ``None``.
        tether: tether pull or ``None``.
        current: ocean current (NED, m/s); zero by default.
    """

    random_wrench: RandomWrenchSettings | None = None
    tether: TetherSettings | None = None
    current: CurrentSettings = field(default_factory=CurrentSettings)

    @classmethod
    def paper(cls) -> DisturbanceSettings:
        """The paper's Section V disturbances (:meth:`RandomWrenchSettings.paper`), no tether
        (the paper lumps the umbilical into the random part), no current."""
        return cls(random_wrench=RandomWrenchSettings.paper())


class DisturbanceGenerator:
    """Reproducible disturbance source: body wrench ``P`` (6,) and NED current (3,).

    Args:
        settings: what to generate.
        seed: seed of ``numpy.random.default_rng``; the only source of randomness.

    Call :meth:`sample` once per plant step with the step start ``t`` and the step ``dt``.
    """

    def __init__(self, settings: DisturbanceSettings, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        self.settings = settings
        self.seed = int(seed)
        rw = settings.random_wrench
        if rw is not None:
            self._mean = np.array(rw.force_mean_N + rw.moment_mean_Nm, dtype=np.float64)
            self._std = np.array(rw.force_std_N + rw.moment_std_Nm, dtype=np.float64)
            self._tc = np.array(
                rw.force_time_constant_s + rw.moment_time_constant_s, dtype=np.float64
            )
            self._bound = np.array(rw.force_bound_N + rw.moment_bound_Nm, dtype=np.float64)
        else:
            self._mean = np.zeros(6)
            self._std = np.zeros(6)
            self._tc = np.ones(6)
            self._bound = np.full(6, math.inf)
        self._state = np.zeros(6)  # N, N*m
        self._xi = np.zeros(6)  # standard normal draws (dimensionless)
        # compiled (or loaded from numba's cache) here, not at the first sample(): a
        # real-time demo's simulator thread would compile it holding the GIL, under the loop
        _ou_nb(self._state, self._state, self._state, self._state, self._state,
               np.zeros((0, 6)), np.zeros((0, 6)))  # fmt: skip
        self._rng = np.random.default_rng(self.seed)
        self.reset()

    def reset(self) -> None:
        """Restart the sequence from the seed (the next :meth:`sample` repeats the first)."""
        self._series: FloatArray | None = None  # the steps drawn ahead (SERIES_STEPS, 6)
        self._series_i = 0  # the next step of it to hand out
        self._series_dt = math.nan
        self._series_rng: Mapping[str, Any] = {}  # the generator's state before the draw
        self._series_state = np.zeros(6)  # the processes' state before the draw
        self._rng = np.random.default_rng(self.seed)
        if self.settings.random_wrench is not None:
            self._rng.standard_normal(out=self._xi)
            self._state[:] = self._mean + self._std * self._xi  # stationary start
        else:
            self._state[:] = 0.0

    def current_ned(self, t: float) -> FloatArray:
        """Ocean-current velocity in NED (3,) (m/s) at time ``t`` (s)."""
        c = self.settings.current
        v = np.array(c.velocity_ned_mps, dtype=np.float64)
        if t >= c.step_time_s:
            v += np.array(c.step_delta_ned_mps, dtype=np.float64)
        if math.isfinite(c.sine_period_s):
            v += np.array(c.sine_amplitude_ned_mps) * math.sin(2.0 * math.pi * t / c.sine_period_s)
        return v

    def tether_force_body(self, t: float, attitude_rad: npt.ArrayLike | None = None) -> FloatArray:
        """Physical tether pull on the vehicle in body axes (3,) (N) at ``t`` (s).

        Args:
            t: time (s).
            attitude_rad: ``[phi, theta, psi]`` (rad), required when the tether frame is NED.
        """
        tether = self.settings.tether
        if tether is None:
            return np.zeros(3)
        f = np.array(tether.force_N, dtype=np.float64)
        if math.isfinite(tether.variation_period_s):
            f += np.array(tether.variation_amplitude_N) * math.sin(
                2.0 * math.pi * t / tether.variation_period_s
            )
        if tether.frame is TetherFrame.NED:
            if attitude_rad is None:
                raise ValueError("the tether force is in NED: sample() needs attitude_rad")
            a = np.asarray(attitude_rad, dtype=np.float64)
            if a.shape != (3,) or not np.isfinite(a).all():
                raise ValueError(f"attitude_rad must be finite (3,), got {a!r}")
            f = rzyx(a[0], a[1], a[2]).T @ f  # NED -> body
        return f

    def sample(self, t: float, dt: float, attitude_rad: npt.ArrayLike | None = None) -> FloatArray:
        """Disturbance ``P`` (6,) (N, N*m, body frame, paper's sign) to hold over ``[t, t+dt)``.

        Returns the random processes' value at ``t`` (clipped to the bounds) plus the tether
        wrench, then advances the processes by ``dt`` for the next call.

        Args:
            t: step start time (s), finite.
            dt: step (s), finite and >= 0 (0: do not advance).
            attitude_rad: ``[phi, theta, psi]`` (rad); needed only for an NED tether.

        Returns:
            ``P`` (6,) (N, N, N, N*m, N*m, N*m), a new array.
        """
        if not math.isfinite(t):
            raise ValueError(f"t must be finite (s), got {t!r}")
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt must be finite and >= 0 (s), got {dt!r}")
        if self.settings.tether is None and self.settings.random_wrench is not None and dt > 0.0:
            if dt != self._series_dt or self._series_i >= SERIES_STEPS:
                self._sync()
                self._series_rng = self._rng.bit_generator.state
                self._series_state[:] = self._state
                self._series = self.random_wrench_series(SERIES_STEPS, dt)
                self._series_dt = dt
                self._series_i = 0
            assert self._series is not None
            p = self._series[self._series_i].copy()
            self._series_i += 1
            return p
        self._sync()
        p = np.clip(self._state, -self._bound, self._bound)
        if self.settings.tether is not None:
            f_b = self.tether_force_body(t, attitude_rad)
            r = np.array(self.settings.tether.attachment_body_m, dtype=np.float64)
            p[:3] -= f_b
            p[3:] -= np.cross(r, f_b)
        if self.settings.random_wrench is not None and dt > 0.0:
            a = np.exp(-dt / self._tc)
            self._rng.standard_normal(out=self._xi)
            self._state[:] = (
                self._mean
                + a * (self._state - self._mean)
                + self._std * np.sqrt(1.0 - a * a) * self._xi
            )
        return p

    def ahead(self, dt: float) -> tuple[FloatArray, int, int, int] | None:
        """What the next calls ``sample(t, dt)`` return when they only read (no tether, and
        the random wrench's series drawn for this ``dt``, or no random wrench): ``(rows,
        first, stride, calls)``, call ``j`` returning ``rows[first + j * stride]`` for ``j <
        calls``, then :meth:`skip` them. None: the next call must be :meth:`sample`."""
        st = self.settings
        if st.tether is not None or not dt > 0.0:
            return None
        if st.random_wrench is None:
            if self._series is not None:
                return None
            return np.clip(self._state, -self._bound, self._bound)[None, :], 0, 0, 1 << 30
        series = self._series
        if series is None or dt != self._series_dt:
            return None
        return series, self._series_i, 1, SERIES_STEPS - self._series_i

    def skip(self, calls: int, stride: int) -> None:
        """``calls`` calls of ``sample`` read from :meth:`ahead`'s rows (``stride`` its)."""
        if stride:
            self._series_i += calls

    def random_wrench_series(self, n: int, dt: float) -> FloatArray:
        """The random wrench (n, 6) (N, N·m) that ``n`` calls ``sample(t, dt)`` would return
        without a tether, advancing the processes and the generator as they would."""
        self._sync()
        out = np.zeros((n, 6))
        if self.settings.random_wrench is None:
            return out
        a = np.exp(-dt / self._tc)
        c = self._std * np.sqrt(1.0 - a * a)  # as numpy evaluates std · sqrt(1 − a²) · ξ
        xi = self._rng.standard_normal((n, 6))
        _ou_nb(self._state, self._mean, a, c, self._bound, xi, out)
        return out

    def _sync(self) -> None:
        """Bring the processes and the generator back to the steps handed out of a series
        drawn ahead (they stand at its end): the saved state, the used steps replayed."""
        if self._series is None:
            return
        used, dt = self._series_i, self._series_dt
        self._series = None
        self._series_dt = math.nan
        self._series_i = 0
        if used == SERIES_STEPS:
            return  # at the end: where the draw left them
        self._rng.bit_generator.state = self._series_rng
        self._state[:] = self._series_state
        if used:
            self.random_wrench_series(used, dt)
