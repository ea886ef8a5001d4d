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

from controller.config.control import AllocationConfig, ControllerConfig
from controller.config.estimation import EstimatorConfig
from controller.config.gcs import MavlinkConfig
from controller.config.guidance import SetpointConfig
from controller.config.loader import ConfigError, load_toml, parse_config
from controller.config.service import (
    CanConfig,
    FailsafeConfig,
    PilotConfig,
    RecordsConfig,
    SerialConfig,
    ServiceConfig,
)
from controller.config.vehicle import VehicleConfig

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
