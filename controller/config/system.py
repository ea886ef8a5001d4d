"""The whole vehicle file: :class:`SystemConfig` and :func:`load_system_config`.

Parsed once from ``config/ariana-i.toml`` into frozen dataclasses. Per-DOF vectors are
ordered ``x, y, z, roll, pitch, yaw`` (earth frame η, NED, z down) or ``surge, sway,
heave, roll, pitch, yaw`` (body frame ν) and have 6 elements. Units are in the field names
or the comments. Each table's schema lives in its own module of this package.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rov_config import shipped

from controller.config.control import AllocationConfig, ControllerConfig, ControllerKind
from controller.config.estimation import EstimatorConfig
from controller.config.gcs import MavlinkConfig
from controller.config.guidance import SetpointConfig
from controller.config.loader import ConfigError, ConfigValueError, load_toml, parse_config
from controller.config.service import (
    CanConfig,
    FailsafeConfig,
    PilotConfig,
    RecordsConfig,
    SerialConfig,
    ServiceConfig,
)
from controller.config.vehicle import VehicleConfig
from firmware_iface.thruster_protocol import DRIVER_RATING_RPS, STATUS_PERIOD_S

#: The shipped configuration folder (``config/`` of the repository, ``rov_config`` installed).
CONFIG_DIR = shipped()
DEFAULT_VEHICLE_CONFIG = shipped("ariana-i.toml")

@dataclass(frozen=True)
class SystemConfig:
    """Everything ``config/ariana-i.toml`` holds."""

    vehicle: VehicleConfig
    controller: ControllerConfig
    allocation: AllocationConfig = field(default_factory=AllocationConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    serial: SerialConfig = field(default_factory=SerialConfig)
    can: CanConfig = field(default_factory=CanConfig)
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    pilot: PilotConfig = field(default_factory=PilotConfig)
    records: RecordsConfig = field(default_factory=RecordsConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    setpoint: SetpointConfig = field(default_factory=SetpointConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)

    def __post_init__(self) -> None:
        _cross_check(self)


#: Nominal stream rates (Hz) of the board's two profiles (docs/protocol.md §1.7): 921 600 Bd,
#: and the reduced one below it. Position fixes come at most at 10 Hz in both.
STREAM_RATES_HZ: dict[str, dict[str, float]] = {
    "nominal": {"pressure": 50.0, "attitude": 100.0, "heading": 50.0, "accel": 100.0,
                "rates": 100.0, "position": 10.0},
    "reduced": {"pressure": 50.0, "attitude": 50.0, "heading": 50.0, "accel": 50.0,
                "rates": 50.0, "position": 10.0},
}  # fmt: skip
NOMINAL_BAUD = 921_600
#: A stream is stale after at least this many nominal periods (docs/protocol.md §1.7).
STALE_PERIODS = 5
#: A driver is lost after at least this many status periods, plus two control periods.
DRIVER_LOST_PERIODS = 3


def _cross_check(c: SystemConfig) -> None:
    """Values of different tables that contradict each other: rejected, both keys named."""
    profile = "nominal" if c.serial.baudrate >= NOMINAL_BAUD else "reduced"
    for stream, rate in STREAM_RATES_HZ[profile].items():
        key = f"{stream}_timeout_s"
        timeout = getattr(c.estimator, key)
        need = STALE_PERIODS / rate
        if timeout < need - 1e-12:
            raise ConfigValueError(
                f"estimator.{key}",
                f"{timeout:g} s is shorter than {STALE_PERIODS} periods of the {stream} stream "
                f"at {rate:g} Hz ({need:g} s), its rate at serial.baudrate = "
                f"{c.serial.baudrate} Bd (docs/protocol.md §1.7): one late frame would make "
                "it stale",
            )
    # two control periods: a status is stamped with the cycle that reads it, and read after
    # that cycle's commands, so it takes effect in the next one (docs/service.md)
    need = DRIVER_LOST_PERIODS * STATUS_PERIOD_S + 2.0 / c.service.rate_hz
    if c.failsafe.driver_timeout_s < need - 1e-12:
        raise ConfigValueError(
            "failsafe.driver_timeout_s",
            f"{c.failsafe.driver_timeout_s:g} s is shorter than {DRIVER_LOST_PERIODS} driver "
            f"status periods ({STATUS_PERIOD_S:g} s) plus two control periods at "
            f"service.rate_hz = {c.service.rate_hz:g} Hz ({need:g} s): a status is read "
            "after the cycle's commands and acts in the next cycle",
        )
    # the disturbance feed-forward, when RAFSMC flies (an unused table is only checked alone)
    r = c.controller.rafsmc
    dob = r.disturbance_feedforward_hz if r and c.controller.kind is ControllerKind.RAFSMC else ()
    if any(dob) and not c.estimator.command_model:
        raise ConfigValueError(
            "controller.rafsmc.disturbance_feedforward_hz",
            "needs estimator.command_model = true: without the commanded wrench the "
            "estimator's d is the whole acceleration, the law's own included",
        )
    for i, hz in enumerate(dob):
        if hz > c.service.rate_hz / 10.0:
            raise ConfigValueError(
                f"controller.rafsmc.disturbance_feedforward_hz[{i}]",
                f"{hz:g} Hz is above a tenth of service.rate_hz = {c.service.rate_hz:g} Hz: "
                "the feed-forward would pass the estimator's noise and delay",
            )
    if c.failsafe.driver_speed_fault_after_s < STATUS_PERIOD_S:
        raise ConfigValueError(
            "failsafe.driver_speed_fault_after_s",
            f"must be at least one driver status period ({STATUS_PERIOD_S:g} s): a speed "
            "fault needs two status frames",
        )
    for i, t in enumerate(c.vehicle.thrusters):
        for n, key in ((t.max_speed_rps, "force_max_N"), (-t.min_speed_rps, "force_min_N")):
            if n > DRIVER_RATING_RPS + 1e-9:
                raise ConfigValueError(
                    f"vehicle.thrusters[{i}].{key}",
                    f"needs {n:.1f} rev/s with its C_T, beyond the drivers' rating of "
                    f"{DRIVER_RATING_RPS:g} rev/s (docs/protocol.md §2.3): the driver would "
                    "clamp it and the allocation would count on thrust that never comes",
                )


def load_system_config(
    path: str | Path = DEFAULT_VEHICLE_CONFIG, overrides: Mapping[str, Override] | None = None
) -> SystemConfig:
    """Parse the vehicle file; raises :class:`ConfigError` naming the file and key.

    ``overrides`` maps a dotted key (``"serial.baudrate"``) to an :class:`Override` (the
    value and where it came from, e.g. ``--baud``): it replaces the file's value before the
    file is parsed, so it goes through exactly the same checks, and a rejected override is
    reported against its source rather than the file.
    """
    p = Path(path)
    table = load_toml(p)
    for key, ov in (overrides or {}).items():
        *parents, leaf = key.split(".")
        node = table
        for k in parents:
            node = node.setdefault(k, {})
        node[leaf] = ov.value
    try:
        return parse_config(SystemConfig, table, str(p))
    except ConfigError as exc:
        for key, given in (overrides or {}).items():
            if exc.key == key or exc.key.startswith((f"{key}[", f"{key}.")):
                raise ConfigError(given.source, exc.key, exc.why) from None
        raise


@dataclass(frozen=True)
class Override:
    """A value given outside the file (a command-line option) for one config key."""

    value: Any
    source: str  # where it came from, for the error message: "--baud"
