"""What every control law shares: the interface, the sliding errors, the output clamp.

``step(t, dt, η, η̇, η_d, η̇_d, η̈_d, active) -> τ̄`` on the earth-frame, per-DOF model
η̈_i = f_i + g_i τ̄_i (paper eq. 10). Laws are pure (no I/O, no clock: ``t`` and ``dt`` are
passed in) and keep their state in preallocated arrays. Any non-finite input makes a law
output zero for that cycle, count it in ``input_faults`` and leave its adaptive state
untouched: a NaN never leaves a law.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.config import ControllerKind

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

N = 6
#: |η̃|, |dη̃/dt| and |s| are clipped to this before use (m, m/s, rad, rad/s): far beyond any
#: physical error, small enough that squares and products stay finite.
ERROR_CLIP = 1.0e3
_ANGLES = slice(3, 6)


def vec(v: tuple[float, ...]) -> FloatArray:
    return np.array(v, dtype=float)


@njit(cache=True)
def clip_nb(x: float, lim: float) -> float:
    return -lim if x < -lim else (lim if x > lim else x)


@njit(cache=True)
def _sliding_errors_nb(
    eta: FloatArray,
    eta_dot: FloatArray,
    eta_d: FloatArray,
    eta_d_dot: FloatArray,
    eta_d_ddot: FloatArray,
    lam: FloatArray,
    e: FloatArray,
    edot: FloatArray,
    s: FloatArray,
) -> bool:
    """η̃ = η_d − η (angles the short way), dη̃/dt, s = dη̃/dt + Λη̃ (eq. 11, 13), clipped."""
    for i in range(N):
        if not (
            math.isfinite(eta[i])
            and math.isfinite(eta_dot[i])
            and math.isfinite(eta_d[i])
            and math.isfinite(eta_d_dot[i])
            and math.isfinite(eta_d_ddot[i])
        ):
            return False
    for i in range(N):
        d = eta_d[i] - eta[i]
        if i >= 3 and abs(d) < 1.0e6:
            d = (d + math.pi) % (2.0 * math.pi) - math.pi
        e[i] = clip_nb(d, ERROR_CLIP)
        edot[i] = clip_nb(eta_d_dot[i] - eta_dot[i], ERROR_CLIP)
        s[i] = clip_nb(edot[i] + lam[i] * e[i], ERROR_CLIP)
    return True


class ControlLaw(ABC):
    """Common interface: ``step(t, dt, η, η̇, η_d, η̇_d, η̈_d, active) -> τ̄``."""

    kind: ControllerKind

    def __init__(self, lam: FloatArray, output_limit: FloatArray) -> None:
        self.lam = lam
        self.output_limit = output_limit
        self.tau = np.zeros(N)  # earth-frame output, N | N·m
        self.e = np.zeros(N)  # η̃ = η_d − η
        self.edot = np.zeros(N)  # dη̃/dt
        self.s = np.zeros(N)  # s = dη̃/dt + Λ η̃ (eq. 13)
        self.input_faults = 0  # cycles refused for a non-finite input
        self.output_faults = 0  # cycles whose output was not finite (zeroed)
        self._activef = np.zeros(N)
        self._signals: dict[str, FloatArray] = {"s": self.s, "tau_bar": self.tau}

    #: The gains a ground station may trim live: (attribute, unit). Each is a (6,) array.
    TUNABLE: tuple[tuple[str, str], ...] = ()

    def gain(self, name: str) -> FloatArray:
        """A copy of the gain vector ``name`` (one of :attr:`TUNABLE`)."""
        self._check_gain(name)
        return np.array(getattr(self, name), dtype=float)

    def set_gain(self, name: str, dof: int, value: float) -> None:
        """Set gain ``name`` of DOF ``dof`` (0..5) to ``value``; every derived copy follows.

        Call on the loop's thread (between two steps). Raises ValueError for an unknown
        gain, a DOF out of range or a value that is not finite and positive (≥ 0 for the
        PID gains).
        """
        self._check_gain(name)
        if not 0 <= dof < N:
            raise ValueError(f"dof {dof} out of range 0..{N - 1}")
        v = float(value)
        if not math.isfinite(v) or v < 0.0 or (v == 0.0 and name in ("lam", "phi")):
            raise ValueError(f"{name}[{dof}] = {value!r}: not a valid gain")
        getattr(self, name)[dof] = v
        self._gain_changed(name, dof, v)

    def _check_gain(self, name: str) -> None:
        if name not in (g for g, _ in self.TUNABLE):
            known = ", ".join(g for g, _ in self.TUNABLE) or "none"
            raise ValueError(f"{type(self).__name__} has no tunable gain {name!r} ({known})")

    def _gain_changed(self, name: str, dof: int, value: float) -> None:  # noqa: B027
        """Keep derived copies of a gain in step (override where a law keeps any)."""

    @property
    def signals(self) -> Mapping[str, FloatArray]:
        """Named internal signals (views of live buffers: copy to keep)."""
        return MappingProxyType(self._signals)

    def reset(self) -> None:
        """Back to the initial adaptive state."""
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.input_faults = 0

    def _errors(
        self,
        eta: FloatArray,
        eta_dot: FloatArray,
        eta_d: FloatArray,
        eta_d_dot: FloatArray,
        eta_d_ddot: FloatArray,
        active: BoolArray,
    ) -> bool:
        """Fill e, ė, s; False (and τ̄ = 0) if any input is not finite."""
        if not _sliding_errors_nb(
            eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, self.lam, self.e, self.edot, self.s
        ):
            self.input_faults += 1
            self.tau[:] = 0.0
            return False
        self._activef[:] = active
        return True

    def _finish(self) -> FloatArray:
        tau = self.tau
        tau *= self._activef
        np.clip(tau, -self.output_limit, self.output_limit, out=tau)
        if not np.isfinite(tau).all():  # cannot happen on finite inputs; never pass one on
            self.output_faults += 1
            tau[:] = 0.0
        return tau

    def step(
        self,
        t: float,
        dt: float,
        eta: FloatArray,
        eta_dot: FloatArray,
        eta_d: FloatArray,
        eta_d_dot: FloatArray,
        eta_d_ddot: FloatArray,
        active: BoolArray,
    ) -> FloatArray:
        """One control cycle; returns τ̄ (6,), earth frame, N | N·m.

        ``t`` (s) and ``dt`` (s, ≥ 0; 0 means "no adaptation this call") are passed in.
        DOF where ``active`` is False get zero output and no adaptation. The errors and s
        are computed here, the law's own part in :meth:`_control`, the output clamp in
        :meth:`_finish`.
        """
        if not self._errors(eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, active):
            return self.tau
        self._control(dt, eta, eta_dot, eta_d_ddot)
        return self._finish()

    @abstractmethod
    def _control(
        self, dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        """Fill :attr:`tau` from e, ė, s (already computed), and adapt when ``dt > 0``."""


class SlidingModeLaw(ControlLaw):
    """What the three sliding-mode laws share: K, Λ, Φ, sat(s/φ) and the bracket u."""

    TUNABLE = (("k", "m/s² | rad/s²"), ("lam", "1/s"), ("phi", "m/s | rad/s"))

    def __init__(
        self, k: FloatArray, lam: FloatArray, phi: FloatArray, output_limit: FloatArray
    ) -> None:
        super().__init__(lam, output_limit)
        self.k = k
        self.inv_phi = 1.0 / phi
        self.phi = phi
        self.sat = np.zeros(N)  # sat(s/φ)
        self.u = np.zeros(N)  # bracket of eq. 24/25, m/s² | rad/s²

    def _gain_changed(self, name: str, dof: int, value: float) -> None:
        if name == "phi":
            self.inv_phi[dof] = 1.0 / value

    def _sat_and_u(self, eta_d_ddot: FloatArray, f_hat: FloatArray) -> None:
        np.multiply(self.s, self.inv_phi, out=self.sat)
        np.clip(self.sat, -1.0, 1.0, out=self.sat)
        u = self.u
        np.multiply(self.lam, self.edot, out=u)
        u += eta_d_ddot
        u -= f_hat
        u += self.k * self.sat

    def _adapt_variable(self, dead_zone: bool, out: FloatArray) -> None:
        """s, or s_Δ = s − φ sat(s/φ) (eq. 42), masked by the active DOF."""
        if dead_zone:
            np.multiply(self.phi, self.sat, out=out)
            np.subtract(self.s, out, out=out)
        else:
            out[:] = self.s
        out *= self._activef


