"""rov-bench's attribution of the loop's skipped deadlines to the machine's stops
(hil_sim.bench.missed_deadline_times, missed_in_stops): exact inputs, exact answers."""

from __future__ import annotations

import numpy as np
import pytest

from controller.service.realtime import FixedRateScheduler, LoopStats
from hil_sim.bench import missed_deadline_times, missed_in_stops


class _Clock:
    """A clock the test moves."""

    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


def test_the_skipped_deadlines_are_the_schedulers() -> None:
    """A 200-Hz scheduler on a clock the test moves: cycle 3 runs 12 ms (the machine stops),
    which skips the deadlines at +20 and +25 ms; the times come back from what the bench
    records at each cycle's start (start, lateness, missed so far)."""
    clock = _Clock()
    sched = FixedRateScheduler(200.0, clock, LoopStats(late_threshold_us=1250.0))
    starts, lateness, missed = [], [], []
    for k in range(8):
        deadline, woke = sched.wait()
        clock.t = woke + 0.0004  # woke 400 µs late
        starts.append(clock.t)
        lateness.append((clock.t - deadline) * 1e6)
        missed.append(sched.stats.missed_deadlines)
        clock.t += 0.012 if k == 3 else 0.0001
        sched.done(deadline, woke)
    at = missed_deadline_times(np.array(starts), np.array(lateness), np.array(missed, float),
                               0.005)  # fmt: skip
    assert at == pytest.approx([100.020, 100.025], abs=1e-9)
    assert sched.stats.missed_deadlines == 2


def test_a_deadline_counts_as_the_machines_only_inside_a_stop() -> None:
    stops = [(10.0, 10.004), (2.0, 2.010), (5.0, 5.0025)]  # any order
    at = [2.005, 2.0101, 5.001, 9.999, 10.004, 11.0, 1.0]
    # in: 2.005 (in 2.000–2.010), 5.001, 10.004 (the stop's end); out: the rest
    assert missed_in_stops(at, stops) == 3
    assert missed_in_stops([], stops) == 0
    assert missed_in_stops(at, []) == 0
