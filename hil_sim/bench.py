"""rov-bench: the project's performance figures, as a table or one JSON object.

    rov-bench [--json] [--quick] [--only GROUP,...]

Each timing is the median of many single repetitions (time.perf_counter_ns) after a
warm-up that also pays for numba's JIT compilation; the repetition counts are printed
with the table and stored in the JSON under "repetitions". --quick cuts the counts for a
smoke test (a few seconds); the figures then are rough. Figures are measurements of this
machine, never asserted by tests (docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import json
import math
import os
import platform
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import can
import numpy as np

from controller import version
from controller.allocation import ThrustAllocator
from controller.config import load_system_config
from controller.control.laws import make_control_law
from controller.kinematics import jacobian_transpose_into
from hil_sim.batch.bench import BATCH_GROUP, BATCH_KEY
from hil_sim.harness import IN_PROCESS_BUSES, Harness
from hil_sim.progress import Progress


def controller_step_us_median(n: int = 20000, warmup: int = 2000) -> float:
    """Median µs of one control step: RAFSMC on 6 DOF, τ = Jᵀτ̄, allocation, force→speed."""
    c = load_system_config()
    law = make_control_law(c.controller, c.vehicle)
    alloc = ThrustAllocator.from_config(c.vehicle, c.allocation)
    rng = np.random.default_rng(7)
    etas = rng.normal(scale=[1.0, 1.0, 1.0, 0.1, 0.1, 1.0], size=(256, 6))
    rates = rng.normal(scale=0.1, size=(256, 6))
    eta_d = np.array([0.5, -0.3, 2.0, 0.0, 0.0, 0.7])
    zero = np.zeros(6)
    active = np.ones(6, dtype=bool)
    JT = np.zeros((6, 6))
    tau_body = np.zeros(6)
    dt = 0.0025

    def one(i: int) -> None:
        eta = etas[i & 255]
        tau_bar = law.step(i * dt, dt, eta, rates[i & 255], eta_d, zero, zero, active)
        jacobian_transpose_into(eta, JT)
        np.dot(JT, tau_bar, out=tau_body)
        alloc.allocate(tau_body)
        alloc.forces_to_speeds()

    return _median_us(one, n, warmup)


def _median_us(fn: Callable[[int], None], n: int, warmup: int) -> float:
    for i in range(warmup):
        fn(i)
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        samples[i] = clock() - t0
    return float(np.median(samples) / 1e3)


def _plant(n: int) -> float:
    from hil_sim.plant import plant_step_us_median

    return plant_step_us_median(n)


def _serial(seconds: float) -> dict[str, float]:
    from firmware_iface.bench import serial_decode_mbps

    return {"serial_decode_MBps": serial_decode_mbps(seconds),
            "serial_decode_objects_MBps": serial_decode_mbps(seconds, objects=True)}  # fmt: skip


def _percentiles(samples_ns: np.ndarray) -> tuple[float, float]:
    p50, p99 = np.percentile(samples_ns, [50, 99])
    return float(p50) / 1e3, float(p99) / 1e3


# ---------------------------------------------------------------------- the service cycle


# the harness's CAN buses (IN_PROCESS_BUSES): the socket pair stands for SocketCAN;
# python-can's ``virtual`` deep-copies every frame for every receiver, a test bus's cost,
# kept as the ``*_virtual`` keys (every figure up to 2026-12-15's sixth session was on it)


def _suffix(bus: str) -> str:
    return "" if bus == "socketpair" else f"_{bus}"


def service_cycle_us(n: int, warmup: int, bus: str = "socketpair") -> dict[str, float]:
    """ControlService.cycle() in the lockstep harness, armed in TRACK (µs: p50, p99).

    The harness: a scripted board on a real pty (attitude, accel, position at 100 Hz,
    pressure, heading at 50 Hz), emulated drivers (no sniffer) on a CAN bus (``bus``, one
    of :data:`~hil_sim.harness.IN_PROCESS_BUSES`), the service on a stepped clock at its
    200 Hz. Only the cycle call is timed; the board's writes, the pty hand-over and the
    drivers are not.
    """
    harness = Harness(sniff=False, bus=bus)
    try:
        h = harness
        h.settle(1.0)
        h.arm("track")
        svc = h.service
        dt = svc.dt
        every = max(1, round(svc.rate_hz / 100.0))
        samples = np.empty(n)
        clock = time.perf_counter_ns
        for i in range(warmup + n):
            t = h.clock.t
            before = h.board.written
            if h.cycles % every == 0:
                h._board_frames(t)
                h.k += 1
            h.cycles += 1
            if h.board.written > before:
                h._wait_delivered()
            t0 = clock()
            svc.cycle()
            t1 = clock()
            if i >= warmup:
                samples[i - warmup] = t1 - t0
            h.drivers.step(t, dt)
            h._sniff(t)
            h.clock.t = t + dt
        assert svc.modes.armed, "the service disarmed during the benchmark"
        p50, p99 = _percentiles(samples)
        sfx = _suffix(bus)
        return {f"cycle_us_median{sfx}": p50, f"cycle_us_p99{sfx}": p99}
    finally:
        h.close()


def frame_to_can_us(n: int, warmup: int, bus: str = "socketpair") -> dict[str, float]:
    """Board frame written on the pty → THR_CMD_B on the CAN bus, within one cycle.

    Per repetition: the board's attitude + accel frames, encoded beforehand (the board's
    firmware has them ready when its UART sends them), are written on the pty's master
    end in one write (t0, ``time.time()``; until 2026-12-15's fifth session t0 was taken
    before the emulated board encoded them, ≈ 35 µs of Python here). The test waits with
    ``select`` until the service's end is readable and calls ``ControlService.cycle()``;
    t1 is the bus's own timestamp of THR_CMD_B: on the socket pair (the default) the
    kernel's, when the datagram was queued (``SO_TIMESTAMPNS`` at the drivers' end, as
    SocketCAN stamps a frame); on ``virtual`` python-can's ``time.time()`` in its send
    (a sniffer bus reads it). What the cycle does after its commands are out (the drivers'
    statuses since the sixth session) is not in t1 − t0, nor is waiting for the next cycle
    of the periodic loop (up to one period): it is the software path frame → estimate →
    control → CAN frame out.
    """
    import select

    from firmware_iface.board_protocol import Accel, Attitude
    from firmware_iface.thruster_protocol import CMD_B_ID

    h = Harness(sniff=bus == "virtual", bus=bus)
    try:
        h.settle(1.0)
        h.arm("track")
        svc = h.service
        dt = svc.dt
        samples = np.empty(n)
        wall = time.time
        slave = h.board.slave
        sniffer = h.sniffer
        drivers = h.drivers
        rx = sniffer if sniffer is not None else h.driver_bus
        taken: list[can.Message] = []
        for i in range(warmup + n):
            t = h.clock.t
            h._sniff(t)  # the bus is empty before the frame goes out
            # encoded first, as the board's firmware has them when its UART sends them; the
            # accelerometer varied as the attitude is (a constant one trips the frozen check)
            data = (h.board.frame(Attitude(0.001 * (i % 7), 0.0), t)
                    + h.board.frame(Accel(1e-4 * (i % 5), 0.0, -9.80665), t))  # fmt: skip
            t0 = wall()
            h.board.write(data)
            select.select([slave], [], [], 0.5)
            svc.cycle()
            taken.clear()
            while True:
                m = rx.recv(timeout=0.5)
                if m is None:
                    raise RuntimeError("no THR_CMD_B after the cycle")
                taken.append(m)
                if m.arbitration_id == CMD_B_ID:
                    break
            if i >= warmup:
                samples[i - warmup] = (m.timestamp - t0) * 1e9  # ns, as _percentiles takes
            if sniffer is None:  # the drivers' own bus: hand them what was read off it
                for m in taken:
                    drivers.take(m, t)
            if i % 2 == 0:  # pressure and heading at 50 Hz keep every stream fresh
                h.truth.send["attitude"] = h.truth.send["accel"] = False
                h._board_frames(t)
                h.truth.send["attitude"] = h.truth.send["accel"] = True
                h.k += 1
            drivers.step(t, dt)
            h.clock.t = t + dt
        assert svc.modes.armed, "the service disarmed during the benchmark"
        if not (samples > 0.0).all():
            raise RuntimeError("a THR_CMD_B stamped before its board frame was written")
        p50, p99 = _percentiles(samples)
        sfx = _suffix(bus)
        return {f"frame_to_can_us_median{sfx}": p50, f"frame_to_can_us_p99{sfx}": p99}
    finally:
        h.close()


def _on_buses(fn: Callable[[str], dict[str, float]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for bus in IN_PROCESS_BUSES:
        out.update(fn(bus))
    return out


# ---------------------------------------------------------------------- lockstep HIL


def lockstep_factor(duration_s: float) -> dict[str, float]:
    """Simulated s per wall s: HilRun(lockstep=True), default scenario, no CAN log.

    Timed after the run's service has loaded its kernels (``warm_up``), as every other
    group is timed after its warm-up: the first run in a process pays that load once
    (≈ 0.08 s here from numba's cache, 1 ms after), the campaigns' and the tests' later runs
    do not. It is reported on its own, ``lockstep_start_s``; until 2026-12-25's third
    session it was inside the factor (≈ 6 % of a 30-s run when the group ran alone).
    """
    import tempfile

    from hil_sim.demo import HilRun
    from hil_sim.scenario import load_scenario

    sc = load_scenario("default")
    with tempfile.TemporaryDirectory(prefix="rov-bench-") as d:
        r = HilRun(sc, Path(d), lockstep=True, duration_s=duration_s, progress=False,
                   can_log=False)  # fmt: skip
        t0 = time.perf_counter()
        r.service.warm_up()  # (run() calls it again: 1 ms once loaded, inside the factor)
        start = time.perf_counter() - t0
        t0 = time.perf_counter()
        r.run()
        wall = time.perf_counter() - t0
    if not r.service.modes.armed:
        raise RuntimeError("lockstep run never armed")
    return {"lockstep_realtime_factor": duration_s / wall, "lockstep_start_s": start}


# ---------------------------------------------------------------------- real-time loop

NETNS_SETUP = ("ip link set lo up && ip link set lo multicast on && "
               "ip route add 224.0.0.0/4 dev lo && ")  # fmt: skip
MCAST_GROUP = "239.74.163.7"


#: what a real-time child may take before its first figure (s): on a cold numba cache (the
#: first run after a change of the sources, a fresh clone) its warm-up compiles for ≈ 90 s
#: here, and the quick bench's run timed out at 69 s
CHILD_START_S = 300.0


def realtime_loop(rates: tuple[int, ...], seconds: float,
                  transport: str = "socketpair") -> dict[str, Any]:  # fmt: skip
    """The real-time loop at each rate, the simulator (``rov-hil serve``) in its own process.

    ``transport`` "socketpair" (the default): the CAN bus is a socket pair made here, one end
    for each process (:mod:`firmware_iface.pair_bus`: one system call per frame and no frame
    handed back to its sender, as SocketCAN; no root needed). "udp_multicast": python-can's
    ``udp_multicast`` in a loopback-only network namespace (root and ``unshare``; without
    them the simulator is a thread of the service's process on ``virtual``, sharing its
    GIL); it hands every frame back to its sender, which the service reads and drops (three
    a cycle).
    """
    args = json.dumps({"rates": list(rates), "seconds": seconds})
    child = f"{shlex.quote(sys.executable)} -m hil_sim.bench --rt-child {shlex.quote(args)}"
    if transport == "socketpair":
        cmd = [*shlex.split(child), "--rt-mode", "pair"]
    elif transport == "udp_multicast":
        if shutil.which("unshare") and shutil.which("ip") and os.geteuid() == 0:
            cmd = ["unshare", "-n", "sh", "-c", NETNS_SETUP + child + " --rt-mode process"]
        else:  # no network namespace: the simulator as a thread on virtual (shares the GIL)
            cmd = [*shlex.split(child), "--rt-mode", "thread"]
    else:
        raise ValueError(f"unknown transport {transport!r}")
    r = subprocess.run(cmd, capture_output=True, text=True,
                       timeout=CHILD_START_S + 3 * seconds * len(rates))  # fmt: skip
    if r.returncode != 0:
        raise RuntimeError(f"real-time child failed: {r.stderr[-2000:]}")
    res: dict[str, Any] = json.loads(r.stdout.strip().splitlines()[-1])
    return res


def realtime_udp(seconds: float) -> dict[str, Any]:
    """The 200 Hz run on ``udp_multicast`` (the bus of the earlier rows): keys ``_udp``."""
    res = realtime_loop((UDP_RATE,), seconds, "udp_multicast")
    out: dict[str, Any] = {f"{k}_udp": v for k, v in res.items() if k.startswith("loop_")}
    out["realtime_udp_simulator"] = res["mode"]
    return out


def start_simulator(mode: str, link: Path,
                     duration_s: float) -> tuple[str, str, Callable[[], None]]:  # fmt: skip
    """``rov-hil serve`` (default scenario, its vehicle at the surface) for one run: in its
    own process on a socket pair ("pair") or on udp_multicast ("process"), or as a thread
    on ``virtual`` ("thread"). Returns the service's (interface, channel) and a stop."""
    import threading

    if mode in ("pair", "process"):
        fds: tuple[int, ...] = ()
        if mode == "pair":
            from firmware_iface.pair_bus import socket_pair

            ends = socket_pair()
            fds = (ends[0].fileno(),)
            iface, channel, sim_can = "socketpair", str(ends[1].detach()), f"socketpair:{fds[0]}"
        else:
            iface, channel = "udp_multicast", MCAST_GROUP
            sim_can = f"{iface}:{channel}"
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "hil_sim.cli", "serve", "--scenario", "default",
                 "--can", sim_can, "--pty-link", str(link), "--duration", str(duration_s)],
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, pass_fds=fds,
            )  # fmt: skip
        except OSError:
            if mode == "pair":
                ends[0].close()
                os.close(int(channel))
            raise
        if mode == "pair":
            ends[0].close()  # the simulator holds its end now

        def stop() -> None:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(10.0)
            if proc.stdout is not None:
                proc.stdout.close()

        assert proc.stdout is not None
        if not proc.stdout.readline():  # "rov-hil serve: ... board on /dev/pts/N ..."
            stop()
            if mode == "pair":
                os.close(int(channel))
            raise RuntimeError(f"the simulator (rov-hil serve) exited at start: {proc.returncode}")
        return iface, channel, stop
    from hil_sim.serve import serve

    sim_stop = threading.Event()
    iface, channel = "virtual", f"bench-rt-{os.getpid()}-{link.name}"
    ready = threading.Event()
    threading.Thread(target=serve, args=("default", iface, channel),
                     kwargs={"pty_link": link, "duration_s": duration_s, "ready": ready,
                             "stop": sim_stop}, daemon=True).start()  # fmt: skip
    ready.wait(30.0)
    return iface, channel, sim_stop.set


def _rt_child(rates: list[int], seconds: float, mode: str) -> dict[str, Any]:
    """In the child: for each rate a new simulator (the vehicle at the surface: the run
    dives to the scenario's waypoints), then the service at that rate."""
    import dataclasses
    import resource
    import tempfile

    from controller.service.loop import ControlService
    from controller.service.realtime import MonotonicClock, tune_process
    from controller.supervision.modes import VehicleMode
    from firmware_iface.can_link import CanLink
    from firmware_iface.serial_link import SerialLink
    from hil_sim.demo import make_reference, service_config
    from hil_sim.scenario import load_scenario

    sc = load_scenario("default")
    base = service_config(load_system_config(), sc)
    tmp = Path(tempfile.mkdtemp(prefix="rov-bench-rt-"))
    out: dict[str, Any] = {"mode": {"pair": "process, socketpair", "process":
                               "process, udp_multicast"}.get(mode, mode)}  # fmt: skip
    for rate in rates:
        link = tmp / f"board-{rate}"
        # the run: up to seconds + 12 s (_rt_one) after the service's warm-up (stopped
        # when the run ends)
        iface, channel, stop = start_simulator(mode, link, CHILD_START_S + seconds + 20.0)
        try:
            cfg = dataclasses.replace(
                base,
                service=dataclasses.replace(base.service, rate_hz=float(rate)),
                can=dataclasses.replace(base.can, interface=iface, channel=channel),
            )
            out.update(_rt_one(cfg, str(link), rate, seconds, sc, VehicleMode.TRACK,
                               make_reference, MonotonicClock, tune_process, ControlService,
                               CanLink, SerialLink))  # fmt: skip
        finally:
            stop()
    out["peak_rss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def _rt_one(cfg: Any, pty: str, rate: int, seconds: float, sc: Any, mode: Any,
            make_reference: Any, clock_cls: Any, tune_process: Any, service_cls: Any,
            can_cls: Any, serial_cls: Any) -> dict[str, Any]:  # fmt: skip
    """One service at ``rate``: armed in TRACK, then ``seconds`` of figures (armed only)."""
    import threading

    import can

    serial = serial_cls(pty, cfg.serial.baudrate)
    bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel)
    link = can_cls(bus=bus, send_timeout_s=cfg.can.send_timeout_s)
    clock = clock_cls()
    svc = service_cls(cfg, serial, link, clock)
    cap = int(seconds * rate) + 10
    lateness = np.empty(cap)
    cycle_us = np.empty(cap)
    deadlines = np.empty(cap)  # each cycle's deadline (s, the monotonic clock)
    missed = np.empty(cap)  # the loop's missed deadlines, as the cycle started
    starts = np.empty(cap)  # each cycle's start (s)
    ends = np.empty(cap)  # each cycle's end, as the hook runs (s)
    cpus = np.empty((cap, 2), dtype=np.int64)  # its CPU at start (where it woke) and end
    getcpu = _sched_getcpu()
    woke_on = [-1]  # the CPU the current cycle started on (-1: unknown)
    service_cycle = svc.cycle

    def cycle(lateness_us: float = 0.0) -> Any:  # the CPU first, then the service's cycle
        woke_on[0] = getcpu()
        return service_cycle(lateness_us)

    svc.cycle = cycle
    mono = time.monotonic
    state: dict[str, int] = {"n": 0, "missed0": 0}
    stop = threading.Event()

    cycling = threading.Event()  # the loop runs: its warm-up is over

    def hook(t: float) -> None:
        if not svc.modes.armed:
            cycling.set()
            return
        n = state["n"]
        if n == 0:
            state["missed0"] = svc.stats.missed_deadlines
        if n < cap:
            lateness[n] = svc.last_lateness_us
            end = mono()
            cycle_us[n] = (end - t) * 1e6  # t: the cycle's start on the same clock
            deadlines[n] = svc.last_deadline_s
            missed[n] = svc.stats.missed_deadlines
            starts[n] = t
            ends[n] = end
            cpus[n, 0] = woke_on[0]
            cpus[n, 1] = getcpu()
            state["n"] = n + 1
        else:
            stop.set()

    svc.cycle_hooks.append(hook)

    arm_error: list[BaseException] = []

    def arm() -> None:
        try:
            # no command is served before the first cycle: the warm-up (≈ 90 s on a cold
            # numba cache) would time the request out
            if not cycling.wait(CHILD_START_S):
                raise TimeoutError(f"no cycle within {CHILD_START_S:g} s")
            time.sleep(0.6)  # surface capture (0.5 s window) and drivers answering
            for _ in range(60):
                res = svc.request_arm(mode).result(timeout=2.0)
                if res.accepted:
                    ref = make_reference(sc.mission, clock.now())
                    if ref is not None:
                        svc.set_reference(ref).result(timeout=2.0)
                    return
                time.sleep(0.1)
        except Exception as exc:  # the run's figures would be of a vehicle not tracking
            arm_error.append(exc)
        stop.set()

    threading.Thread(target=arm, daemon=True).start()
    tune_process(cpu_latency_us=cfg.service.cpu_latency_us)  # as the service's own start
    try:
        svc.run(stop, duration_s=seconds + 12.0)
    finally:
        link.shutdown()
        serial.close()
    if arm_error:
        raise RuntimeError(f"{rate} Hz: arming or the reference failed: {arm_error[0]!r}")
    n = int(state["n"])
    if n < cap // 2:
        raise RuntimeError(f"{rate} Hz: armed for only {n} cycles")
    lat = lateness[:n]
    sfx = f"{rate}hz"
    return {
        f"loop_lateness_us_p50_{sfx}": float(np.percentile(lat, 50)),
        f"loop_lateness_us_p99_{sfx}": float(np.percentile(lat, 99)),
        f"loop_lateness_us_max_{sfx}": float(lat.max()),
        f"loop_missed_cycles_{sfx}": float(svc.stats.missed_deadlines - state["missed0"]),
        f"loop_cycle_us_p50_{sfx}": float(np.percentile(cycle_us[:n], 50)),
        f"loop_cycle_us_p99_{sfx}": float(np.percentile(cycle_us[:n], 99)),
        f"loop_cycles_{sfx}": float(n),
        f"missed_at_{sfx}": missed_deadline_times(deadlines[:n], starts[:n], ends[:n],
                                                  missed[:n], 1.0 / rate, cpus[:n]),
    }


def _sched_getcpu() -> Callable[[], int]:
    """The CPU the calling thread runs on (glibc's ``sched_getcpu``; -1 where there is none)."""
    import ctypes

    try:
        f = ctypes.CDLL(None, use_errno=True).sched_getcpu
    except (OSError, AttributeError):
        return lambda: -1
    f.restype = ctypes.c_int
    f.argtypes = []
    return f


#: a skipped deadline: (its time; the cycle before it: its deadline, start and end, all s on
#: the loop's clock; the CPU that cycle woke on, the one it ended on, and the one the cycle
#: before that ended on, where the loop went to sleep)
Missed = tuple[float, float, float, float, int, int, int]


def missed_deadline_times(deadlines: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                          missed: np.ndarray, period_s: float,
                          cpus: np.ndarray) -> list[Missed]:  # fmt: skip
    """The deadlines the loop skipped, from each cycle's deadline, start and end (s, the
    cycles' clock), the scheduler's missed count as it started and its CPUs (``(n, 2)``:
    woke on, ended on): between cycles ``i - 1`` and ``i`` the count grew by ``m``, so the
    deadlines ``d + period``, …, ``d + m·period`` after cycle ``i - 1``'s own ``d`` were
    skipped (:meth:`FixedRateScheduler.done
    <controller.service.realtime.FixedRateScheduler.done>`), each with cycle ``i - 1``'s
    figures and the CPU cycle ``i - 2`` ended on. Misses after the last cycle recorded are
    not in the list."""
    out: list[Missed] = []
    for i in np.flatnonzero(np.diff(missed) > 0) + 1:
        k = i - 1
        row = (float(deadlines[k]), float(starts[k]), float(ends[k]), int(cpus[k, 0]),
               int(cpus[k, 1]), int(cpus[k - 1, 1]) if k > 0 else -1)  # fmt: skip
        out.extend((row[0] + j * period_s, *row)
                   for j in range(1, int(missed[i] - missed[k]) + 1))  # fmt: skip
    return out


#: a loop woken this soon after a stop of the CPU it slept on ends was woken by that CPU
#: coming back (s)
WOKEN_BY_RESUME_S = 0.001


def _stop_ends_near(index: dict[int, tuple[list[float], list[float]]], cpu: int,
                    t: float) -> bool:  # fmt: skip
    """The last stop of ``cpu``'s probe begun before ``t`` (s) ended within
    :data:`WOKEN_BY_RESUME_S` of ``t``."""
    if cpu not in index:
        return False
    begins, finishes = index[cpu]
    k = bisect.bisect_left(begins, t) - 1
    return k >= 0 and t - WOKEN_BY_RESUME_S <= finishes[k] <= t + WOKEN_BY_RESUME_S


def _lost(index: dict[int, tuple[list[float], list[float]]], cpu: int, a: float,
          b: float) -> float:  # fmt: skip
    """The time (s) the probe of ``cpu`` was not run within ``(a, b)`` (NaN: no probe)."""
    if cpu not in index:
        return math.nan
    begins, finishes = index[cpu]
    lost = 0.0
    k = bisect.bisect_left(begins, b) - 1  # the last stop begun before b, and back
    while k >= 0 and finishes[k] > a:
        lost += min(finishes[k], b) - max(begins[k], a)
        k -= 1
    return lost


def missed_in_stops(missed_at: Sequence[Sequence[float]],
                    stops: Mapping[int, Sequence[Sequence[float]]]) -> int:
    """How many of the skipped deadlines ``missed_at`` (from :func:`missed_deadline_times`)
    the machine took: without the time the stall probe (:data:`_STALL_PROBE`) of the loop's
    CPU was not run between the cycle's own deadline and its end, that cycle would have
    ended by the skipped deadline. ``stops``: per CPU, the probe's stops ``(start, end)``
    (s, the same clock; sorted, never overlapping), from the end of a 1-ms sleep that took
    over 2 ms to its wake-up.

    Which CPU: from the deadline to the cycle's start the loop waited to be woken, on the
    CPU it woke on; or, when that differs from the CPU it went to sleep on (where the cycle
    before ended) and a stop of that CPU ended within :data:`WOKEN_BY_RESUME_S` of the
    wake-up, on that one: its timer was there, it fired as the CPU came back, and the
    probe's own timer, above the loop, took that CPU first and put the loop on the other
    (seen: a wake-up 0.02 ms after the other CPU's 8.5-ms stop ended). During the cycle
    the loop ran on the CPU it woke on, or on the one it ended on if it moved (a probe above
    it takes its CPU for a moment and the loop is put on the other): then on the one whose
    stop ended within :data:`WOKEN_BY_RESUME_S` of the cycle's end (seen: a cycle that
    woke on time on CPU 1 ended 8.7 ms later on CPU 0), else only what both lost counts.
    The rest count against the loop: skipped while its CPU's probe ran, or on a CPU with no
    probe, or with its CPU unknown (-1)."""
    index: dict[int, tuple[list[float], list[float]]] = {}
    for cpu, gaps in stops.items():
        spans = sorted((float(a), float(b)) for a, b in gaps)
        index[int(cpu)] = ([a for a, _ in spans], [b for _, b in spans])
    n = 0
    for skipped, d, start, end, woke_on, ended_on, slept_on in missed_at:
        c0, c1, c_sleep = int(woke_on), int(ended_on), int(slept_on)
        running = _lost(index, c0, start, end)
        if c1 != c0:  # moved: held where a stop ended as the cycle did, else both lost it
            held = [c for c in (c1, c0) if _stop_ends_near(index, c, end)]
            other = _lost(index, c1, start, end)
            running = (_lost(index, held[0], start, end) if held
                       else math.nan if math.isnan(other) else min(running, other))
        waited_on = c_sleep if c_sleep != c0 and _stop_ends_near(index, c_sleep, start) else c0
        lost = _lost(index, waited_on, d, start) + running  # NaN (no probe, -1): not counted
        n += end - lost <= skipped
    return n


#: the machine-stall probe: a process that only sleeps 1 ms at a time (SCHED_FIFO when
#: permitted: unpinned below the loop's priority, so that it never delays the loop it is
#: beside, or pinned to CPU ``CPU`` above it, :func:`_probed`) and,
#: on SIGUSR1, reports its wake-up gaps over 2 ms (how many, the time lost in them, and for
#: each the time it was due to wake and was not run, from the end of its 1-ms sleep to its
#: wake-up, on CLOCK_MONOTONIC, the loop's clock), those over 20 ms, the longest, and
#: whether it got its priority. Above the burners, a gap it sees is the machine not running
#: it: no policy inside the guest can prevent it (a virtual machine's host taking its vCPUs).
_STALL_PROBE = """
import ctypes, json, os, signal, time
pin = int(os.environ.get("CPU", "-1"))
try:
    if pin >= 0:
        os.sched_setaffinity(0, {pin})
    pinned = pin >= 0
except (OSError, ValueError):
    pinned = False
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(os.environ["PRIO"])))
    fifo = True
except (OSError, AttributeError, KeyError, ValueError):
    fifo = False
try:
    getcpu = ctypes.CDLL(None).sched_getcpu
except (OSError, AttributeError):
    getcpu = lambda: -1
done = []
signal.signal(signal.SIGUSR1, lambda *_: done.append(1))
last = time.monotonic(); worst = 0.0; n = 0; n2 = 0; lost = 0.0; gaps = {}; kept = 0
while not done:
    time.sleep(0.001)
    now = time.monotonic(); gap = now - last
    worst = max(worst, gap); n += gap > 0.02
    if gap > 0.002:  # a 1-ms sleep that took over 2 ms: the machine stopped the sleeper
        n2 += 1; lost += gap - 0.001
        if kept < 100000:  # the time it was due and not run, by the CPU it woke on
            gaps.setdefault(getcpu(), []).append((last + 0.001, now)); kept += 1
    last = now
print(json.dumps({"worst_ms": worst * 1e3, "stalls": n, "gaps_2ms": n2, "lost_ms": lost * 1e3,
                  "fifo": fifo, "pinned": pinned, "stops": gaps}))
"""


def steal_ms() -> float:
    """The time (ms) the hypervisor has run something else on this machine's CPUs since
    boot (``steal`` of /proc/stat; NaN where there is none to read)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return float(fields[8]) * 1e3 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan


def _probed(run: Callable[[], dict[str, Any]],
            pinned: bool = False) -> tuple[dict[str, Any], dict[str, Any], float]:  # fmt: skip
    """``run()`` beside the stall probe: (its result, the probes' figures, the steal time over
    it in ms). One probe on any CPU at SCHED_FIFO 10 below the loop's priority, when
    permitted; ``pinned``: one on each CPU this process may use, 10 above the loop's (a
    probe below the loop and pinned would stop for the loop's own work, its heartbeat spin
    included; above it, it takes a few µs of the loop's CPU at each wake-up, 1 kHz). The
    figures: the longest gap of any probe, the counts and lost time summed over them, and
    ``stops`` by the CPU each probe woke on after it (for :func:`missed_in_stops`);
    ``trusted`` when every probe reported with SCHED_FIFO (and its pin) on the side of the
    loop's priority it was meant to be; empty if no probe reported."""
    steal0 = steal_ms()
    loop_prio = load_system_config().service.fifo_priority
    if pinned:
        prio, cpus = loop_prio + 10, sorted(os.sched_getaffinity(0))
        ordered = loop_prio + 10 <= 99
    else:  # a loop at SCHED_OTHER (priority 0) has no "below" at FIFO
        prio, cpus = loop_prio - 10, [-1]
        ordered = prio >= 1
    prio = min(99, max(1, prio))
    probes: list[subprocess.Popen[str]] = []
    reports: list[dict[str, Any]] = []
    try:
        for cpu in cpus:
            probes.append(subprocess.Popen(
                [sys.executable, "-c", _STALL_PROBE],
                env={**os.environ, "PRIO": str(prio), "CPU": str(cpu)},
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                text=True))  # fmt: skip
        res = run()
        for probe in probes:
            probe.send_signal(signal.SIGUSR1)  # the run is over: report
        for probe in probes:
            got, _ = probe.communicate(timeout=30.0)
            if got.strip():
                reports.append(json.loads(got))
    finally:
        for probe in probes:
            if probe.poll() is None:
                probe.kill()
        for probe in probes:
            with contextlib.suppress(subprocess.TimeoutExpired):
                probe.wait(10.0)
    stall: dict[str, Any] = {}
    if reports:
        stops: dict[int, list[Any]] = {}
        for r in reports:
            for cpu, spans in r["stops"].items():
                stops.setdefault(int(cpu), []).extend(spans)
        stall = {"worst_ms": max(r["worst_ms"] for r in reports),
                 "stalls": sum(r["stalls"] for r in reports),
                 "gaps_2ms": sum(r["gaps_2ms"] for r in reports),
                 "lost_ms": sum(r["lost_ms"] for r in reports),
                 "fifo": len(reports) == len(probes) and all(r["fifo"] for r in reports),
                 "stops": stops}  # fmt: skip
        stall["trusted"] = stall["fifo"] and ordered and all(
            r["pinned"] == pinned for r in reports)
    return res, stall, steal_ms() - steal0


def _attribute_misses(res: dict[str, Any], stall: dict[str, Any]) -> None:
    """Replace each rate's ``missed_at_<rate>hz`` (the skipped deadlines) in ``res`` with
    ``loop_missed_in_stops_<rate>hz``: how many of them the machine took, by the stall
    probes (:func:`missed_in_stops`). NaN when no probe reported, or when the probes could
    not be trusted (:func:`_probed`: at SCHED_OTHER a probe stops for any other work)."""
    stops = stall.get("stops") if stall.get("trusted") else None
    for key in [k for k in res if k.startswith("missed_at_")]:
        at = res.pop(key)
        n = float(missed_in_stops(at, stops)) if stops is not None else math.nan
        res[f"loop_missed_in_stops_{key.removeprefix('missed_at_')}"] = n


def realtime(seconds: float) -> dict[str, Any]:
    """The real-time loop at each of :data:`RATES`, the stall probe beside it: the gaps a
    bare 1-ms sleeper saw over 2 ms, and the time it lost in them, tell the deadlines the
    machine took from the ones the loop missed (keys ``machine_*_realtime``)."""
    res, stall, steal = _probed(lambda: realtime_loop(RATES, seconds))
    _attribute_misses(res, stall)
    res["machine_stall_probe_trusted_realtime"] = bool(stall.get("trusted", False))
    res["machine_gaps_2ms_realtime"] = float(stall.get("gaps_2ms", math.nan))
    res["machine_lost_ms_realtime"] = float(stall.get("lost_ms", math.nan))
    res["machine_stall_ms_max_realtime"] = float(stall.get("worst_ms", math.nan))
    res["host_steal_ms_realtime"] = steal
    return res


#: a CPU burner at the user's priority: SCHED_OTHER (the parent's nice), whatever policy its
#: parent runs at (a bench started under SCHED_FIFO would hand it on: two FIFO burners on a
#: 2-core machine starve every other process of the same priority, the bench's too)
_BURNER = ("import os\n"
           "os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))\n"
           "while True: pass\n")  # fmt: skip


def realtime_loaded(seconds: float, burners: int = 2) -> dict[str, Any]:
    """The 200 Hz real-time run again, beside ``burners`` CPU-bound processes at the user's
    priority (started here, ended by their PIDs afterwards): keys with ``_loaded``. Beside
    them, the stall probes (:data:`_STALL_PROBE`, one pinned to each CPU, above the loop)
    and the hypervisor's steal time over the run tell a loop that fell behind from a
    machine that stopped: ``loop_missed_in_stops_200hz_loaded`` of the skipped deadlines
    the machine took (:func:`missed_in_stops`)."""
    procs = [subprocess.Popen([sys.executable, "-c", _BURNER],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for _ in range(burners)]  # fmt: skip
    try:
        time.sleep(0.5)  # let them take their share before the run starts
        res, stall, steal = _probed(lambda: realtime_loop((LOADED_RATE,), seconds), pinned=True)
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(10.0)
    _attribute_misses(res, stall)
    out: dict[str, Any] = {f"{k}_loaded": v for k, v in res.items() if k.startswith("loop_")}
    out["loaded_burners"] = float(burners)
    out["machine_stall_ms_max_loaded"] = float(stall.get("worst_ms", math.nan))
    out["machine_stalls_loaded"] = float(stall.get("stalls", math.nan))
    out["machine_stall_probe_fifo_loaded"] = bool(stall.get("fifo", False))
    out["machine_stall_probe_trusted_loaded"] = bool(stall.get("trusted", False))
    out["host_steal_ms_loaded"] = steal
    return out


RATES = (200, 500, 1000)
#: the rate of the run on udp_multicast
UDP_RATE = 200
#: the rate of the loaded run (two CPU burners beside it)
LOADED_RATE = 200

#: (key, what, unit, target text) of the table, in order
KEYS: list[tuple[str, str, str, str]] = [
    ("plant_step_us_median", "one RK4 step of the 6-DOF plant", "µs", "≤ 15"),
    ("controller_step_us_median", "RAFSMC 6 DOF + Jᵀ + allocation + force→speed", "µs",
     "≤ 100"),
    ("cycle_us_median", "ControlService.cycle(), harness (socket-pair CAN), TRACK", "µs",
     "≤ 60"),
    ("cycle_us_p99", "ControlService.cycle(), harness (socket-pair CAN), TRACK", "µs", "≤ 400"),
    ("cycle_us_median_virtual", "the same on python-can virtual (a deep copy a frame)", "µs",
     "report"),
    ("cycle_us_p99_virtual", "the same on python-can virtual (a deep copy a frame)", "µs",
     "report"),
    ("serial_decode_MBps", "sans-I/O serial decoder, the service's path (arrays)", "MB/s",
     "≥ 20"),
    ("serial_decode_objects_MBps", "the same, a message object per frame (feed)", "MB/s",
     "report"),
    ("frame_to_can_us_median", "pty frame written → THR_CMD_B on the bus, same cycle", "µs",
     "report"),
    ("frame_to_can_us_p99", "pty frame written → THR_CMD_B on the bus, same cycle", "µs",
     "≤ 300"),
    ("frame_to_can_us_median_virtual", "the same on python-can virtual (a sniffer reads)",
     "µs", "report"),
    ("frame_to_can_us_p99_virtual", "the same on python-can virtual (a sniffer reads)", "µs",
     "report"),
    *[item for r in RATES for item in (
        (f"loop_lateness_us_p50_{r}hz", f"real-time loop wake-up lateness, {r} Hz", "µs",
         "report"),
        (f"loop_lateness_us_p99_{r}hz", f"real-time loop wake-up lateness, {r} Hz", "µs",
         "≤ 250"),
        (f"loop_lateness_us_max_{r}hz", f"real-time loop wake-up lateness, {r} Hz", "µs",
         "report"),
        (f"loop_missed_cycles_{r}hz", f"deadlines skipped by overruns, {r} Hz", "", "0"),
        (f"loop_missed_in_stops_{r}hz", f"of those, the machine's (stall probe), {r} Hz", "",
         "report"),
        (f"loop_cycle_us_p50_{r}hz", f"cycle time in the real-time loop, {r} Hz", "µs",
         "report"),
        (f"loop_cycle_us_p99_{r}hz", f"cycle time in the real-time loop, {r} Hz", "µs",
         "report"),
    )],
    *[(f"{k}_loaded", f"{what}, 2 CPU burners beside it", unit, target)
      for k, what, unit, target in (
          (f"loop_lateness_us_p50_{LOADED_RATE}hz", "wake-up lateness", "µs", "report"),
          (f"loop_lateness_us_p99_{LOADED_RATE}hz", "wake-up lateness", "µs", "≤ 500"),
          (f"loop_lateness_us_max_{LOADED_RATE}hz", "wake-up lateness", "µs", "report"),
          (f"loop_missed_cycles_{LOADED_RATE}hz", "deadlines skipped", "", "0"),
          (f"loop_missed_in_stops_{LOADED_RATE}hz", "of those, the machine's (stall probes)", "",
           "report"),
          (f"loop_cycle_us_p50_{LOADED_RATE}hz", "cycle time", "µs", "report"),
          (f"loop_cycle_us_p99_{LOADED_RATE}hz", "cycle time", "µs", "report"),
      )],
    *[(f"{k}_udp", f"{what}, on udp_multicast (echoes its own frames)", unit, "report")
      for k, what, unit in (
          (f"loop_lateness_us_p99_{UDP_RATE}hz", "wake-up lateness", "µs"),
          (f"loop_missed_cycles_{UDP_RATE}hz", "deadlines skipped", ""),
          (f"loop_cycle_us_p50_{UDP_RATE}hz", "cycle time", "µs"),
          (f"loop_cycle_us_p99_{UDP_RATE}hz", "cycle time", "µs"),
      )],
    ("machine_gaps_2ms_realtime", "1-ms sleeps of a bare sleeper that took over 2 ms, "
     "beside the real-time runs (the machine stopped)", "", "report"),
    ("machine_lost_ms_realtime", "the time it lost in them", "ms", "report"),
    ("machine_stall_ms_max_realtime", "its longest wake-up gap", "ms", "report"),
    ("host_steal_ms_realtime", "hypervisor steal time over the real-time runs", "ms",
     "report"),
    ("machine_stall_ms_max_loaded", "longest wake-up gap of bare 1-ms sleepers beside "
     "the loaded run, one pinned to each CPU above the loop (the machine stopped)", "ms",
     "report"),
    ("machine_stalls_loaded", "their wake-up gaps over 20 ms", "", "report"),
    ("host_steal_ms_loaded", "hypervisor steal time over the loaded run", "ms", "report"),
    ("lockstep_realtime_factor", "simulated s / wall s, HIL lockstep, default scenario", "×",
     "≥ 20"),
    ("lockstep_start_s", "the lockstep run's kernels loaded first (once a process)", "s",
     "report"),
    ("mavproxy_connect_to_params_s_median", "MAVProxy: connect → all parameters (median)",
     "s", "≤ 2"),
    ("mavproxy_connect_to_params_s_max", "MAVProxy: connect → all parameters (max)", "s",
     "≤ 2"),
    ("peak_rss_MiB", "the service process's peak RSS (real-time runs)", "MiB", "report"),
]  # fmt: skip

Counts = dict[str, Any]


def _counts(quick: bool) -> Counts:
    """Repetitions per group (each after its warm-up)."""
    if quick:
        return {"plant": 2000, "controller": 2000, "controller_warmup": 500, "cycle": 300,
                "cycle_warmup": 100, "frame": 200, "frame_warmup": 50, "serial_s": 0.2,
                "rt_s": 1.0, "lockstep_s": 4.0, "gcs_s": 2.0, "mavproxy_runs": 1}  # fmt: skip
    return {"plant": 50000, "controller": 50000, "controller_warmup": 5000, "cycle": 6000,
            "cycle_warmup": 400, "frame": 3000, "frame_warmup": 200, "serial_s": 2.0,
            "rt_s": 60.0, "lockstep_s": 30.0, "gcs_s": 10.0, "mavproxy_runs": 5}  # fmt: skip


def _rt_text(c: Counts) -> str:
    cycles = ", ".join(f"{c['rt_s'] * r:.0f}" for r in RATES)
    return f"{c['rt_s']:g} s armed per rate ({cycles} cycles at {RATES} Hz)"


#: (name, function of the counts → {key: value}, repetition text, keys it gives)
GROUPS: list[tuple[str, Callable[[Counts], dict[str, Any]], Callable[[Counts], str],
                   tuple[str, ...]]] = [
    ("plant", lambda c: {"plant_step_us_median": _plant(c["plant"])},
     lambda c: f"{c['plant']} steps", ("plant_step_us_median",)),
    ("controller", lambda c: {"controller_step_us_median": controller_step_us_median(
        c["controller"], c["controller_warmup"])},
     lambda c: f"{c['controller']} steps after {c['controller_warmup']}",
     ("controller_step_us_median",)),
    ("cycle", lambda c: _on_buses(lambda b: service_cycle_us(c["cycle"], c["cycle_warmup"], b)),
     lambda c: f"{c['cycle']} cycles at 200 Hz, armed, after {c['cycle_warmup']}, per bus",
     ("cycle_us_median", "cycle_us_p99", "cycle_us_median_virtual", "cycle_us_p99_virtual")),
    ("serial", lambda c: _serial(c["serial_s"]),
     lambda c: f"{c['serial_s']} s of frames",
     ("serial_decode_MBps", "serial_decode_objects_MBps")),
    ("frame_to_can", lambda c: _on_buses(lambda b: frame_to_can_us(c["frame"],
                                                                    c["frame_warmup"], b)),
     lambda c: f"{c['frame']} frames after {c['frame_warmup']}, per bus",
     ("frame_to_can_us_median", "frame_to_can_us_p99", "frame_to_can_us_median_virtual",
      "frame_to_can_us_p99_virtual")),
    ("realtime", lambda c: realtime(c["rt_s"]), _rt_text,
     (*(k for k, *_ in KEYS if k.startswith("loop_") and not k.endswith(("_loaded", "_udp"))),
      *(k for k, *_ in KEYS if k.endswith("_realtime")), "peak_rss_MiB")),
    ("realtime_udp", lambda c: realtime_udp(c["rt_s"]),
     lambda c: f"{c['rt_s']:g} s armed at {UDP_RATE} Hz on udp_multicast",
     tuple(k for k, *_ in KEYS if k.endswith("_udp"))),
    ("realtime_loaded", lambda c: realtime_loaded(c["rt_s"]),
     lambda c: f"{c['rt_s']:g} s armed at {LOADED_RATE} Hz beside 2 CPU burners",
     tuple(k for k, *_ in KEYS if k.endswith("_loaded"))),
    ("lockstep", lambda c: lockstep_factor(c["lockstep_s"]),
     lambda c: f"{c['lockstep_s']:g} s simulated, one run after its warm-up",
     ("lockstep_realtime_factor", "lockstep_start_s")),
    ("gcs", lambda c: _gcs(c["gcs_s"]),
     lambda c: f"{c['gcs_s']:g} s per condition ({len(_gcs_conditions())} conditions)",
     ("gcs_baseline_lateness_us_p99",)),
    ("gcs_fifo", lambda c: _gcs(c["gcs_s"], 50, "gcsfifo"),
     lambda c: f"{c['gcs_s']:g} s per condition, the loop at SCHED_FIFO 50 if permitted",
     ("gcsfifo_baseline_lateness_us_p99",)),
    ("mavproxy", lambda c: _mavproxy(c["mavproxy_runs"]),
     lambda c: f"{c['mavproxy_runs']} MAVProxy connections",
     ("mavproxy_connect_to_params_s_median", "mavproxy_connect_to_params_s_max")),
]  # fmt: skip


KEYS.append(BATCH_KEY)  # the batch simulator's campaign rate (hil_sim/batch/bench.py)
GROUPS.append(BATCH_GROUP)


def _gcs(seconds: float, fifo: int = 0, prefix: str = "gcs") -> dict[str, Any]:
    from hil_sim.bench_gcs import gcs_figures

    return gcs_figures(seconds, fifo, prefix)


def _gcs_conditions() -> tuple[str, ...]:
    from hil_sim.bench_gcs import CONDITIONS

    return CONDITIONS


def _mavproxy(runs: int) -> dict[str, float]:
    from hil_sim.bench_gcs import mavproxy_params

    return mavproxy_params(runs)


def run(quick: bool, only: set[str] | None = None) -> dict[str, Any]:
    counts = _counts(quick)
    out: dict[str, Any] = {}
    reps: dict[str, str] = {}
    t_start = time.perf_counter()
    todo = [g for g in GROUPS if only is None or g[0] in only]
    prog = Progress("rov-bench", len(todo), "groups", period_s=0.0)
    for i_group, (name, fn, rep, keys) in enumerate(todo):
        prog.update(i_group, f"running {name}")
        try:
            vals = fn(counts)
        except (ImportError, RuntimeError, OSError, subprocess.SubprocessError) as exc:
            for k in keys:
                out[k] = math.nan
            reps[name] = f"unavailable: {exc}"
            continue
        for k, v in vals.items():
            out[k] = round(float(v), 3) if isinstance(v, (int, float)) else v
        reps[name] = rep(counts)
    prog.finish()
    if "mode" in out:
        out["realtime_simulator"] = out.pop("mode")
    out["repetitions"] = reps
    out["machine"] = _machine()
    out["quick"] = quick
    out["bench_wall_s"] = round(time.perf_counter() - t_start, 1)
    return out


def _machine() -> dict[str, Any]:
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f
                          if ln.startswith("model name")), "")  # fmt: skip
    except OSError:
        pass
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": _cpu_count(),
        "cpu_model": model,
        "numpy": np.__version__,
    }


def _cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 0


def format_table(res: dict[str, Any]) -> str:
    lines = [f"{'figure':<28} {'value':>10} {'unit':<5} {'target':<8} what"]
    lines.append("-" * 100)
    for key, what, unit, target in KEYS:
        if key in res:
            lines.append(f"{key:<28} {res[key]:>10.3f} {unit:<5} {target:<8} {what}")
    from hil_sim.bench_gcs import format_gcs_table

    for prefix in ("gcs", "gcsfifo"):
        gcs = format_gcs_table(res, prefix)
        if gcs:
            lines.append(gcs)
    lines.append("\nrepetitions (each after a warm-up):")
    lines += [f"  {k}: {v}" for k, v in res["repetitions"].items()]
    if "realtime_simulator" in res:
        lines.append(f"real-time loop: simulator in its own {res['realtime_simulator']}")
    m = res["machine"]
    lines.append(f"machine: {m['cpu_model']}, {m['cpu_count']} CPUs, {m['platform']}, "
                 f"Python {m['python']}, numpy {m['numpy']}; {res['bench_wall_s']} s")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rov-bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--quick", action="store_true", help="few repetitions (smoke test)")
    parser.add_argument("--only", help="comma-separated groups: " + ", ".join(g[0] for g in GROUPS))
    parser.add_argument("--rt-child", help=argparse.SUPPRESS)
    parser.add_argument("--rt-mode", default="thread", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rt_child:
        a = json.loads(args.rt_child)
        print(json.dumps(_rt_child(a["rates"], a["seconds"], args.rt_mode)))
        return 0
    only = set(args.only.split(",")) if args.only else None
    unknown = sorted((only or set()) - {g[0] for g in GROUPS})
    if unknown:
        print(f"rov-bench: unknown group(s) {', '.join(unknown)} (groups: "
              f"{', '.join(g[0] for g in GROUPS)})", file=sys.stderr)  # fmt: skip
        return 2
    res = run(args.quick, only)
    if args.json:
        print(json.dumps(res, allow_nan=True))
    else:
        print(format_table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
