"""Missions: arm at a time, into a mode, and follow a reference (``MissionConfig``).

A mission reaches the service as a ground station's commands would: through
:meth:`ControlService.request_arm` and :meth:`ControlService.set_reference`. The HIL
simulator's scenarios carry one in their ``[mission]`` table; ``rov-controller run
--mission FILE`` flies one from a file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.config.guidance import MissionConfig, ReferenceKind, WaypointSpec
from controller.config.loader import load_toml, parse_config
from controller.guidance.references import PaperHeave, Reference, Waypoints

__all__ = [
    "MissionConfig",
    "ReferenceKind",
    "WaypointSpec",
    "dump_mission",
    "load_mission",
    "make_reference",
]


def make_reference(mission: MissionConfig, t_arm: float) -> Reference | None:
    """The mission's reference anchored at ``t_arm`` (s, service clock); None: hold."""
    if mission.reference is ReferenceKind.WAYPOINTS:
        return Waypoints([(w.time_s, np.array(w.eta)) for w in mission.waypoints], t0_s=t_arm)
    if mission.reference is ReferenceKind.PAPER_HEAVE:
        return PaperHeave(t0_s=t_arm, hold=np.array(mission.hold_eta))
    return None


def load_mission(path: str | Path) -> MissionConfig:
    """Parse a mission file; a bad one raises ``ConfigError`` naming the file and key."""
    p = Path(path)
    return parse_config(MissionConfig, load_toml(p), str(p))


def _vec(v: tuple[float, ...]) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def dump_mission(m: MissionConfig) -> str:
    """The TOML text of ``m`` (``load_mission`` reads it back to an equal object)."""
    lines = [
        f"arm_at_s = {float(m.arm_at_s)!r}",
        f'mode = "{m.mode.value}"',
        f'reference = "{m.reference.value}"',
        f"hold_eta = {_vec(m.hold_eta)}",
    ]
    for w in m.waypoints:
        lines += ["", "[[waypoints]]", f"time_s = {float(w.time_s)!r}", f"eta = {_vec(w.eta)}"]
    return "\n".join(lines) + "\n"

