"""What every control law shares: the interface, the state layout, the compiled step.

``step(t, dt, η, η̇, η_d, η̇_d, η̈_d, active) -> τ̄`` on the earth-frame, per-DOF model
η̈_i = f_i + g_i τ̄_i (paper eq. 10). Laws are pure (no I/O, no clock: ``t`` and ``dt`` are
passed in) and keep their whole state in the preallocated arrays of
:mod:`controller.control.kernels` (gains ``g``, scalars ``c``, rule tables ``th``, signals
``v``, counters ``n``); the attributes (``k``, ``lam``, ``tau``, ``s``, ``theta_f`` …) are
views of them. A step is one call of the compiled :func:`~controller.control.kernels.
law_step_nb`, which the pipeline's own kernel also calls. Any non-finite input makes a law
output zero for that cycle, count it in ``input_faults`` and leave its adaptive state
untouched: a NaN never leaves a law.
"""

from __future__ import annotations

import math
from abc import ABC
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from controller.config import ControllerKind, VehicleConfig
from controller.control import kernels as kn
from controller.control.kernels import ERROR_CLIP, N, clip_nb, law_step_nb

__all__ = ["ERROR_CLIP", "ControlLaw", "N", "SlidingModeLaw", "clip_nb", "vec"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def vec(v: tuple[float, ...]) -> FloatArray:
    return np.array(v, dtype=float)


class ControlLaw(ABC):
    """Common interface: ``step(t, dt, η, η̇, η_d, η̇_d, η̈_d, active) -> τ̄``.

    Subclasses set :attr:`kind` and :attr:`KERNEL` (a ``kernels.KIND_*`` code) and fill the
    rows of :attr:`gains` their kernel reads.
    """

    kind: ControllerKind
    KERNEL: int

    def __init__(self, lam: FloatArray, output_limit: FloatArray, n_sets: int = 1,
                 vehicle: VehicleConfig | None = None) -> None:  # fmt: skip
        #: the kernel's arrays (controller.control.kernels): gains, scalars, rules, signals
        self.gains = np.zeros((kn.NG, N))
        self.scalars = np.zeros(kn.NC)
        self.rules = np.zeros((2, N, n_sets))
        self.vectors = np.zeros((kn.NV, N))
        self.counts = np.zeros(2, dtype=np.int64)
        g = self.gains
        g[kn.G_LAM] = lam
        g[kn.G_LIMIT] = output_limit
        g[kn.G_MASS] = 1.0
        if vehicle is not None:
            g[kn.G_MASS] = vehicle.mass_diag
            g[kn.G_DLIN] = vehicle.damping_linear
            g[kn.G_DQUAD] = vehicle.damping_quadratic
        self._signals: dict[str, FloatArray] = {}
        self._bind()

    _ARRAYS = ("gains", "scalars", "rules", "vectors", "counts")

    def _bind(self) -> None:
        """The named views of the kernel's arrays (again after a copy or an unpickling)."""
        g, v = self.gains, self.vectors
        self.lam = g[kn.G_LAM]
        self.output_limit = g[kn.G_LIMIT]
        self.tau = v[kn.V_TAU]  # earth-frame output, N | N·m
        self.e = v[kn.V_E]  # η̃ = η_d − η
        self.edot = v[kn.V_EDOT]  # dη̃/dt
        self.s = v[kn.V_S]  # s = dη̃/dt + Λ η̃ (eq. 13)
        self._signals = {"s": self.s, "tau_bar": self.tau}

    def __getstate__(self) -> dict[str, object]:
        """The state without the views (``copy.deepcopy``, pickle): :meth:`_bind` remakes
        them on the copy's own arrays."""
        owned = [getattr(self, a) for a in self._ARRAYS]
        return {k: x for k, x in self.__dict__.items() if k != "_signals" and not (
            isinstance(x, np.ndarray) and any(x.base is o for o in owned))}  # fmt: skip

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._bind()

    #: The gains a ground station may trim live: (attribute, unit). Each is a (6,) array.
    TUNABLE: tuple[tuple[str, str], ...] = ()

    @property
    def input_faults(self) -> int:
        """Cycles refused for a non-finite input."""
        return int(self.counts[kn.N_INPUT_FAULTS])

    @input_faults.setter
    def input_faults(self, value: int) -> None:
        self.counts[kn.N_INPUT_FAULTS] = value

    @property
    def output_faults(self) -> int:
        """Cycles whose output was not finite (zeroed)."""
        return int(self.counts[kn.N_OUTPUT_FAULTS])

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
        self.counts[kn.N_INPUT_FAULTS] = 0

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
        """One control cycle; returns τ̄ (6,), earth frame, N | N·m (a view of the law's
        own buffer).

        ``t`` (s) and ``dt`` (s, ≥ 0; 0 means "no adaptation this call") are passed in.
        DOF where ``active`` is False get zero output and no adaptation. The errors and s,
        the law's own part and the output clamp are one compiled call.
        """
        law_step_nb(self.KERNEL, dt, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, active,
                    self.gains, self.scalars, self.rules, self.vectors, self.counts)  # fmt: skip
        return self.tau


class SlidingModeLaw(ControlLaw):
    """What the three sliding-mode laws share: K, Λ, Φ, sat(s/φ) and the bracket u."""

    TUNABLE = (("k", "m/s² | rad/s²"), ("lam", "1/s"), ("phi", "m/s | rad/s"))

    def __init__(self, k: FloatArray, lam: FloatArray, phi: FloatArray, output_limit: FloatArray,
                 n_sets: int = 1, vehicle: VehicleConfig | None = None) -> None:  # fmt: skip
        super().__init__(lam, output_limit, n_sets, vehicle)
        g = self.gains
        g[kn.G_K] = k
        g[kn.G_PHI] = phi
        g[kn.G_INV_PHI] = 1.0 / np.asarray(phi, dtype=float)

    def _bind(self) -> None:
        super()._bind()
        g, v = self.gains, self.vectors
        self.k = g[kn.G_K]
        self.phi = g[kn.G_PHI]
        self.inv_phi = g[kn.G_INV_PHI]
        self.sat = v[kn.V_SAT]  # sat(s/φ)
        self.u = v[kn.V_U]  # bracket of eq. 24/25, m/s² | rad/s²

    def _gain_changed(self, name: str, dof: int, value: float) -> None:
        if name == "phi":
            self.inv_phi[dof] = 1.0 / value
