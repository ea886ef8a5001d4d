"""Guidance: limits of the setpoints a ground station may send (``[setpoint]``), and a
mission (what to arm into, when, and which reference to follow) given as a file."""

from __future__ import annotations

import enum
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


class MissionMode(enum.Enum):
    """The mode a mission arms the vehicle into."""

    TRACK = "track"
    DEPTH_HOLD = "depth_hold"
    MANUAL = "manual"


class ReferenceKind(enum.Enum):
    """The reference a mission follows in TRACK."""

    WAYPOINTS = "waypoints"  # [[waypoints]] with minimum-jerk moves
    PAPER_HEAVE = "paper_heave"  # z_d = 1 − cos(0.1πt) m from the arming time
    HOLD = "hold"  # hold the pose the vehicle had when armed


@dataclass(frozen=True)
class WaypointSpec:
    time_s: float = bounded(ge=0.0)  # s after arming
    eta: tuple[float, ...] = bounded(length=6)  # m (x3), rad (x3)


@dataclass(frozen=True)
class MissionConfig:
    """A mission file (``rov-controller run --mission FILE``) or a scenario's ``[mission]``.

    The service arms ``arm_at_s`` after it starts, into ``mode``; in TRACK it follows
    ``reference``, anchored at the arming time. A ground station can take over at any time.
    """

    arm_at_s: float = bounded(2.5, ge=0.0)  # s after start; surface pressure is captured before
    mode: MissionMode = MissionMode.TRACK
    reference: ReferenceKind = ReferenceKind.WAYPOINTS
    waypoints: tuple[WaypointSpec, ...] = ()
    # the pose held in the DOF the paper's heave reference leaves alone (m, rad)
    hold_eta: tuple[float, ...] = bounded((0.0,) * 6, length=6)

    def __post_init__(self) -> None:
        if self.reference is ReferenceKind.WAYPOINTS and not self.waypoints:
            raise ConfigValueError("waypoints", "reference = 'waypoints' needs [[waypoints]]")
