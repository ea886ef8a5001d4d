"""Interoperability: a scripted session with real MAVProxy (headless), unsigned and signed.

MAVProxy listens (``--master=udpin:127.0.0.1:PORT``, its default modules loaded, as a user
runs it), the bridge (in its own process, the default) sends to it. A small MAVProxy
module (mavproxy_modules/rov_session.py) types MAVProxy's own commands once the
parameters are in: ``arm throttle``, ``mode ALT_HOLD``, ``mode STABILIZE``, ``mode
SURFACE``, ``param set``, ``disarm``, waiting each time until MAVProxy shows the result.
The test then reads MAVProxy's output (no false warning: fence breach, link down, …) and
its telemetry log (tlog) with pymavlink. MAVProxy must be installed (``pip install
mavproxy``, in the test extras): the test fails, it does not skip, when it is missing.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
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

MODULES = Path(__file__).parent / "mavproxy_modules"
SCRIPT = [
    ["arm throttle", ["armed", True]],
    ["mode ALT_HOLD", ["mode", "ALT_HOLD"]],
    ["mode STABILIZE", ["mode", "STABILIZE"]],
    ["mode SURFACE", ["mode", "SURFACE"]],
    ["param set RAFSMC_K_Z 1.2", ["param", "RAFSMC_K_Z", 1.2]],
    ["disarm", ["armed", False]],
]
#: What MAVProxy says when something is wrong with the vehicle or the link: none of it may
#: appear in a session where nothing is wrong.
FALSE_ALARMS = re.compile(
    r"fence breach|disabled|no link|link \d down|heartbeat.*lost|lost|timeout|"
    r"timed out|failed|FAILED|denied|DENIED|unsupported|UNSUPPORTED|error|warning|"
    r"Battery|battery|low|Bad|unhealthy|EMERGENCY|CRITICAL|Traceback|rejected",
)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def read_tlog(path: Path, key: bytes | None) -> list[Any]:
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    if key is not None:  # strict: every packet must carry a valid signature with our key
        log.setup_signing(key, sign_outgoing=False, allow_unsigned_callback=None)
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    log.close()
    return out


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_a_scripted_mavproxy_session(tmp_path: Path, signed: bool) -> None:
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
    report = tmp_path / "session.jsonl"
    cmd = [
        sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
        "--daemon", "--non-interactive", f"--state-basedir={tmp_path}", f"--logfile={tlog}",
        "--load-module=rov_session",
    ]  # fmt: skip
    env = {**os.environ, "HOME": str(home), "MAVLINK20": "1",
           "PYTHONPATH": os.pathsep.join([str(MODULES), os.environ.get("PYTHONPATH", "")]),
           "ROV_SESSION_SCRIPT": json.dumps(SCRIPT), "ROV_SESSION_REPORT": str(report)}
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
        pacer.until(lambda: proc.poll() is not None, 90.0, "the scripted session to end")
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            out = proc.communicate(timeout=15)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
        bridge.close()
        h.close()
    events = [json.loads(line) for line in report.read_text().splitlines()]
    kinds = [e["event"] for e in events]
    assert "timeout" not in kinds, (events, out)
    done = [e["command"] for e in events if e["event"] == "ok"]
    assert done == [c for c, _ in SCRIPT], (events, out)
    assert bridge.counters.rejected == 0, (bridge.counters, out)  # MAVProxy signs with our key
    # what MAVProxy said: the modes by ArduSub's names, and no alarm
    assert "Mode MANUAL" in out and "Received 57 parameters" in out, out
    said = [ln for ln in out.splitlines() if not re.match(r"(Unl|L)oad(ing|ed) module", ln)]
    alarms = [ln for ln in said if FALSE_ALARMS.search(ln)]
    assert not alarms, (alarms, out)
    # its tlog: an ArduSub vehicle, its parameters, MAVProxy's FTP tried once and NAKed
    msgs = read_tlog(tlog, key)
    ours = [m for m in msgs if m.get_srcSystem() == 1]
    theirs = [m for m in msgs if m.get_srcSystem() == 255]
    types = Counter(m.get_type() for m in ours)
    hb = next(m for m in ours if m.get_type() == "HEARTBEAT")
    assert hb.type == M.MAV_TYPE_SUBMARINE and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert types["PARAM_VALUE"] >= 57 and types["HOME_POSITION"] >= 1, types
    assert types["FILE_TRANSFER_PROTOCOL"] >= 1  # the NAK
    ftp_requests = [m for m in theirs if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
    assert 1 <= len(ftp_requests) <= 3, len(ftp_requests)  # no 24 retries
    if signed:
        assert all(m.get_signed() for m in ours)
    # connect → all parameters, on MAVProxy's clock (the target is 2 s: rov-bench measures
    # it; a loaded machine may take longer, so this only bounds it loosely)
    t_connect = next(m._timestamp for m in ours if m.get_type() == "HEARTBEAT")
    t_params = next(e["t"] for e in events if e["event"] == "params_loaded")
    assert 0.0 < t_params - t_connect < 15.0, t_params - t_connect
