"""rov-bench's ground-station figures: the loop with and without an attack on its link.

    python -m hil_sim.bench_gcs [SECONDS]          (or: rov-bench --only gcs)

The real-time service at 200 Hz, armed in MANUAL, with the MAVLink bridge as deployed
(its own process, listening: ``udpin``), a ground station in another process (heartbeat
1 Hz, counting ATTITUDE) and, for each condition, an attacker in another process:

* ``baseline``: nothing but the ground station;
* ``nan15``: 15 COMMAND_LONG/s with NaN, inf and out-of-range parameters;
* ``params10k``: 10,000 PARAM_REQUEST_LIST/s from one source port;
* ``heartbeat10k``: 10,000 HEARTBEAT/s from one source port;
* ``ports5000``: 5,000 one-byte datagrams, each from a new source port;
* ``baseline2``: the baseline again, last: how far two unloaded windows differ is the
  noise the others are to be judged against;
* ``params10k_thread``: ``params10k`` with the bridge in a thread of the service's
  process (``separate_process = false``), for comparison: what its own process buys.

For each: the loop's wake-up lateness (p50, p99, max) and its missed deadlines during the
window, the ground station's ATTITUDE rate in % of the configured rate, and how long a
genuine DISARM sent by the ground station mid-window took to be acknowledged. The
attacker and the ground station run at nice 19: on the vehicle they are on other
machines, here they share its two cores, and their CPU time is not the bridge's doing.
With root and ``unshare`` the simulator runs in its own process too (as in rov-bench's
real-time group); otherwise it is a thread of the service's process.

``mavproxy_params`` measures real MAVProxy's connect → all parameters (its own clock:
the first vehicle HEARTBEAT to the last PARAM_VALUE of the set, from its tlog).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import multiprocessing as mp
import os
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

CONDITIONS = ("baseline", "nan15", "params10k", "heartbeat10k", "ports5000", "baseline2",
              "params10k_thread")
WHAT = {
    "baseline": "ground station only",
    "baseline2": "ground station only, again (the noise between runs)",
    "params10k_thread": "10k/s PARAM_REQUEST_LIST, bridge in a thread (for comparison)",
    "nan15": "15/s NaN/inf/out-of-range COMMAND_LONG",
    "params10k": "10k/s PARAM_REQUEST_LIST, one port",
    "heartbeat10k": "10k/s HEARTBEAT, one port",
    "ports5000": "5,000 one-byte datagrams, new ports",
}
FIELDS = ("lateness_us_p50", "lateness_us_p99", "lateness_us_max", "missed", "attitude_pct",
          "disarm_ack_ms", "attack_pkts_per_s")  # fmt: skip


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --------------------------------------------------------------------------- processes


def _gcs_proc(port: int, cmds: Any, results: Any) -> None:
    """The ground station: heartbeats, ATTITUDE arrival times, DISARM on request."""
    os.environ["MAVLINK20"] = "1"
    with contextlib.suppress(OSError):
        os.nice(19)
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190, dialect="ardupilotmega")  # fmt: skip
    mav = conn.mav
    att: list[float] = []
    next_hb = 0.0
    disarm: dict[str, float] = {}
    while True:
        now = time.monotonic()
        if now >= next_hb:
            next_hb = now + 1.0
            mav.heartbeat_send(6, 8, 0, 0, 4)
        with contextlib.suppress(Exception):
            while not cmds.empty():
                cmd = cmds.get_nowait()
                if cmd == "stop":
                    results.put(("attitude", att))
                    conn.close()
                    return
                if cmd == "disarm":
                    disarm = {"first": now, "last": 0.0, "tries": 0.0}
        if disarm and now - disarm["last"] >= 0.5:  # a GCS retries an unanswered command
            disarm["last"] = now
            disarm["tries"] += 1
            mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
        if disarm and now - disarm["first"] > 5.0:
            results.put(("disarm", math.inf, disarm["tries"]))
            disarm = {}
        if conn.select(0.002):
            while (m := conn.recv_msg()) is not None:
                t = m.get_type()
                if t == "ATTITUDE":
                    att.append(time.monotonic())
                elif t == "COMMAND_ACK" and m.command == 400 and m.result == 0 and disarm:
                    results.put(("disarm", time.monotonic() - disarm["first"], disarm["tries"]))
                    disarm = {}


def _attack_proc(port: int, kind: str, seconds: float, results: Any) -> None:
    """One attack for ``seconds``; puts the packets sent per second."""
    os.environ["MAVLINK20"] = "1"
    with contextlib.suppress(OSError):
        os.nice(19)
    from pymavlink.dialects.v20 import ardupilotmega as m

    mav = m.MAVLink(None, 255, 190)
    to = ("127.0.0.1", port)

    def pack(msg: Any) -> bytes:
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    sent = 0
    t0 = time.perf_counter()
    if kind == "ports5000":
        n = 5000
        while sent < n:  # spread over the window
            due = min(n, int(n * (time.perf_counter() - t0) / (seconds * 0.8)) + 1)
            while sent < due:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.sendto(b"\x01", to)
                sent += 1
            time.sleep(0.001)
        time.sleep(max(0.0, seconds - (time.perf_counter() - t0)))
    else:
        nan = math.nan
        if kind == "nan15":
            rate = 15.0
            pkts = [pack(mav.command_long_encode(1, 1, 176, 0, nan, 2, 0, 0, 0, 0, 0)),
                    pack(mav.command_long_encode(1, 1, 512, 0, nan, 0, 0, 0, 0, 0, 0)),
                    pack(mav.command_long_encode(1, 1, 176, 0, 1, math.inf, 0, 0, 0, 0, 0)),
                    pack(mav.command_long_encode(1, 1, 400, 0, 1, nan, 0, 0, 0, 0, 0))]
        elif kind == "params10k":
            rate = 10_000.0
            pkts = [pack(mav.param_request_list_encode(1, 1))]
        else:
            rate = 10_000.0
            pkts = [pack(mav.heartbeat_encode(6, 8, 0, 0, 4))]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        while (el := time.perf_counter() - t0) < seconds:
            due = int(el * rate) + 1
            while sent < due:
                s.sendto(pkts[sent % len(pkts)], to)
                sent += 1
            time.sleep(0.001)
        s.close()
    results.put(sent / max(1e-9, time.perf_counter() - t0))


# --------------------------------------------------------------------------- the child


def _child(seconds: float, mode: str, fifo: int = 0) -> dict[str, Any]:
    """In the child (its own network namespace when possible): simulator, service,
    bridge, ground station; the conditions one after the other."""
    import can

    from controller.config import load_system_config
    from controller.gcs.bridge import MavlinkBridge
    from controller.service.loop import ControlService
    from controller.service.realtime import MonotonicClock, tune_process
    from controller.supervision.modes import VehicleMode
    from firmware_iface.can_link import CanLink
    from firmware_iface.serial_link import SerialLink
    from hil_sim.bench import start_simulator
    from hil_sim.demo import service_config
    from hil_sim.scenario import load_scenario

    sc = load_scenario("default")
    base = service_config(load_system_config(), sc)
    tmp = Path(tempfile.mkdtemp(prefix="rov-bench-gcs-"))
    link_path = tmp / "board"
    total = len(CONDITIONS) * (seconds + 4.0) + 30.0
    # the simulator: its own process on udp_multicast ("process"), or a thread
    iface, channel, stop_simulator = start_simulator(mode, link_path, total)
    port = _free_port()
    cfg = dataclasses.replace(
        base,
        service=dataclasses.replace(base.service, rate_hz=200.0, fifo_priority=fifo),
        can=dataclasses.replace(base.can, interface=iface, channel=channel),
        mavlink=dataclasses.replace(base.mavlink, enabled=True, tlog="",
                                    address=f"udpin:127.0.0.1:{port}"),
    )  # fmt: skip
    serial = SerialLink(str(link_path), cfg.serial.baudrate)
    bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel)
    link = CanLink(bus=bus, send_timeout_s=cfg.can.send_timeout_s)
    clock = MonotonicClock()
    svc = ControlService(cfg, serial, link, clock)
    cap = int((seconds + 5.0) * 200 * len(CONDITIONS)) + 1000
    lateness = np.full(cap, np.nan)
    stamp = np.full(cap, np.nan)
    n = [0]

    sched: list[int] = []

    def hook(t: float) -> None:
        if not sched:  # what the loop's thread got (the service or tune_process asks)
            sched.append(os.sched_getscheduler(0))
        i = n[0]
        if i < cap and svc.modes.armed:
            lateness[i] = svc.last_lateness_us
            stamp[i] = time.monotonic()
            n[0] = i + 1

    svc.cycle_hooks.append(hook)
    bridges = [MavlinkBridge(svc, cfg.mavlink)]
    bridges[0].start()
    ctx = mp.get_context("spawn")
    cmds, results = ctx.Queue(), ctx.Queue()
    gcs = ctx.Process(target=_gcs_proc, args=(port, cmds, results), daemon=True)
    gcs.start()
    stop = threading.Event()
    out: dict[str, Any] = {"gcs_mode": mode, "gcs_window_s": seconds,
                           "gcs_attitude_hz_configured": cfg.mavlink.attitude_hz}
    errors: list[str] = []

    def conditions() -> None:
        try:
            time.sleep(2.0)  # surface capture, drivers, the GCS's first heartbeat
            for cond in CONDITIONS:
                if cond.endswith("_thread"):  # the same bridge, in a thread this time
                    bridges[0].close()
                    bridges[0] = MavlinkBridge(svc, dataclasses.replace(
                        cfg.mavlink, separate_process=False))  # fmt: skip
                    bridges[0].start()
                    time.sleep(2.0)  # the GCS's next heartbeat: a peer again
                bridge = bridges[0]
                for _ in range(50):
                    if svc.request_arm(VehicleMode.MANUAL).result(timeout=2.0).accepted:
                        break
                    time.sleep(0.1)
                time.sleep(0.5)
                missed0 = svc.stats.missed_deadlines
                c0 = bridge.counters
                t0 = time.monotonic()
                att_res = ctx.Queue()
                attacker = None
                if not cond.startswith("baseline"):
                    kind = cond.removesuffix("_thread")
                    attacker = ctx.Process(target=_attack_proc, daemon=True,
                                           args=(port, kind, seconds, att_res))  # fmt: skip
                    attacker.start()
                time.sleep(seconds / 2)
                cmds.put("disarm")
                time.sleep(seconds / 2)
                t1 = time.monotonic()
                missed = svc.stats.missed_deadlines - missed0
                rate = 0.0
                if attacker is not None:
                    attacker.join(seconds + 10.0)
                    with contextlib.suppress(Exception):
                        rate = float(att_res.get(timeout=5.0))
                disarm = (math.inf, 0.0)
                with contextlib.suppress(Exception):
                    while True:
                        r = results.get(timeout=6.0)
                        if r[0] == "disarm":
                            disarm = (r[1], r[2])
                            break
                c1 = bridge.counters
                sel = (stamp[: n[0]] >= t0) & (stamp[: n[0]] <= t1)
                lat = lateness[: n[0]][sel]
                k = f"gcs_{cond}_"
                out[k + "lateness_us_p50"] = float(np.percentile(lat, 50)) if lat.size else math.nan
                out[k + "lateness_us_p99"] = float(np.percentile(lat, 99)) if lat.size else math.nan
                out[k + "lateness_us_max"] = float(lat.max()) if lat.size else math.nan
                out[k + "missed"] = float(missed)
                out[k + "cycles"] = float(lat.size)
                out[k + "disarm_ack_ms"] = disarm[0] * 1e3
                out[k + "disarm_tries"] = disarm[1]
                out[k + "attack_pkts_per_s"] = rate
                out[k + "window"] = (t0, t1)
                out[k + "dropped"] = float(c1.rx_dropped - c0.rx_dropped)
                out[k + "invalid"] = float(c1.commands_invalid - c0.commands_invalid)
                out[k + "peers"] = float(bridge.peer_count)
                time.sleep(1.0)
        except Exception as exc:
            errors.append(repr(exc))
        finally:
            stop.set()

    threading.Thread(target=conditions, daemon=True).start()
    # the service asks for [service] fifo_priority itself when it runs
    tune_process(cpu_latency_us=cfg.service.cpu_latency_us)
    try:
        svc.run(stop, duration_s=total)
    finally:
        cmds.put("stop")
        att: list[float] = []
        with contextlib.suppress(Exception):
            while True:
                r = results.get(timeout=10.0)
                if r[0] == "attitude":
                    att = r[1]
                    break
        gcs.join(10.0)
        bridges[0].close()
        link.shutdown()
        serial.close()
        stop_simulator()
    if errors:
        raise RuntimeError("; ".join(errors))
    out["gcs_sched_fifo"] = float(fifo if sched and sched[0] == os.SCHED_FIFO else 0)
    arr = np.array(att)
    for cond in CONDITIONS:
        t0, t1 = out.pop(f"gcs_{cond}_window")
        got = int(((arr >= t0) & (arr <= t1)).sum())
        out[f"gcs_{cond}_attitude_pct"] = 100.0 * got / ((t1 - t0) * cfg.mavlink.attitude_hz)
    return out


def gcs_figures(seconds: float, fifo: int = 0, prefix: str = "gcs") -> dict[str, Any]:
    """The conditions in a child process (its own loopback namespace with root); the
    loop at SCHED_FIFO ``fifo`` when > 0 (and permitted). Keys start with ``prefix``."""
    from hil_sim.bench import NETNS_SETUP

    args = json.dumps({"seconds": seconds, "fifo": fifo})
    child = f"{shlex.quote(sys.executable)} -m hil_sim.bench_gcs --child {shlex.quote(args)}"
    if shutil.which("unshare") and shutil.which("ip") and os.geteuid() == 0:
        cmd = ["unshare", "-n", "sh", "-c", NETNS_SETUP + child + " --mode process"]
    else:
        cmd = [*shlex.split(child), "--mode", "thread"]
    r = subprocess.run(cmd, capture_output=True, text=True,
                       timeout=120 + len(CONDITIONS) * (seconds + 20))  # fmt: skip
    if r.returncode != 0:
        raise RuntimeError(f"gcs child failed: {r.stderr[-2000:]}")
    res: dict[str, Any] = json.loads(r.stdout.strip().splitlines()[-1])
    if prefix != "gcs":
        res = {prefix + k.removeprefix("gcs"): v for k, v in res.items()}
    return res


# --------------------------------------------------------------------------- MAVProxy


def mavproxy_params(runs: int = 3) -> dict[str, float]:
    """Real MAVProxy (headless, default modules): connect → all parameters, s (median and
    max over ``runs``), on MAVProxy's clock, from its tlog."""
    import importlib.util

    if importlib.util.find_spec("MAVProxy") is None:
        raise RuntimeError("MAVProxy is not installed (pip install mavproxy)")
    from pymavlink import mavutil

    from controller.config.gcs import MavlinkConfig
    from controller.gcs.bridge import MavlinkBridge
    from hil_sim.harness import Harness

    took: list[float] = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="rov-bench-mavproxy-") as d:
            tmp = Path(d)
            (tmp / "home" / ".mavproxy").mkdir(parents=True)
            port = _free_port()
            tlog = tmp / "mav.tlog"
            proc = subprocess.Popen(
                [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
                 "--daemon", "--non-interactive", f"--state-basedir={tmp}",
                 f"--logfile={tlog}"], cwd=tmp, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, text=True,
                env={**os.environ, "HOME": str(tmp / "home"), "MAVLINK20": "1"},
            )  # fmt: skip
            h = Harness()
            h.truth.depth_m = 2.0
            h.settle(1.0)
            bridge = MavlinkBridge(h.service, MavlinkConfig(
                enabled=True, address=f"udpout:127.0.0.1:{port}"))  # fmt: skip
            bridge.start()
            t0 = time.monotonic()
            done = 0
            try:
                while time.monotonic() - t0 < 20.0:  # step the loop in real time
                    target = int((time.monotonic() - t0) * h.service.rate_hz)
                    if target > done:
                        h.step(min(target - done, 10))
                        done = target
                    time.sleep(0.001)
                    if time.monotonic() - t0 > 8.0:
                        break
            finally:
                proc.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.communicate(timeout=15)
                bridge.close()
                h.close()
            log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
            t_hb = math.nan
            seen: set[int] = set()
            t_all = math.nan
            while (m := log.recv_match()) is not None:
                if m.get_srcSystem() != 1:
                    continue
                if m.get_type() == "HEARTBEAT" and math.isnan(t_hb):
                    t_hb = m._timestamp
                elif m.get_type() == "PARAM_VALUE":
                    seen.add(m.param_index)
                    if len(seen) == m.param_count and math.isnan(t_all):
                        t_all = m._timestamp
            log.close()
            took.append(t_all - t_hb)
    a = np.array(took)
    return {"mavproxy_connect_to_params_s_median": float(np.median(a)),
            "mavproxy_connect_to_params_s_max": float(a.max())}  # fmt: skip


# --------------------------------------------------------------------------- table


def format_gcs_table(res: dict[str, Any], prefix: str = "gcs") -> str:
    """The conditions side by side with the baseline (the keys of ``prefix``)."""
    if f"{prefix}_baseline_lateness_us_p99" not in res:
        return ""
    head = (f"{'condition':<14} {'p50 µs':>8} {'p99 µs':>8} {'max µs':>8} {'missed':>6} "
            f"{'ATT %':>6} {'DISARM ms':>9} {'attack/s':>9}  what")  # fmt: skip
    fifo = int(res.get(f"{prefix}_sched_fifo", 0))
    sched = f"the loop at SCHED_FIFO {fifo}" if fifo else "the loop at SCHED_OTHER"
    lines = [f"\nloop and link under attack (window {res.get(prefix + '_window_s', 0):g} s "
             f"each, bridge in its own process, simulator as a {res.get(prefix + '_mode', '?')}, "
             f"{sched}; "
             "targets: p99 and missed as the baseline, DISARM acked ≤ 1000 ms, ATTITUDE "
             "≥ 80 %)", head, "-" * len(head)]  # fmt: skip
    for cond in CONDITIONS:
        k = f"{prefix}_{cond}_"
        if k + "lateness_us_p99" not in res:
            continue
        if cond.endswith("_thread"):
            lines.append("for comparison, the bridge in a thread of the service's process:")
        lines.append(
            f"{cond:<14} {res[k + 'lateness_us_p50']:>8.0f} {res[k + 'lateness_us_p99']:>8.0f} "
            f"{res[k + 'lateness_us_max']:>8.0f} {res[k + 'missed']:>6.0f} "
            f"{res[k + 'attitude_pct']:>6.0f} {res[k + 'disarm_ack_ms']:>9.0f} "
            f"{res.get(k + 'attack_pkts_per_s', 0.0):>9.0f}  {WHAT[cond]}"
        )
    if prefix == "gcs" and "mavproxy_connect_to_params_s_median" in res:
        lines.append(f"MAVProxy connect → all parameters: median "
                     f"{res['mavproxy_connect_to_params_s_median']:.2f} s, max "
                     f"{res['mavproxy_connect_to_params_s_max']:.2f} s (target ≤ 2 s)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m hil_sim.bench_gcs", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("seconds", nargs="?", type=float, default=8.0)
    p.add_argument("--fifo", type=int, default=0, metavar="PRIO",
                   help="the loop at SCHED_FIFO PRIO ([service] fifo_priority; root)")
    p.add_argument("--no-mavproxy", action="store_true", help="skip the MAVProxy figure")
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--mode", default="thread", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        import logging

        logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
        a = json.loads(args.child)
        print(json.dumps(_child(a["seconds"], args.mode, int(a.get("fifo", 0)))))
        return 0
    res = gcs_figures(args.seconds, args.fifo)
    if not args.no_mavproxy:
        res.update(mavproxy_params())
    print(format_gcs_table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
