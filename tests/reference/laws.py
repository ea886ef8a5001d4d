"""Control laws on the earth-frame, per-DOF model η̈_i = f_i + g_i τ̄_i (paper eq. 10).

Every law here works on all six DOF at once with array operations, is pure (no
I/O, no clock: ``t`` and ``dt`` are passed in) and keeps its state in
preallocated arrays. ``step`` returns the earth-frame generalised force τ̄
(N for x, y, z; N·m for roll, pitch, yaw) in a buffer the law owns; the body
frame force is τ = Jᵀ(η) τ̄ (:func:`controller.kinematics`). Internal signals
are exposed read-only through :attr:`ControlLaw.signals` for logging and
telemetry.

The laws (docs/rafsmc-notes reading of the paper):

* :class:`Rafsmc` — eq. 24-31 with the boundary layer of eq. 42: fuzzy f̂ and ĝ,
  regularised inverse, robust term τ_r, σ adaptation, projections.
* :class:`Afsmc2` — the paper's case 2: f̂ adapted, ĝ fixed with a model error,
  no robust term.
* :class:`Smc` — eq. 15 with sat(s/φ) on the nominal (uncertain) decoupled model.
* :class:`Pid` — PID with conditional-integration anti-windup.

Any non-finite input makes a law output zero for that cycle, count it in
``input_faults`` and leave its adaptive state untouched: a NaN never leaves a law.
"""

from __future__ import annotations

from controller.config import ControllerConfig, ControllerKind, VehicleConfig
from tests.reference.afsmc2 import Afsmc2
from tests.reference.base import ControlLaw, SlidingModeLaw, vec
from tests.reference.pid import Pid
from tests.reference.rafsmc import Rafsmc
from tests.reference.smc import Smc

__all__ = ["Afsmc2", "ControlLaw", "Pid", "Rafsmc", "SlidingModeLaw", "Smc", "make_control_law"]


def make_control_law(cfg: ControllerConfig, vehicle: VehicleConfig) -> ControlLaw:
    """The law ``cfg.kind`` names, with its gains (the config guarantees they exist)."""
    limit = vec(cfg.output_limit)
    mass = vec(vehicle.mass_diag)
    if cfg.kind is ControllerKind.RAFSMC and cfg.rafsmc is not None:
        return Rafsmc(cfg.rafsmc, limit, vehicle)
    if cfg.kind is ControllerKind.AFSMC2 and cfg.afsmc2 is not None:
        return Afsmc2(cfg.afsmc2, mass, limit, vehicle)
    if cfg.kind is ControllerKind.SMC and cfg.smc is not None:
        return Smc(cfg.smc, vehicle, limit)
    if cfg.kind is ControllerKind.PID and cfg.pid is not None:
        return Pid(cfg.pid, limit, vehicle)
    raise ValueError(f"controller kind {cfg.kind.value!r} has no gains configured")
