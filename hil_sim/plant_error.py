"""Model error: the simulated vehicle is not the controller's model (``[plant_error]``).

The control service flies on the nominal numbers of ``config/ariana-i.toml`` (the paper's
M and D, the assumed thruster curve). The simulator builds its plant from those numbers
*and* a ``[plant_error]`` table (``config/hil.toml``, replaced as a whole by a scenario's
own ``[plant_error]``), so that what is simulated differs from what the controller knows:

* rigid-body mass and inertia, and added mass, each scaled per DOF. The paper gives only
  ``M = M_RB + M_A``; the split is ours: ``M_RB`` from the dry mass (130 kg, paper
  Section II) and the inertia of a uniform 1.3 × 1.0 × 0.65 m box of that mass
  (``I = m (b² + c²)/12``: 15.4, 22.9, 29.1 kg·m²), ``M_A`` the rest;
* linear and quadratic damping scaled per DOF;
* symmetric off-diagonal added-mass couplings, ``M_A[a, b] = ratio · √(M_A[a, a] M_A[b, b])``;
* CG and CB offsets (added to ``[restoring]``'s ``cg_m``/``cb_m``), the CG also coupling
  translation and rotation in ``M_RB`` (Fossen 2011, eq. 3.44: ``−m S(r_g)``, ``m S(r_g)``);
* net buoyancy (B − W, N; positive floats up);
* per-thruster C_T error, weak thrusters (force limits scaled down), the rotor time
  constant.

Every value is checked when the file is read: a scale of 0, a negative mass, NaN, an
added mass that would be negative, a mass matrix that is not positive definite or a
thruster list of the wrong length are a :class:`~controller.config.ConfigError` naming
the file, the key and the reason.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.config import ConfigError, RestoringConfig, ThrusterConfig, VehicleConfig
from controller.config.loader import ConfigValueError, bounded
from controller.kinematics import smtrx
from hil_sim.plant import PlantParams

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, ...]
Vec6 = tuple[float, ...]

#: Ariana-I dry mass (kg), paper Section II ("about 130 kg").
DRY_MASS_KG = 130.0
#: Inertia of a uniform 1.3 × 1.0 × 0.65 m box of 130 kg about its centre (kg·m²):
#: I_xx = m (1.0² + 0.65²)/12, I_yy = m (1.3² + 0.65²)/12, I_zz = m (1.3² + 1.0²)/12.
BOX_INERTIA_KG_M2: Vec3 = (15.4, 22.9, 29.1)
#: Largest CG/CB offset accepted (m): beyond the frame's half-size nothing is plausible.
MAX_OFFSET_M = 0.65


class BodyDof(enum.Enum):
    """Body-frame DOF, for naming an added-mass coupling."""

    SURGE = "surge"
    SWAY = "sway"
    HEAVE = "heave"
    ROLL = "roll"
    PITCH = "pitch"
    YAW = "yaw"

    @property
    def index(self) -> int:
        return list(BodyDof).index(self)


@dataclass(frozen=True)
class AddedMassCoupling:
    """``M_A[a, b] = M_A[b, a] = ratio · √(M_A[a, a] · M_A[b, b])`` (ratio dimensionless)."""

    dofs: tuple[BodyDof, BodyDof]
    ratio: float = bounded(gt=-1.0, lt=1.0)

    def __post_init__(self) -> None:
        if self.dofs[0] is self.dofs[1]:
            raise ConfigValueError("dofs", "a coupling needs two different DOF")


@dataclass(frozen=True)
class WeakThruster:
    """A thruster that cannot reach its rated force: its limits are scaled by ``force_scale``."""

    node: int = bounded(ge=1, le=8)  # CAN node id of its driver
    force_scale: float = bounded(gt=0.0, le=1.0)  # share of the rated force it can give


@dataclass(frozen=True)
class PlantErrorConfig:
    """``[plant_error]``: how the simulated vehicle differs from ``config/ariana-i.toml``.

    Per-DOF vectors are body frame: surge, sway, heave, roll, pitch, yaw. Scales are
    dimensionless multipliers of the nominal value (1 = as nominal). The defaults give the
    nominal vehicle.
    """

    rigid_body_mass_kg: float = bounded(DRY_MASS_KG, gt=0.0)  # the M_RB/M_A split, kg
    rigid_body_inertia_kg_m2: Vec3 = bounded(BOX_INERTIA_KG_M2, length=3, gt=0.0)  # about CG
    rigid_body_scale: Vec6 = bounded((1.0,) * 6, length=6, gt=0.0)
    added_mass_scale: Vec6 = bounded((1.0,) * 6, length=6, gt=0.0)
    damping_linear_scale: Vec6 = bounded((1.0,) * 6, length=6, gt=0.0)
    damping_quadratic_scale: Vec6 = bounded((1.0,) * 6, length=6, gt=0.0)
    added_mass_couplings: tuple[AddedMassCoupling, ...] = ()
    cg_offset_m: Vec3 = bounded((0.0, 0.0, 0.0), length=3)  # added to [restoring] cg_m
    cb_offset_m: Vec3 = bounded((0.0, 0.0, 0.0), length=3)  # added to [restoring] cb_m
    net_buoyancy_N: float = bounded(0.0, ge=-500.0, le=500.0)  # B − W, N (+ floats up)
    # C_T (forward and reverse) multipliers, one per thruster in the vehicle file's order;
    # empty: all 1
    thrust_coefficient_scale: tuple[float, ...] = bounded((), gt=0.0, lt=10.0)
    weak_thrusters: tuple[WeakThruster, ...] = ()
    # the rotors' true first-order time constant (s); unset: the vehicle file's
    rotor_time_constant_s: float | None = bounded(None, gt=0.0, le=2.0)

    def __post_init__(self) -> None:
        for name in ("cg_offset_m", "cb_offset_m"):
            for i, v in enumerate(getattr(self, name)):
                if abs(v) > MAX_OFFSET_M:
                    raise ConfigValueError(f"{name}[{i}]", f"|offset| must be <= {MAX_OFFSET_M} m")
        nodes = [w.node for w in self.weak_thrusters]
        if len(set(nodes)) != len(nodes):
            raise ConfigValueError("weak_thrusters", "a node may be named once")
        pairs = [frozenset(c.dofs) for c in self.added_mass_couplings]
        if len(set(pairs)) != len(pairs):
            raise ConfigValueError("added_mass_couplings", "a pair of DOF may be named once")


@dataclass(frozen=True)
class TruePlant:
    """The simulated vehicle: its plant parameters and its thrusters (as the drivers see)."""

    params: PlantParams
    thrusters: tuple[ThrusterConfig, ...]
    M_RB: FloatArray
    M_A: FloatArray


def _fail(source: str, key: str, why: str) -> ConfigError:
    return ConfigError(source, f"plant_error.{key}" if key else "plant_error", why)


def true_plant(
    vehicle: VehicleConfig,
    restoring: RestoringConfig,
    pe: PlantErrorConfig,
    source: str = "plant_error",
) -> TruePlant:
    """The simulated vehicle from the nominal ``vehicle``, the simulator's ``restoring`` and
    the model error ``pe``; raises :class:`ConfigError` (``source``: the file) when the
    combination is impossible."""
    m_nom = np.array(vehicle.mass_diag)  # kg, kg·m²
    m_rb_nom = np.array([pe.rigid_body_mass_kg] * 3 + list(pe.rigid_body_inertia_kg_m2))
    m_a_nom = m_nom - m_rb_nom
    for i in range(6):
        if m_a_nom[i] < 0.0:
            key = "rigid_body_mass_kg" if i < 3 else f"rigid_body_inertia_kg_m2[{i - 3}]"
            raise _fail(source, key, f"larger than the vehicle's total M[{i}] = {m_nom[i]:g} "
                        "(the added mass would be negative)")  # fmt: skip
    rb = m_rb_nom * np.array(pe.rigid_body_scale)
    m_a = np.diag(m_a_nom * np.array(pe.added_mass_scale))
    for k, c in enumerate(pe.added_mass_couplings):
        a, b = c.dofs[0].index, c.dofs[1].index
        v = c.ratio * math.sqrt(m_a[a, a] * m_a[b, b])
        if v == 0.0 and c.ratio != 0.0:
            raise _fail(source, f"added_mass_couplings[{k}]", "couples a DOF with no added mass")
        m_a[a, b] = m_a[b, a] = v
    if pe.added_mass_couplings and float(np.linalg.eigvalsh(m_a).min()) < 0.0:
        # the added mass of a body in a fluid is symmetric positive semi-definite (Fossen
        # 2011, §6.3): couplings this strong are not a vehicle
        raise _fail(source, "added_mass_couplings",
                    "the added-mass matrix is not positive definite (couplings too strong)")
    cg = np.array(restoring.cg_m) + np.array(pe.cg_offset_m)
    cb = np.array(restoring.cb_m) + np.array(pe.cb_offset_m)
    m_rb = np.diag(rb)
    m_trans = float(np.mean(rb[:3]))  # kg, the mass that the CG offset couples
    S = smtrx(cg)
    m_rb[0:3, 3:6] = -m_trans * S
    m_rb[3:6, 0:3] = m_trans * S
    M = m_rb + m_a
    d_lin = np.array(vehicle.damping_linear) * np.array(pe.damping_linear_scale)
    d_quad = np.array(vehicle.damping_quadratic) * np.array(pe.damping_quadratic_scale)
    needs_restoring = pe.net_buoyancy_N != 0.0 or any(pe.cg_offset_m) or any(pe.cb_offset_m)
    if needs_restoring and not restoring.enabled:
        raise _fail(source, "net_buoyancy_N",
                    "buoyancy and CG/CB offsets need the simulator's [restoring] enabled")
    try:
        params = PlantParams(M=M, D_lin=d_lin, D_quad=d_quad)
    except ValueError as exc:
        key = "added_mass_couplings" if pe.added_mass_couplings else "cg_offset_m"
        raise _fail(source, key, f"the mass matrix is not valid: {exc}") from None
    if restoring.enabled:
        params = params.with_restoring(
            restoring.weight_N, restoring.buoyancy_N + pe.net_buoyancy_N, cg, cb
        )
    return TruePlant(params, _true_thrusters(vehicle, pe, source), m_rb, m_a)


def _true_thrusters(
    vehicle: VehicleConfig, pe: PlantErrorConfig, source: str
) -> tuple[ThrusterConfig, ...]:
    th = vehicle.thrusters
    scale = pe.thrust_coefficient_scale or (1.0,) * len(th)
    if len(scale) != len(th):
        raise _fail(source, "thrust_coefficient_scale",
                    f"expected {len(th)} values (one per thruster), got {len(scale)}")
    weak = {w.node: w.force_scale for w in pe.weak_thrusters}
    nodes = {t.node_id for t in th}
    for k, w in enumerate(pe.weak_thrusters):
        if w.node not in nodes:
            raise _fail(source, f"weak_thrusters[{k}].node", f"no thruster has node {w.node}")
    out = []
    for t, s in zip(th, scale, strict=True):
        f = weak.get(t.node_id, 1.0)
        out.append(dataclasses.replace(
            t,
            ct_forward_N_per_rps2=t.ct_forward_N_per_rps2 * s,
            ct_reverse_N_per_rps2=t.ct_reverse_N_per_rps2 * s,
            force_min_N=t.force_min_N * f,
            force_max_N=t.force_max_N * f,
            time_constant_s=pe.rotor_time_constant_s or t.time_constant_s,
        ))  # fmt: skip
    return tuple(out)


__all__ = [
    "AddedMassCoupling",
    "BodyDof",
    "PlantErrorConfig",
    "TruePlant",
    "WeakThruster",
    "true_plant",
]
