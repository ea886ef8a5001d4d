"""Scenarios for the HIL simulator: what the vehicle is asked to do, in what sea, and which
faults strike when (``config/scenarios/<name>.toml``), and the simulator's own settings
(``config/hil.toml``)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path

from controller.config import (
    CONFIG_DIR,
    DEFAULT_VEHICLE_CONFIG,
    RestoringConfig,
    VehicleConfig,
    load_system_config,
)
from controller.config.guidance import MissionConfig
from controller.config.loader import ConfigValueError, bounded, load_toml, parse_config
from hil_sim.board_emulation import STREAMS, BoardConfig
from hil_sim.disturbances import CurrentSettings, RandomWrenchSettings
from hil_sim.plant_error import PlantErrorConfig, true_plant

SCENARIO_DIR = CONFIG_DIR / "scenarios"
HIL_CONFIG = CONFIG_DIR / "hil.toml"


class FaultKind(enum.Enum):
    """Faults a scenario can inject, each from ``start_s`` to ``end_s`` (s after start)."""

    SENSOR_STOP = "sensor_stop"  # the stream sends nothing
    SENSOR_FREEZE = "sensor_freeze"  # the stream repeats its last value
    SERIAL_GARBAGE = "serial_garbage"  # random bytes on the line, ``bytes_per_s``
    THRUSTER_FAIL = "thruster_fail"  # the propeller gives no thrust; the driver still answers
    DRIVER_SILENT = "driver_silent"  # the driver sends nothing and ignores commands
    DRIVER_FAULT = "driver_fault"  # the driver reports a hardware fault, motor stopped
    CAN_SEND_ERRORS = "can_send_errors"  # the service's CAN sends fail
    CURRENT_STEP = "current_step"  # the current changes by ``current_ned_mps``
    BUOYANCY_CHANGE = "buoyancy_change"  # net buoyancy changes by ``buoyancy_N`` (+ = floats up)
    DRIVER_REBOOT = "driver_reboot"  # the driver loses power; at end_s it resets (BOOT)
    BOARD_RESET = "board_reset"  # the board loses power; at end_s: seq 0, its clock from 0
    BOARD_TIME_JUMP = "board_time_jump"  # the board's clock reads ``jump_s`` ahead meanwhile
    FOREIGN_COMMANDER = "foreign_commander"  # a second topside arms every driver at speed_rps
    STATUS_SPOOF = "status_spoof"  # the driver is silent, another node replays its status


@dataclass(frozen=True)
class FaultSpec:
    kind: FaultKind
    start_s: float = bounded(ge=0.0)
    end_s: float = bounded(1.0e9, ge=0.0)
    stream: str = ""  # for SENSOR_*
    node: int = bounded(0, ge=0, le=8)  # for THRUSTER_FAIL, DRIVER_*
    bytes_per_s: float = bounded(0.0, ge=0.0)  # for SERIAL_GARBAGE
    current_ned_mps: tuple[float, ...] = bounded((0.0, 0.0, 0.0), length=3)  # CURRENT_STEP
    buoyancy_N: float = 0.0  # BUOYANCY_CHANGE
    jump_s: float = 600.0  # BOARD_TIME_JUMP, s (negative: back)
    speed_rps: float = bounded(20.0, ge=-50.0, le=50.0)  # FOREIGN_COMMANDER, rev/s

    def __post_init__(self) -> None:
        if self.end_s <= self.start_s:
            raise ConfigValueError("end_s", "must be > start_s")
        sensor = self.kind in (FaultKind.SENSOR_STOP, FaultKind.SENSOR_FREEZE)
        if sensor and self.stream not in STREAMS:
            raise ConfigValueError("stream", f"must be one of {list(STREAMS)}")
        per_node = (FaultKind.THRUSTER_FAIL, FaultKind.DRIVER_SILENT, FaultKind.DRIVER_FAULT,
                    FaultKind.DRIVER_REBOOT, FaultKind.STATUS_SPOOF)  # fmt: skip
        if self.kind in per_node and not 1 <= self.node <= 8:
            raise ConfigValueError("node", "must be a thruster node id 1..8")
        if self.kind is FaultKind.SERIAL_GARBAGE and self.bytes_per_s <= 0.0:
            raise ConfigValueError("bytes_per_s", "must be > 0 for serial_garbage")

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


@dataclass(frozen=True)
class ExpectConfig:
    """What the scenario's test asserts (bounds the runs must meet)."""

    # per DOF, after ``settle_s``: RMS and max |truth − reference| (m, rad); inf: unchecked
    rms_error: tuple[float, ...] = bounded((math.inf,) * 6, length=6, gt=0.0)
    max_abs_error: tuple[float, ...] = bounded((math.inf,) * 6, length=6, gt=0.0)
    settle_s: float = bounded(5.0, ge=0.0)  # s after arming before errors count
    failsafes: tuple[str, ...] = ()  # failsafe names that must fire
    failsafe_deadline_s: float = bounded(1.0, gt=0.0)  # after the fault's start_s
    forbid_failsafes: tuple[str, ...] = ()  # failsafe names that must not fire
    events: tuple[str, ...] = ()  # texts some event (failsafe, mode, refusal) must contain
    # every driver ARMED within this long after the service armed (s; inf: unchecked)
    drivers_armed_within_s: float = bounded(math.inf, gt=0.0)
    # after each fault's end_s: every DOF valid and every driver ARMED within (s)
    recover_within_s: float = bounded(math.inf, gt=0.0)
    # at hold (hil_sim.demo_metrics.hold_mask): each thruster's commanded force, N
    hold_command_std_max_N: float = bounded(math.inf, gt=0.0)  # standard deviation
    hold_at_limit_max_share: float = bounded(1.0, ge=0.0, le=1.0)  # share of cycles at a limit
    # after each step of the sea (current_step, buoyancy_change, [current] step): the mean
    # error over [step + standing_after_s, + standing_window_s] (m, rad); inf: unchecked
    standing_offset_max: tuple[float, ...] = bounded((math.inf,) * 6, length=6, gt=0.0)
    standing_after_s: float = bounded(20.0, ge=0.0)
    standing_window_s: float = bounded(20.0, gt=0.0)
    # the share of each step's disturbance that f̂ has learnt (Δf̂ / Δ truth, the truth
    # mapped into the DOF's acceleration), per DOF; 0: unchecked
    fhat_explained_min: tuple[float, ...] = bounded((0.0,) * 6, length=6, ge=0.0, le=1.0)
    # the adaptive states (RAFSMC: Θ̂_f, ĝ rules, σ) never leave their projection sets
    adaptive_states_bounded: bool = True


@dataclass(frozen=True)
class ScenarioConfig:
    """``config/scenarios/<name>.toml``."""

    name: str
    description: str
    duration_s: float = bounded(gt=0.0, le=7200.0)
    seed: int = bounded(1, ge=0)
    initial_eta: tuple[float, ...] = bounded((0.0,) * 6, length=6)  # the plant's start, m, rad
    mission: MissionConfig = field(default_factory=MissionConfig)  # what the service is asked
    current: CurrentSettings = field(default_factory=CurrentSettings)
    random_wrench: RandomWrenchSettings | None = None
    faults: tuple[FaultSpec, ...] = ()
    expect: ExpectConfig = field(default_factory=ExpectConfig)
    controller_file: str = ""  # another vehicle TOML for the service (relative), "" = default
    # the simulated vehicle's model error; replaces hil.toml's [plant_error] as a whole
    plant_error: PlantErrorConfig | None = None
    # the vehicle is held at initial_eta (on its launch frame, on the winch) until the
    # mission arms it, and released then; false: it drifts from t = 0
    held_until_armed: bool = True

    def __post_init__(self) -> None:
        if self.mission.arm_at_s >= self.duration_s:
            raise ConfigValueError("mission.arm_at_s", "must be < duration_s")


@dataclass(frozen=True)
class HilConfig:
    """``config/hil.toml``: the simulator's plant and board."""

    physics_dt_s: float = bounded(0.001, gt=0.0, le=0.01)  # RK4 step of the plant, s
    restoring: RestoringConfig = field(default_factory=RestoringConfig)  # overrides the vehicle's
    board: BoardConfig = field(default_factory=BoardConfig)
    # how the simulated vehicle differs from the controller's model (hil_sim.plant_error)
    plant_error: PlantErrorConfig = field(default_factory=PlantErrorConfig)


def plant_error_of(hil: HilConfig, scenario: ScenarioConfig) -> tuple[PlantErrorConfig, str]:
    """The model error in force for a run and where it comes from (for error messages)."""
    if scenario.plant_error is not None:
        return scenario.plant_error, f"scenario {scenario.name}"
    return hil.plant_error, "hil config"


def _scenario_vehicle(sc: ScenarioConfig) -> VehicleConfig:
    path = CONFIG_DIR / sc.controller_file if sc.controller_file else DEFAULT_VEHICLE_CONFIG
    return load_system_config(path).vehicle


def scenario_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scenario's name, or a ``.toml`` path; ConfigError if none."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = SCENARIO_DIR / f"{name_or_path}.toml"
    if not p.exists():
        from controller.config.loader import ConfigError

        names = sorted(x.stem for x in SCENARIO_DIR.glob("*.toml"))
        raise ConfigError(str(p), "", f"no such scenario (shipped: {', '.join(names)})")
    return p


def load_scenario(name_or_path: str | Path) -> ScenarioConfig:
    p = scenario_path(name_or_path)
    sc = parse_config(ScenarioConfig, load_toml(p), str(p))
    if sc.plant_error is not None:  # checked against the vehicle and the shipped simulator
        true_plant(_scenario_vehicle(sc), load_hil_config().restoring, sc.plant_error, str(p))
    return sc


def load_hil_config(path: str | Path = HIL_CONFIG) -> HilConfig:
    p = Path(path)
    hil = parse_config(HilConfig, load_toml(p), str(p))
    vehicle = load_system_config(DEFAULT_VEHICLE_CONFIG).vehicle
    true_plant(vehicle, hil.restoring, hil.plant_error, str(p))
    return hil


def scenario_names() -> list[str]:
    return sorted(x.stem for x in SCENARIO_DIR.glob("*.toml"))
