"""Trace the loop's waits and cycles in a real-time, in-process demo run.

    ../shared/tools/busy -- python docs/profiles/late_wakeups_trace.py [seconds]

Wraps ``FixedRateScheduler.wait`` (the control-loop thread's only),
``ControlService._wait_heartbeat_deadline``, ``_heartbeat`` and ``cycle`` with
``time.monotonic`` stamps, runs ``HilRun`` (default scenario, real time, no MAVLink) and
prints, for each cycle that woke more than 1 ms late, the six events before it: what the
loop was doing when it was held off. Used in docs/benchmarks.md (2026-12-24).
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from controller.service import loop as service_loop
from controller.service import realtime
from hil_sim.demo import HilRun
from hil_sim.scenario import load_scenario

events: list[tuple[str, float, float, float]] = []  # (kind, start, end, value)
mono = time.monotonic
_hb_wait = service_loop.ControlService._wait_heartbeat_deadline
_hb = service_loop.ControlService._heartbeat
_wait = realtime.FixedRateScheduler.wait
_cycle = service_loop.ControlService.cycle


def hb_wait(self: Any) -> None:
    t0 = mono()
    _hb_wait(self)
    events.append(("hbwait", t0, mono(), self._next_heartbeat))


def hb(self: Any, now: float) -> None:
    t0 = mono()
    _hb(self, now)
    events.append(("hb", t0, mono(), now))


def wait(self: Any) -> tuple[float, float]:
    if threading.current_thread().name != "control-loop":
        return _wait(self)
    t0 = mono()
    d, w = _wait(self)
    events.append(("wait", t0, mono(), d))
    return d, w


def cycle(self: Any, lateness_us: float = 0.0) -> Any:
    t0 = mono()
    r = _cycle(self, lateness_us)
    events.append(("cycle", t0, mono(), lateness_us))
    return r


def main(seconds: float) -> None:
    service_loop.ControlService._wait_heartbeat_deadline = hb_wait  # type: ignore[method-assign]
    service_loop.ControlService._heartbeat = hb  # type: ignore[method-assign]
    realtime.FixedRateScheduler.wait = wait  # type: ignore[method-assign]
    service_loop.ControlService.cycle = cycle  # type: ignore[method-assign]
    out = Path(tempfile.mkdtemp(prefix="late-wakeups-")) / "run"
    run = HilRun(load_scenario("default"), out, lockstep=False, duration_s=seconds,
                 progress=False, mavlink=False)  # fmt: skip
    run.run()
    late = [(i, e) for i, e in enumerate(events) if e[0] == "cycle" and e[3] > 1000.0]
    print(f"{len(events)} events, {len(late)} cycles > 1 ms late, "
          f"{run.service.stats.missed_deadlines} missed deadlines")
    for i, e in late:
        print(f"-- a cycle {e[3]:.0f} µs late; before it (ms from its start):")
        for kind, a, b, _value in events[max(0, i - 6): i + 1]:
            print(f"   {kind:7s} at {(a - e[1]) * 1e3:8.3f}  for {(b - a) * 1e3:7.3f}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 40.0)
