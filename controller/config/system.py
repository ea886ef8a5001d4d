"""The whole vehicle file: :class:`SystemConfig` and :func:`load_system_config`.

Parsed once from ``config/ariana-i.toml`` into frozen dataclasses. Per-DOF vectors are
ordered ``x, y, z, roll, pitch, yaw`` (earth frame η, NED, z down) or ``surge, sway,
heave, roll, pitch, yaw`` (body frame ν) and have 6 elements. Units are in the field names
or the comments. Each table's schema lives in its own module of this package.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from controller.config.control import AllocationConfig, ControllerConfig
from controller.config.estimation import EstimatorConfig
from controller.config.gcs import MavlinkConfig
from controller.config.guidance import SetpointConfig
from controller.config.loader import load_toml, parse_config
from controller.config.service import (
    CanConfig,
    FailsafeConfig,
    PilotConfig,
    RecordsConfig,
    SerialConfig,
    ServiceConfig,
)
from controller.config.vehicle import VehicleConfig

#: The repository's ``config/`` folder (the project runs from a checkout or an editable install).
CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
DEFAULT_VEHICLE_CONFIG = CONFIG_DIR / "ariana-i.toml"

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


def load_system_config(path: str | Path = DEFAULT_VEHICLE_CONFIG) -> SystemConfig:
    """Parse the vehicle file; raises :class:`ConfigError` naming the file and key."""
    p = Path(path)
    return parse_config(SystemConfig, load_toml(p), str(p))
