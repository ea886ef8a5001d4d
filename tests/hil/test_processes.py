"""Simulator and service as separate processes on python-can's udp_multicast interface, inside
a network namespace that holds nothing but loopback (created by the test; CI runs as root):
they find each other and track, and SIGKILL of the service lets the drivers' watchdog stop
the motors in time."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
NETNS = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && "


def in_netns(cmd: str, timeout: float) -> subprocess.CompletedProcess[str]:
    assert shutil.which("unshare") and shutil.which("ip"), "needs util-linux and iproute2"
    r = subprocess.run(["unshare", "-n", "sh", "-c", NETNS + cmd], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout)  # fmt: skip
    assert "Operation not permitted" not in r.stderr, (
        "creating a network namespace needs root (CI runs as root): " + r.stderr[-500:]
    )
    return r


def test_two_processes_on_udp_multicast_find_each_other_and_track(tmp_path: Path) -> None:
    r = in_netns(f"{sys.executable} -m hil_sim.cli demo --can udp_multicast:239.74.163.2 "
                 f"--duration 20 --out {tmp_path}", timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["armed"]
    assert s["command_all_finite"]
    for dof, bound in (("z", 0.10), ("roll", 0.03), ("pitch", 0.03), ("yaw", 0.05)):
        assert s["dof"][dof]["controlled"], dof
        assert s["dof"][dof]["rms_error"] < bound, (dof, s["dof"][dof])
    truth = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    assert truth["z"].max() > 0.5  # it really dived: the commands reached the drivers


def test_two_processes_on_a_socket_pair_track_and_end_cleanly(tmp_path: Path) -> None:
    """--can socketpair: the demo makes the pair, each process gets one end (no root); the
    simulator stops cleanly when the service's end closes and still writes its truth."""
    r = subprocess.run([sys.executable, "-m", "hil_sim.cli", "demo", "--can", "socketpair",
                        "--duration", "15", "--no-mavlink", "--out", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["armed"] and s["command_all_finite"]
    assert s["clock"] == "realtime (two processes)"
    # the service's own loop figures and failsafes reach the summary (loop.json, the record)
    assert s["loop_figures"]["cycles"] > 15 * 200 * 0.9, s["loop_figures"]
    assert s["loop_missed_cycles"] == s["loop_figures"]["missed_deadlines"]
    assert isinstance(s["failsafe_events"], list)
    assert all(e["failsafe"] and isinstance(e["active"], bool) for e in s["failsafe_events"])
    for dof, bound in (("z", 0.10), ("roll", 0.03), ("pitch", 0.03)):
        assert s["dof"][dof]["rms_error"] < bound, (dof, s["dof"][dof])
    truth = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    assert truth["z"].max() > 0.5  # the commands crossed the socket pair to the drivers


def test_sigkill_of_the_service_stops_the_thrusters_within_the_watchdog(tmp_path: Path) -> None:
    r = in_netns(f"{sys.executable} tests/hil/netns_kill.py {tmp_path}", timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    kill_t = float((tmp_path / "kill_time").read_text())
    truth = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    thrust = np.column_stack([truth[f"thrust_T{i + 1}"] for i in range(8)])
    t = truth["t"]
    before = (t > kill_t - 1.0) & (t < kill_t)
    assert np.abs(thrust[before]).max() > 1.0  # the service was driving the thrusters
    # driver watchdog 250 ms, then the rotors spin down (time constant 50 ms)
    after = t > kill_t + 0.25 + 0.3
    assert after.sum() > 100
    assert np.abs(thrust[after]).max() < 0.1, np.abs(thrust[after]).max()
