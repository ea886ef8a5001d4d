"""The ground-station link: MAVLink telemetry, commands and parameters."""
