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
    """Waits for what it checks (the record and the CAN log filling), not for a wall time:
    on a loaded machine the service may run fewer cycles in the same seconds."""
    master, slave = os.openpty()
    tty.setraw(slave)
    rec_dir = tmp_path / "rec"
    proc = subprocess.Popen(
        [*CLI, "run", "--serial", os.ttyname(slave), "--can", "virtual:cli-test",
         "--can-log", "log", "--record", str(rec_dir), "--duration", "120"],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    run_dir: Path | None = None
    try:
        t0 = time.monotonic()
        seq = 0
        rows = 0
        # the board streams until the record holds 150 rows (written every 0.5 s), at most
        # 240 s: on a cold numba cache (a fresh clone) the warm-up alone takes ~90 s
        while rows < 150 and time.monotonic() - t0 < 240.0 and proc.poll() is None:
            t_us = int((time.monotonic() - t0) * 1e6)
            for m in (Attitude(0.0, 0.0), Heading(0.1), Pressure(101325.0 + 10000.0, 12.0)):
                os.write(master, encode(m, seq, t_us))
                seq = (seq + 1) & 0xFFFF
            time.sleep(0.02)
            dirs = sorted(rec_dir.glob("*/run.csv")) if rec_dir.exists() else []
            if dirs:
                run_dir = dirs[0].parent
                rows = sum(1 for _ in dirs[0].open()) - 2  # header and units lines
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
    assert run_dir is not None, err
    # the threads sharing the loop's GIL go just below it when the loop got SCHED_FIFO
    if "real-time: SCHED_FIFO 20" in err:  # root, or LimitRTPRIO
        line = next(x for x in err.splitlines() if "helper threads at" in x)
        assert "helper threads at SCHED_FIFO 10 (" in line, line
        assert "RunRecorder(" in line and "CanTrafficLog(" in line, line
        assert "MainThread" not in line, line  # the loop's own thread stays at 20
    else:  # refused: one warning from the loop, nothing more about its helpers
        assert "helper threads" not in err, err
    dec = ThrusterBusDecoder()
    cmds: list[ThrusterCommand] = []
    for msg in can.LogReader(str(run_dir / "can.log")):
        if msg.arbitration_id in (CMD_A_ID, CMD_B_ID):
            c = dec.decode(msg.arbitration_id, bytes(msg.data))
            assert isinstance(c, ThrusterCommand)
            cmds.append(c)
    assert len(cmds) > 100  # 2 frames per cycle, ≥ 150 cycles recorded
    last = cmds[-6:]
    assert all(not c.armed and all(v == 0.0 for v in c.speeds_rps) for c in last)
    rec = (run_dir / "run.csv").read_text().splitlines()
    assert rec[0].startswith("t,mode,armed")
    assert rec[1].startswith("# units: t=s,mode=code")
    assert len(rec) > 150


def test_a_restart_writes_a_new_record_and_keeps_the_old_one(tmp_path: Path) -> None:
    """systemd's Restart=on-failure: the crashed run's record must survive the restart."""
    rec_dir = tmp_path / "rec"
    for _ in range(2):
        master, slave = os.openpty()
        tty.setraw(slave)
        r = subprocess.run([*CLI, "run", "--serial", os.ttyname(slave), "--can", "virtual:x",
                            "--record", str(rec_dir), "--can-log", "asc", "--duration", "0.5"],
                           capture_output=True, text=True, timeout=60)  # fmt: skip
        os.close(master)
        os.close(slave)
        assert r.returncode == 0, r.stderr
    runs = sorted(rec_dir.iterdir())
    assert len(runs) == 2, runs
    for d in runs:
        assert (d / "run.csv").stat().st_size > 0 and (d / "can.asc").exists()


def test_overrides_are_checked_as_the_file_is() -> None:
    r = subprocess.run([*CLI, "check-config", "--baud", "-5", "--bitrate", "0"],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2
    assert "command line --baud: serial.baudrate: must be > 0 (got -5)" in r.stderr
    r = subprocess.run([*CLI, "check-config", "--bitrate", "0"], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.returncode == 2 and "command line --bitrate: can.bitrate: must be > 0" in r.stderr
    r = subprocess.run([*CLI, "check-config", "--rate", "5000"], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.returncode == 2 and "service.rate_hz: must be <= 2000" in r.stderr


@pytest.mark.parametrize("cmd", [["rov-controller"], ["rov-hil"], ["rov-bench"]])
def test_every_command_has_a_version(cmd: list[str]) -> None:
    v = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
    assert v.returncode == 0 and v.stdout.startswith(f"{cmd[0]} ")


@pytest.mark.parametrize("cmd", [
    ["rov-controller"], ["rov-controller", "run"], ["rov-controller", "check-config"],
    ["rov-hil"], ["rov-hil", "demo"], ["rov-hil", "paper"], ["rov-hil", "serve"],
    ["rov-hil", "soak"], ["rov-hil", "campaign"], ["rov-hil", "tune"], ["rov-hil", "scenarios"],
    ["rov-bench"],
])  # fmt: skip
def test_every_help_is_plain_text_with_a_description(cmd: list[str]) -> None:
    h = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=60)
    assert h.returncode == 0
    for rst in ("``", ":class:", ":func:", ":meth:", ":data:"):  # no raw reStructuredText
        assert rst not in h.stdout, (cmd, rst)
    body = h.stdout.split("\n\n", 2)
    assert len(body) >= 2 and len(body[1].strip()) > 20, h.stdout[:300]  # a description
