"""The shipped systemd unit is well-formed and starts the console script the package installs."""

from __future__ import annotations

import configparser
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_unit_file_has_notify_watchdog_restart() -> None:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read(ROOT / "deploy" / "rov-controller.service")
    svc = cp["Service"]
    assert svc["Type"] == "notify"
    assert svc["Restart"] == "on-failure"
    assert svc["WatchdogSec"].rstrip("s").isdigit()
    assert svc["KillSignal"] == "SIGTERM"
    assert "rov-controller run" in svc["ExecStart"]
    assert cp["Install"]["WantedBy"] == "multi-user.target"
    # the real-time set-up the service asks for is permitted
    assert svc["CPUSchedulingPolicy"] == "fifo" and int(svc["LimitRTPRIO"]) >= 20
    assert svc["LimitMEMLOCK"] == "infinity" and svc["CPUAffinity"]


def test_console_script_is_installed() -> None:
    assert shutil.which("rov-controller") is not None
