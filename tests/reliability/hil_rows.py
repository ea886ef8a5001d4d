"""Vehicle-level fault rows in HIL lockstep (simulator + real service over a pty and CAN):
scenarios built in code, shared by the freeze rows and the soak."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from controller.config.guidance import MissionConfig, WaypointSpec
from hil_sim.demo import HilRun
from hil_sim.scenario import FaultKind, FaultSpec, ScenarioConfig

FREEZE_START_S = 10.0
FREEZE_END_S = 14.0


def hold_scenario(name: str, duration_s: float, faults: tuple[FaultSpec, ...] = ()
                  ) -> ScenarioConfig:  # fmt: skip
    return ScenarioConfig(
        name=name, description="hold 2 m with a fault", duration_s=duration_s, seed=3,
        initial_eta=(0.0, 0.0, 1.0, 0, 0, 0),
        mission=MissionConfig(arm_at_s=2.5, waypoints=(
            WaypointSpec(0.0, (0.0, 0.0, 1.0, 0, 0, 0)),
            WaypointSpec(6.0, (0.0, 0.0, 2.0, 0, 0, 0)))),
        faults=faults,
    )  # fmt: skip


def run_freeze(stream: str, out: Path) -> tuple[HilRun, dict[str, Any]]:
    sc = hold_scenario(f"freeze-{stream}", FREEZE_END_S + 2.0, (
        FaultSpec(FaultKind.SENSOR_FREEZE, FREEZE_START_S, FREEZE_END_S, stream=stream),))
    run = HilRun(sc, out, lockstep=True, progress=False, can_log=False)
    return run, run.run()
