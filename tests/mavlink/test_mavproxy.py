"""Interoperability: real MAVProxy (headless) against the bridge, unsigned and signed.

MAVProxy listens (``--master=udpin:127.0.0.1:PORT``), the bridge sends to it, MAVProxy's
heartbeats and parameter requests come back; its telemetry log (tlog) is read back with
pymavlink. MAVProxy must be installed (``pip install mavproxy``, in the test extras): the
test fails, it does not skip, when it is missing.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from controller.config.gcs import MavlinkConfig, load_signing_key
from controller.gcs.bridge import MavlinkBridge
from hil_sim.harness import Harness
from tests.mavlink.conftest import PASSPHRASE, TEST_RATES
from tests.mavlink.gcs import M, Pacer, mavutil


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def read_tlog(path: Path, key: bytes | None) -> list[Any]:
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    if key is not None:  # strict: every packet must carry a valid signature with our key
        log.setup_signing(key, sign_outgoing=False, allow_unsigned_callback=None)
    out = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        out.append(m)
    log.close()
    return out


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_mavproxy_sees_an_ardusub_vehicle(tmp_path: Path, signed: bool) -> None:
    if importlib.util.find_spec("MAVProxy") is None:
        pytest.fail("MAVProxy is not installed: pip install mavproxy (listed in the test extras)")
    port = free_udp_port()
    home = tmp_path / "home"
    (home / ".mavproxy").mkdir(parents=True)
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(PASSPHRASE + "\n")
    key_file.chmod(0o600)
    key = load_signing_key(key_file) if signed else None
    if signed:  # MAVProxy's own key store: "host:port passphrase"
        (home / ".mavproxy" / "signing.keys").write_text(f"127.0.0.1:{port} {PASSPHRASE}\n")
    tlog = tmp_path / "mav.tlog"
    cmd = [
        sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
        "--daemon", "--non-interactive", f"--state-basedir={tmp_path}", f"--logfile={tlog}",
        "--default-modules=log,signing,param,mode,arm,cmdlong",
    ]  # fmt: skip
    env = {**os.environ, "HOME": str(home), "MAVLINK20": "1"}
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    h = Harness()
    h.truth.depth_m = 2.0
    h.settle(1.0)
    cfg = MavlinkConfig(
        enabled=True, address=f"udpout:127.0.0.1:{port}", source_system=1,
        signing_key_file=str(key_file) if signed else "", **TEST_RATES,
    )  # fmt: skip
    bridge = MavlinkBridge(h.service, cfg)
    bridge.start()
    pacer = Pacer(h)
    out = ""
    try:
        pacer.until(lambda: bridge.gcs_connected or proc.poll() is not None, 20.0,
                    "MAVProxy's heartbeat at the bridge")  # fmt: skip
        assert proc.poll() is None, "MAVProxy exited early"
        pacer.run(3.0)  # telemetry, and MAVProxy's parameter download
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            out = proc.communicate(timeout=15)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
        bridge.close()
        h.close()
    assert bridge.counters.rejected == 0, (bridge.counters, out)  # MAVProxy signs with our key
    msgs = read_tlog(tlog, key)
    ours = [m for m in msgs if m.get_srcSystem() == 1]
    types = Counter(m.get_type() for m in ours)
    hb = next(m for m in ours if m.get_type() == "HEARTBEAT")
    assert hb.type == M.MAV_TYPE_SUBMARINE and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA, out
    assert types["ATTITUDE"] > 10 and types["SCALED_PRESSURE"] > 5, (types, out)
    assert types["PARAM_VALUE"] >= 56, (types, out)  # MAVProxy fetched the parameter list
    if signed:
        assert all(m.get_signed() for m in ours)
    assert hb.custom_mode == 19
    assert "Mode MANUAL" in out, out  # MAVProxy names our custom mode with ArduSub's table
    assert "Received 56 parameters" in out, out
