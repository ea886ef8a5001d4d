"""rov-bench's attribution of the loop's skipped deadlines to the machine's stops
(hil_sim.bench.missed_deadline_times, missed_in_stops): exact inputs, exact answers."""

from __future__ import annotations

import numpy as np
import pytest

from controller.service.realtime import FixedRateScheduler, LoopStats
from hil_sim.bench import ANY_CPU, missed_deadline_times, missed_in_stops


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
    starts, lateness, missed, cpus = [], [], [], []
    for k in range(8):
        deadline, woke = sched.wait()
        clock.t = woke + 0.0004  # woke 400 µs late
        starts.append(clock.t)
        lateness.append((clock.t - deadline) * 1e6)
        missed.append(sched.stats.missed_deadlines)
        cpus.append(1 if k < 4 else 0)  # it woke on the other CPU after the stop
        clock.t += 0.012 if k == 3 else 0.0001
        sched.done(deadline, woke)
    at = missed_deadline_times(np.array(starts), np.array(lateness), np.array(missed, float),
                               0.005, np.array(cpus))  # fmt: skip
    assert [t for t, *_ in at] == pytest.approx([100.020, 100.025], abs=1e-9)
    assert [tuple(c) for _, *c in at] == [(1, 0), (1, 0)]
    assert sched.stats.missed_deadlines == 2


def test_a_deadline_is_the_machines_when_its_cpu_lost_half_the_period_before_it() -> None:
    p = 0.005
    stops = {0: [(10.0, 10.004), (2.0, 2.010), (5.0, 5.0024)], 1: [(20.0, 20.01)]}  # any order
    on0 = [(t, 0, 0) for t in (2.005, 2.012, 5.003, 5.0049, 10.0049, 10.0091, 11.0, 1.0)]
    # 2.005: 5 ms lost of 5; 2.012: 3 ms of (2.007, 2.012); 5.003: 2.4 of 3 ms reached,
    # before 5.0 nothing (≥ 2.5 no); 5.0049: 2.4 (no); 10.0049: 4 (yes); 10.0091: 0.3 (no)
    assert missed_in_stops(on0, stops, p) == 3
    # only the part inside the period counts (2.4 ms of a stop begun long before), and the
    # stops of one period add up: 0.2 + 2.2 ms no, 0.3 + 2.3 ms yes
    assert missed_in_stops([(5.0049, 0, 0)], {0: [(4.0, 5.0023)]}, p) == 0
    assert missed_in_stops([(5.0049, 0, 0)], {0: [(4.999, 5.0001), (5.0002, 5.0024)]}, p) == 0
    assert missed_in_stops([(5.0049, 0, 0)], {0: [(4.999, 5.0002), (5.0003, 5.0026)]}, p) == 1
    assert missed_in_stops([], stops, p) == 0
    assert missed_in_stops(on0, {}, p) == 0
    # CPU 1's stop holds only a loop on CPU 1, before or after the deadline; once each
    assert missed_in_stops([(2.005, 1, 1), (20.005, 0, 0), (20.005, 0, 1), (20.006, 1, 1)],
                           stops, p) == 2  # fmt: skip
    # the loop's CPU unknown, or one without a probe: the loop's
    assert missed_in_stops([(2.005, -1, -1), (2.005, 7, 7)], stops, p) == 0


def test_an_unpinned_probes_stops_count_for_any_cpu() -> None:
    stops = {ANY_CPU: [(2.0, 2.010)]}
    assert missed_in_stops([(2.005, 0, 0), (2.005, 1, 0), (2.016, 1, 1), (2.005, -1, -1)],
                           stops, 0.005) == 2  # fmt: skip
