"""The CAN timing of the real-time loop (issue #12): TOPSIDE_HEARTBEAT on its own 10 Hz
deadlines (± 1 ms), THR_CMD_A and THR_CMD_B back to back, with a CPU-bound Python thread
beside the loop (what made B trail A by 3-8 ms).

The test asserts loose bounds (2 shared cores, other work beside it); the figures come from
``python -m tests.service.test_can_timing [SECONDS]`` (quiet, then with the burner)."""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from controller.service.realtime import MonotonicClock
from firmware_iface.thruster_protocol import CMD_A_ID, CMD_B_ID, HEARTBEAT_ID
from hil_sim.harness import Harness


@dataclass
class Timing:
    heartbeats: int
    gaps_ms: np.ndarray  # between consecutive heartbeats
    ab_ms: np.ndarray  # THR_CMD_A → THR_CMD_B of each cycle
    late: int  # heartbeat deadlines passed by more than 1 ms (the service's count)

    def within_1ms(self) -> float:
        return float(np.mean(np.abs(self.gaps_ms - 100.0) <= 1.0))

    def line(self) -> str:
        g, ab = self.gaps_ms, self.ab_ms
        return (f"heartbeats {self.heartbeats}: gap mean {g.mean():.3f} ms, median "
                f"{np.median(g):.3f} ms, min {g.min():.3f}, max {g.max():.3f}, "
                f"{100 * self.within_1ms():.1f} % within 100 ± 1 ms, {self.late} late; "
                f"THR_CMD_A → B ({ab.size} cycles): median {np.median(ab):.3f} ms, p99 "
                f"{np.percentile(ab, 99):.3f} ms, max {ab.max():.3f} ms")  # fmt: skip


def measure(seconds: float, burner: bool) -> Timing:
    """Run the service in real time for ``seconds`` (s), a pure-Python thread beside it."""
    h = Harness()
    h.service.clock = MonotonicClock()
    stop = threading.Event()

    def burn() -> None:  # holds the GIL until the interpreter makes it switch
        x = 0
        while not stop.is_set():
            x += 1

    th = threading.Thread(target=burn, daemon=True)
    if burner:
        th.start()
    gc.collect()
    gc.freeze()  # as rov-controller does after start-up (tune_process): no long GC pauses
    wall0, mono0 = time.time(), time.monotonic()
    policy = os.sched_getscheduler(0)
    try:
        h.service.run(duration_s=seconds)
        # the loop gives its thread's scheduling back: a SCHED_FIFO left on the test's main
        # thread was inherited by every process started after it (the bench's two burners
        # then stopped the machine)
        assert os.sched_getscheduler(0) == policy
        # the bus stamps frames on the wall clock, the service keeps its grid on the
        # monotonic one: a VM's host can run the two apart (0.5 % seen here), so the gaps
        # are read on the monotonic clock's scale
        scale = (time.monotonic() - mono0) / (time.time() - wall0)
    finally:
        gc.unfreeze()
        stop.set()
        if burner:
            th.join()
    hb: list[float] = []
    a_t: dict[int, float] = {}
    ab: list[float] = []
    assert h.sniffer is not None
    while (m := h.sniffer.recv(timeout=0.0)) is not None:
        counter = m.data[6] >> 4
        if m.arbitration_id == HEARTBEAT_ID:
            hb.append(m.timestamp)
        elif m.arbitration_id == CMD_A_ID:
            a_t[counter] = m.timestamp
        elif m.arbitration_id == CMD_B_ID and counter in a_t:
            ab.append(m.timestamp - a_t.pop(counter))
    late = h.service.heartbeats_late
    h.close()
    gaps = np.diff(np.array(hb[:-1])) * 1e3 * scale  # the last one: the shutdown's STANDBY
    return Timing(len(hb) - 1, gaps, np.array(ab) * 1e3, late)


def test_heartbeat_on_its_own_deadline_and_commands_back_to_back() -> None:
    run_s = 3.0
    t = measure(run_s, burner=True)
    print("\n" + t.line())
    # its own grid: no drift (the old heartbeat ran at 9.5 Hz, 83 % of gaps over 100 ms) …
    assert abs(t.heartbeats - 10 * run_s) <= 1
    assert abs(float(np.mean(t.gaps_ms)) - 100.0) <= 0.2
    assert abs(float(np.median(t.gaps_ms)) - 100.0) <= 0.5
    # … ± 1 ms where the OS lets the thread run (measured 38-100 % here, by the load)
    assert t.within_1ms() >= 0.25
    # A then B with nothing between: no 5 ms GIL switch interval between them any more
    assert float(np.median(t.ab_ms)) < 0.5 and float(np.percentile(t.ab_ms, 95)) < 2.0


if __name__ == "__main__":
    secs = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    for burn_on in (False, True):
        print(("with" if burn_on else "without") + " a CPU-bound thread:",
              measure(secs, burn_on).line())  # fmt: skip
