"""rov-controller as a user runs it: config errors, overrides, SIGTERM → neutral frames."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tty
from pathlib import Path

import can
import pytest

from firmware_iface.board_protocol import Attitude, Heading, Pressure, encode
from firmware_iface.thruster_protocol import CMD_A_ID, CMD_B_ID, ThrusterBusDecoder, ThrusterCommand

CLI = [sys.executable, "-m", "controller.cli"]


def test_check_config_ok() -> None:
    r = subprocess.run([*CLI, "check-config"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "OK" in r.stdout and "rafsmc" in r.stdout


def test_bad_config_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nname = 3\n")
    r = subprocess.run([*CLI, "check-config", "--config", str(bad)], capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert f"{bad}: vehicle.name: expected a string" in r.stderr


def test_bad_can_override_is_rejected() -> None:
    r = subprocess.run([*CLI, "check-config", "--can", "virtual"], capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "INTERFACE:CHANNEL" in r.stderr


def test_missing_serial_port_is_a_clear_error_exit_1() -> None:
    r = subprocess.run([*CLI, "run", "--serial", "/dev/does-not-exist", "--can", "virtual:x",
                        "--duration", "1"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 1
    assert "cannot open serial port '/dev/does-not-exist'" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_sends_neutral_frames_then_exits_cleanly(tmp_path: Path, sig: int) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    log_path = tmp_path / "can.log"
    proc = subprocess.Popen(
        [*CLI, "run", "--serial", os.ttyname(slave), "--can", "virtual:cli-test",
         "--can-log", str(log_path), "--record", str(tmp_path / "rec"), "--duration", "60"],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        t0 = time.monotonic()
        seq = 0
        while time.monotonic() - t0 < 2.5:  # the board streams for a while
            t_us = int((time.monotonic() - t0) * 1e6)
            for m in (Attitude(0.0, 0.0), Heading(0.1), Pressure(101325.0 + 10000.0, 12.0)):
                os.write(master, encode(m, seq, t_us))
                seq = (seq + 1) & 0xFFFF
            time.sleep(0.02)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err
    assert "neutral commands sent" in err
    assert "Traceback" not in err
    dec = ThrusterBusDecoder()
    cmds: list[ThrusterCommand] = []
    for msg in can.LogReader(str(log_path)):
        if msg.arbitration_id in (CMD_A_ID, CMD_B_ID):
            c = dec.decode(msg.arbitration_id, bytes(msg.data))
            assert isinstance(c, ThrusterCommand)
            cmds.append(c)
    assert len(cmds) > 100  # ~200 Hz × 2 frames for ~2 s
    last = cmds[-6:]
    assert all(not c.armed and all(v == 0.0 for v in c.speeds_rps) for c in last)
    rec = (tmp_path / "rec" / "run.csv").read_text().splitlines()
    assert rec[0].startswith("t,mode,armed")
    assert len(rec) > 100
