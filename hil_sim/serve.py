"""``rov-hil serve``: the simulator alone, in real time, for a service in another process.

It creates a pseudo-terminal (printing the path, and optionally publishing it as a fixed
symlink a service config can name), opens the CAN bus from the command line
(socketcan ``vcan0``, ``udp_multicast`` inside a loopback-only network namespace, …),
and runs the scenario's vehicle until the duration ends or SIGTERM/SIGINT. With
``--truth FILE`` it writes the true state (CSV, host monotonic time) at the end.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
import tty
from pathlib import Path
from types import FrameType
from typing import Any

import can
import numpy as np

from controller.config import load_system_config
from controller.service.realtime import FixedRateScheduler, MonotonicClock, tune_thread
from firmware_iface.errors import LinkError
from hil_sim.plant import Plant
from hil_sim.scenario import load_hil_config, load_scenario
from hil_sim.simulator import HilSimulator

log = logging.getLogger("rov.hil.serve")


def serve(
    scenario_name: str,
    interface: str,
    channel: str,
    *,
    pty_link: Path | None = None,
    duration_s: float | None = None,
    truth_path: Path | None = None,
    bitrate: int | None = None,
    ready: threading.Event | None = None,
    stop: threading.Event | None = None,
    fifo_priority: int = 0,
) -> int:
    """The simulator in real time until ``duration_s`` or ``stop``. ``fifo_priority`` > 0:
    its thread asks for SCHED_FIFO at that priority (it stands for hardware that has its
    own CPUs; below the service's, so it never preempts the loop); refused: one warning."""
    sc = load_scenario(scenario_name)
    system = load_system_config()
    hil = load_hil_config()
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    if pty_link is not None:
        if pty_link.is_symlink() or pty_link.exists():
            pty_link.unlink()
        pty_link.symlink_to(path)
    kwargs: dict[str, Any] = {"bitrate": bitrate} if bitrate else {}
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        os.close(master)
        os.close(slave)
        raise LinkError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc

    def write(data: bytes) -> None:
        with contextlib.suppress(OSError):
            os.write(master, data)

    sim = HilSimulator(system, hil, sc, write, bus)
    # the plant's kernels compiled (or loaded from numba's cache) before the clock starts:
    # a cold compile in the first steps would starve the board's streams for seconds
    Plant(sim.base_params, sim.plant.state).step(0.0, 1e-3, np.zeros(6))
    stop = stop or threading.Event()

    def on_signal(signum: int, _f: FrameType | None) -> None:
        log.info("%s: stopping the simulator", signal.Signals(signum).name)
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
    print(f"rov-hil serve: scenario {sc.name}; board on {path}"
          + (f" (link {pty_link})" if pty_link else "") + f"; drivers on {interface}:{channel}",
          flush=True)  # fmt: skip
    if fifo_priority > 0:
        rep = tune_thread(fifo_priority)
        if rep.refused:
            log.warning("simulator: %s; it runs on without", rep.detail)
    duration = duration_s if duration_s is not None else sc.duration_s
    dt = hil.physics_dt_s * 2
    clock = MonotonicClock()
    sched = FixedRateScheduler(1.0 / dt, clock)
    n_max = int(duration / dt) + 10
    rows = np.full((n_max // 5 + 10, 1 + 6 + 8), np.nan)
    n_rows = 0
    k = 0
    t0 = time.monotonic()
    if ready is not None:
        ready.set()
    try:
        while not stop.is_set() and time.monotonic() - t0 < duration:
            deadline, woke = sched.wait()
            # keep simulated time on the wall clock: a late wake-up runs the steps it missed
            # (the board's clock is the simulator's, and the service maps it to its own)
            behind = woke - t0 - sim.t
            n_steps = min(max(1, round(behind / (dt / 2))), 50)
            for _ in range(n_steps):
                sim.step(dt / 2)
            if k % 5 == 0 and n_rows < rows.shape[0]:
                rows[n_rows, 0] = time.monotonic()
                rows[n_rows, 1:7] = sim.x[:6]
                rows[n_rows, 7:] = sim.drivers.thrust_N
                n_rows += 1
            k += 1
            sched.done(deadline, woke)
    except can.CanOperationError as exc:
        # a point-to-point bus (socketpair) whose other end closed: the service is gone
        log.info("simulator: the bus failed (%s); stopping", exc)
    finally:
        bus.shutdown()
        os.close(master)
        os.close(slave)
        if pty_link is not None and pty_link.is_symlink():
            pty_link.unlink()
    f = sched.stats.snapshot()
    log.info("simulator: %.1f s, %d steps, lateness p99 %.0f µs, %d missed",
             time.monotonic() - t0, f.cycles, f.lateness_us_p99, f.missed_deadlines)  # fmt: skip
    if truth_path is not None:
        header = "t,x,y,z,roll,pitch,yaw," + ",".join(f"thrust_T{i + 1}" for i in range(8))
        np.savetxt(truth_path, rows[:n_rows], delimiter=",", header=header, comments="",
                   fmt="%.9g")  # fmt: skip
    return 0
