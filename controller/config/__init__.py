"""Configuration: the schema of every file, parsed once into frozen dataclasses.

One module per table family (``vehicle``, ``control``, ``estimation``, ``guidance``,
``service``, ``gcs``), the typed TOML loader (``loader``) and the whole file
(``system``). Nothing here imports the code that uses the configuration.
"""

from controller.config.control import (
    Afsmc2Config,
    AllocationConfig,
    AllocationPriority,
    ControllerConfig,
    ControllerKind,
    FuzzyConfig,
    PidConfig,
    RafsmcConfig,
    SmcConfig,
)
from controller.config.estimation import EstimatorConfig
from controller.config.gcs import MavlinkConfig
from controller.config.guidance import SetpointConfig
from controller.config.loader import ConfigError, ConfigValueError
from controller.config.service import (
    CanConfig,
    CanLogFormat,
    FailsafeAction,
    FailsafeActionsConfig,
    FailsafeConfig,
    PilotConfig,
    RecordsConfig,
    RecordWriter,
    SerialConfig,
    ServiceConfig,
)
from controller.config.system import (
    CONFIG_DIR,
    DEFAULT_VEHICLE_CONFIG,
    Override,
    SystemConfig,
    load_system_config,
)
from controller.config.vehicle import RestoringConfig, ThrusterConfig, VehicleConfig

__all__ = [
    "CONFIG_DIR",
    "DEFAULT_VEHICLE_CONFIG",
    "Afsmc2Config",
    "AllocationConfig",
    "AllocationPriority",
    "CanConfig",
    "CanLogFormat",
    "ConfigError",
    "ConfigValueError",
    "ControllerConfig",
    "ControllerKind",
    "EstimatorConfig",
    "FailsafeAction",
    "FailsafeActionsConfig",
    "FailsafeConfig",
    "FuzzyConfig",
    "MavlinkConfig",
    "Override",
    "PidConfig",
    "PilotConfig",
    "RafsmcConfig",
    "RecordWriter",
    "RecordsConfig",
    "RestoringConfig",
    "SerialConfig",
    "ServiceConfig",
    "SetpointConfig",
    "SmcConfig",
    "SystemConfig",
    "ThrusterConfig",
    "VehicleConfig",
    "load_system_config",
]
