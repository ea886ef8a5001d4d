"""rov-bench's attribution of the loop's skipped deadlines to the machine's stops
(hil_sim.bench.missed_deadline_times, missed_in_stops): exact inputs, exact answers."""

from __future__ import annotations

import numpy as np
import pytest

from controller.service.realtime import FixedRateScheduler, LoopStats
from hil_sim.bench import missed_deadline_times, missed_in_stops
from hil_sim.demo import SimClock


def test_the_skipped_deadlines_are_the_schedulers() -> None:
    """A 200-Hz scheduler on a clock the test moves: cycle 3 runs 12 ms (the machine stops),
    which skips the deadlines at +20 and +25 ms; the times come back from what the bench
    records at each cycle (its deadline, start and end, the missed count as it starts, the
    CPUs it woke and ended on)."""
    clock = SimClock()
    clock.t = 100.0
    sched = FixedRateScheduler(200.0, clock, LoopStats(late_threshold_us=1250.0))
    deadlines, starts, ends, missed, cpus = [], [], [], [], []
    for k in range(8):
        deadline, woke = sched.wait()
        clock.t = woke + 0.0004  # woke 400 µs late
        deadlines.append(deadline)
        starts.append(clock.t)
        missed.append(sched.stats.missed_deadlines)
        clock.t += 0.012 if k == 3 else 0.0001
        ends.append(clock.t)
        cpus.append((1, 0) if k == 3 else (k % 2, k % 2))  # cycle 3 moved from 1 to 0
        sched.done(deadline, woke)
    at = missed_deadline_times(np.array(deadlines), np.array(starts), np.array(ends),
                               np.array(missed, float), 0.005, np.array(cpus))  # fmt: skip
    assert sched.stats.missed_deadlines == 2
    assert [a[0] for a in at] == pytest.approx([100.020, 100.025], abs=1e-9)
    for _, d, start, end, woke_on, ended_on, slept_on in at:  # each with cycle 3's figures
        assert (d, start, end) == (pytest.approx(100.015), pytest.approx(100.0154),
                                   pytest.approx(100.0274))  # fmt: skip
        assert (woke_on, ended_on, slept_on) == (1, 0, 0)  # cycle 2 ended on CPU 0


#: a cycle due at 10.000 that woke at 10.0001 on CPU 0 and ended at 10.0074, on CPU 0,
#: skipping 10.005 (the cycle before ended on CPU 0 too)
MISS = (10.005, 10.000, 10.0001, 10.0074, 0, 0, 0)


def test_a_deadline_is_the_machines_when_the_cycle_would_have_made_it_without_the_stop() -> None:
    assert missed_in_stops([MISS], {0: [(10.0002, 10.0051)]}) == 1  # 4.9 ms lost: 2.5 ≤ 5
    assert missed_in_stops([MISS], {0: [(10.0002, 10.0021)]}) == 0  # 1.9 lost: 5.5 > 5
    # only the part between the cycle's deadline and its end counts
    assert missed_in_stops([MISS], {0: [(9.0, 10.0020)]}) == 0  # 2.0 of it: 5.4 > 5
    assert missed_in_stops([MISS], {0: [(9.0, 10.0030)]}) == 1  # 3.0: 4.4 ≤ 5
    assert missed_in_stops([MISS], {0: [(10.0070, 11.0)]}) == 0  # 0.4: 7.0 > 5
    # several stops of one probe add up (sorted or not): 1.2 + 1.3 = 2.5 → 4.9 ≤ 5
    assert missed_in_stops([MISS], {0: [(10.0040, 10.0053), (10.0010, 10.0022)]}) == 1
    assert missed_in_stops([MISS], {0: [(10.0040, 10.0052), (10.0010, 10.0021)]}) == 0
    # another CPU's stop, no probe for the loop's CPU, or its CPU unknown: the loop's
    assert missed_in_stops([MISS], {1: [(10.0002, 10.0051)]}) == 0
    assert missed_in_stops([(*MISS[:4], -1, -1, -1)], {0: [(10.0002, 10.0051)]}) == 0
    assert missed_in_stops([], {0: [(10.0002, 10.0051)]}) == 0


def test_the_wait_counts_on_the_cpu_it_woke_on_and_a_moved_cycle_on_both() -> None:
    """Held off before its start: the CPU it woke on. A cycle that moved from CPU 1 to 0:
    during it, only what both CPUs' probes lost."""
    late = (10.005, 10.000, 10.0045, 10.0052, 1, 0, 1)  # woke 4.5 ms late on CPU 1
    assert missed_in_stops([late], {1: [(10.0001, 10.0044)], 0: []}) == 1
    assert missed_in_stops([late], {0: [(10.0001, 10.0044)], 1: []}) == 0
    moved = (10.005, 10.000, 10.0001, 10.0074, 1, 0, 1)
    assert missed_in_stops([moved], {1: [(10.0002, 10.0051)], 0: []}) == 0
    assert missed_in_stops([moved], {1: [(10.0002, 10.0051)], 0: [(10.0002, 10.0051)]}) == 1
    assert missed_in_stops([moved], {1: [(10.0002, 10.0051)]}) == 0  # CPU 0 has no probe


def test_a_long_stop_takes_every_deadline_it_skipped() -> None:
    """A cycle due at 2.000 held off 21 ms: the four deadlines after it are the machine's.
    The same stop and 6 ms of the loop's own: without the stop it would have ended at
    2.0062, after 2.005, so that one is the loop's and the four later ones the machine's."""
    stops = {1: [(2.0002, 2.0212)]}
    took = [(2.0 + 0.005 * j, 2.0, 2.0212, 2.0214, 1, 1, 1) for j in range(1, 5)]
    assert missed_in_stops(took, stops) == 4
    slow = [(2.0 + 0.005 * j, 2.0, 2.0212, 2.0272, 1, 1, 1) for j in range(1, 6)]
    assert missed_in_stops(slow, stops) == 4


def test_a_loop_woken_as_the_cpu_it_slept_on_came_back_waited_on_that_cpu() -> None:
    """Seen in a loaded run: the loop went to sleep on CPU 0, woke 8.27 ms late on CPU 1,
    0.02 ms after an 8.5-ms stop of CPU 0 ended (CPU 1's probe ran throughout): its timer
    fired as CPU 0 came back, and the probe above it took CPU 0 first."""
    woke_late = (10.005, 10.000, 10.00827, 10.00847, 1, 1, 0)
    assert missed_in_stops([woke_late], {0: [(9.99974, 10.00825)], 1: []}) == 1
    # a stop of CPU 0 that ended 2 ms before the wake-up did not wake it: the loop's own
    assert missed_in_stops([woke_late], {0: [(9.99974, 10.00627)], 1: []}) == 0
    # slept and woke on CPU 1 (the other CPU's stop is no excuse)
    assert missed_in_stops([(*woke_late[:6], 1)], {0: [(9.99974, 10.00825)], 1: []}) == 0


def test_a_cycle_moved_during_a_stop_was_held_where_the_stop_ended_as_it_did() -> None:
    """Seen: a cycle woke on time on CPU 1 and ended 8.7 ms later on CPU 0 (put there while
    the probe above it had CPU 1 for a moment, as CPU 0 stopped)."""
    moved = (10.005, 10.000, 10.00001, 10.00875, 1, 0, 1)
    assert missed_in_stops([moved], {0: [(10.0001, 10.0086)], 1: []}) == 1
    assert missed_in_stops([moved], {0: [(10.0001, 10.0060)], 1: []}) == 0  # ended 2.75 ms before
