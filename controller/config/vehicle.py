"""The vehicle: rigid body, damping, restoring forces and thrusters (``[vehicle]``).

Per-DOF vectors are ordered surge, sway, heave, roll, pitch, yaw (body frame); units are
in the field names or the comments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.config.loader import ConfigValueError, bounded

Vec6 = tuple[float, ...]
Vec3 = tuple[float, ...]

@dataclass(frozen=True)
class RestoringConfig:
    """Restoring forces g(η) (Fossen 2011, eq. 4.6). Off for the paper's cases."""

    enabled: bool = False
    weight_N: float = bounded(0.0, ge=0.0)  # W = m g
    buoyancy_N: float = bounded(0.0, ge=0.0)  # B = ρ g ∇
    cg_m: Vec3 = bounded((0.0, 0.0, 0.0), length=3)  # r_g, body frame
    cb_m: Vec3 = bounded((0.0, 0.0, 0.0), length=3)  # r_b, body frame

    def __post_init__(self) -> None:
        if self.enabled and self.weight_N == 0.0 and self.buoyancy_N == 0.0:
            raise ConfigValueError("enabled", "restoring enabled but weight_N = buoyancy_N = 0")


@dataclass(frozen=True)
class ThrusterConfig:
    """One fixed-pitch thruster: placement, force limits and T = C_T n|n| (eq. 7)."""

    name: str
    node_id: int = bounded(gt=0, le=8)  # CAN node of its driver (docs/protocol.md)
    position_m: Vec3 = bounded(length=3)  # body frame, from the origin (CG)
    direction: Vec3 = bounded(length=3)  # unit vector of positive thrust, body frame
    force_min_N: float = bounded(lt=0.0)  # full reverse thrust (negative)
    force_max_N: float = bounded(gt=0.0)  # full forward thrust
    ct_forward_N_per_rps2: float = bounded(gt=0.0)  # C_T for n > 0, N/(rev/s)²
    ct_reverse_N_per_rps2: float = bounded(gt=0.0)  # C_T for n < 0, N/(rev/s)²
    time_constant_s: float = bounded(0.05, gt=0.0)  # rotor speed first-order lag (simulator)

    def __post_init__(self) -> None:
        norm = math.sqrt(sum(c * c for c in self.direction))
        if abs(norm - 1.0) > 1e-6:
            raise ConfigValueError("direction", f"must be a unit vector (norm {norm:.6g})")
        if self.force_min_N >= self.force_max_N:
            raise ConfigValueError("force_min_N", "must be < force_max_N")

    @property
    def max_speed_rps(self) -> float:
        """Propeller speed at full forward thrust, rev/s."""
        return math.sqrt(self.force_max_N / self.ct_forward_N_per_rps2)

    @property
    def min_speed_rps(self) -> float:
        """Propeller speed at full reverse thrust (negative), rev/s."""
        return -math.sqrt(-self.force_min_N / self.ct_reverse_N_per_rps2)


@dataclass(frozen=True)
class VehicleConfig:
    """The body-frame model M ν̇ + C(ν)ν + D(ν)ν + g(η) + P = τ (paper eq. 8)."""

    name: str
    # M = M_RB + M_A, diagonal: kg (surge, sway, heave), kg·m² (roll, pitch, yaw)
    mass_diag: Vec6 = bounded(length=6, gt=0.0)
    # D(ν)ν = diag(d_lin + d_quad |ν|) ν: N·s/m, N·m·s/rad
    damping_linear: Vec6 = bounded(length=6, ge=0.0)
    # N·s²/m², N·m·s²/rad²
    damping_quadratic: Vec6 = bounded(length=6, ge=0.0)
    thrusters: tuple[ThrusterConfig, ...] = bounded(min_len=6)
    restoring: RestoringConfig = RestoringConfig()

    def __post_init__(self) -> None:
        names = [t.name for t in self.thrusters]
        if len(set(names)) != len(names):
            raise ConfigValueError("thrusters", "thruster names must be unique")
        nodes = [t.node_id for t in self.thrusters]
        if len(set(nodes)) != len(nodes):
            raise ConfigValueError("thrusters", "thruster node_id values must be unique")
