"""Limits of the setpoints a ground station may send (``[setpoint]``)."""

from __future__ import annotations

from dataclasses import dataclass

from controller.config.loader import ConfigValueError, bounded
from controller.dof import DOF_NAMES


@dataclass(frozen=True)
class SetpointConfig:
    """Bounds and limits of :class:`SetpointFollower` (per-DOF vectors: x y z φ θ ψ).

    Targets outside the position box or the roll/pitch limits are refused (any yaw is
    accepted, reached the short way). Moves are planned so that the reference's speed and
    acceleration stay within ``max_speed``/``max_accel`` in every DOF.
    """

    position_min_m: tuple[float, ...] = bounded((-100.0, -100.0, 0.0), length=3)  # x, y, z
    position_max_m: tuple[float, ...] = bounded((100.0, 100.0, 100.0), length=3)  # z down
    roll_limit_rad: float = bounded(0.35, ge=0.0, lt=1.5)  # |φ_d| ≤ 20°
    pitch_limit_rad: float = bounded(0.35, ge=0.0, lt=1.5)  # |θ_d| ≤ 20°
    # m/s (x, y, z), rad/s (φ, θ, ψ)
    max_speed: tuple[float, ...] = bounded((0.5, 0.5, 0.3, 0.2, 0.2, 0.5), length=6, gt=0.0)
    # m/s² (x, y, z), rad/s² (φ, θ, ψ)
    max_accel: tuple[float, ...] = bounded((0.25, 0.25, 0.2, 0.3, 0.3, 0.5), length=6, gt=0.0)
    min_duration_s: float = bounded(0.5, gt=0.0)  # shortest move (s), even a tiny one

    def __post_init__(self) -> None:
        for i, name in enumerate(DOF_NAMES[:3]):
            if not self.position_min_m[i] < self.position_max_m[i]:
                raise ConfigValueError(
                    f"position_min_m[{i}]", f"must be < position_max_m[{i}] ({name})"
                )
