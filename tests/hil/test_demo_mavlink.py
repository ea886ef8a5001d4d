"""``rov-hil demo --mavlink ADDR --sysid N --config FILE``: any vehicle config, a signing
key included, demoed without editing the shipped one; the vehicle's own tlog in the
output folder, readable by pymavlink; bad options are one-line errors."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.config import DEFAULT_VEHICLE_CONFIG
from controller.config.gcs import load_signing_key
from tests.mavlink.gcs import GcsClient, mavutil

PASSPHRASE = "demo-key-0123"


def vehicle_with_key(tmp: Path) -> tuple[Path, Path]:
    key = tmp / "mavlink.key"
    key.write_text(PASSPHRASE + "\n")
    key.chmod(0o600)
    text = DEFAULT_VEHICLE_CONFIG.read_text()
    text = text.replace('signing_key_file = ""', f'signing_key_file = "{key}"')
    cfg = tmp / "my-vehicle.toml"
    cfg.write_text(text)
    return cfg, key


def read_tlog(path: Path, key: bytes) -> list[object]:
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    log.setup_signing(key, sign_outgoing=False, allow_unsigned_callback=None)
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    log.close()
    return out


def test_a_demo_with_its_own_address_sysid_and_signed_config(tmp_path: Path) -> None:
    cfg, key_file = vehicle_with_key(tmp_path)
    key = load_signing_key(key_file)
    gcs = GcsClient(key=key, accept_unsigned=False)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "hil_sim.cli", "demo", "--duration", "6", "--no-plots",
           "--mavlink", gcs.address, "--sysid", "7", "--config", str(cfg), "--out", str(out)]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    finally:
        gcs.close()
    assert r.returncode == 0, r.stderr[-3000:]
    assert "MAVLink udpout:127.0.0.1" in r.stderr and "as system 7" in r.stderr
    hbs = [m for m in gcs.messages("HEARTBEAT", t0) if m.get_srcSystem() == 7]
    assert hbs and all(m.get_signed() for m in hbs)
    # the vehicle's own log: everything it sent, signed with the demo's key
    tlog = out / "vehicle.tlog"
    msgs = read_tlog(tlog, key)
    ours = [m for m in msgs if m.get_srcSystem() == 7]  # type: ignore[attr-defined]
    types = {m.get_type() for m in ours}  # type: ignore[attr-defined]
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS"} <= types
    assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255  # type: ignore[attr-defined]
               for m in msgs)  # what it accepted from the GCS too  # fmt: skip
    assert "vehicle.tlog" in r.stdout


@pytest.mark.parametrize(("args", "words"), [
    (["--sysid", "0"], "--sysid"),
    (["--mavlink", "udpout:127.0.0.1:14550", "--sysid", "255"], "must be <= 254"),
    (["--mavlink", "nonsense"], "--mavlink"),
    (["--config", "/nonexistent/vehicle.toml"], "cannot read"),
])  # fmt: skip
def test_bad_demo_options_are_one_line_errors(tmp_path: Path, args: list[str],
                                              words: str) -> None:  # fmt: skip
    cmd = [sys.executable, "-m", "hil_sim.cli", "demo", "--lockstep", "--duration", "1",
           "--no-plots", "--out", str(tmp_path / "x"), *args]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert words in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
