"""The loop's sleepers, one per CPU (WakeRelay): a sleeper held past its wake-up (a vCPU the
host stopped, with the timer armed on it) does not hold up the step; steps run once each, in
order, one at a time; errors reach the caller; no thread is left behind."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator

import pytest

from controller.service.realtime import MonotonicClock, WakeRelay, thread_cpus


def two_cpus() -> tuple[int, int]:
    """Two CPUs to pin the sleepers to (one CPU twice on a one-CPU machine: the relay's
    logic does not need them distinct)."""
    cpus = thread_cpus() or (0,)
    return (cpus[0], cpus[-1]) if len(cpus) >= 2 else (cpus[0], cpus[0])


class StoppedCpuClock(MonotonicClock):
    """The wall clock, whose sleep does not return for the thread that ran the last step
    until some other thread has run the next: the CPU that thread slept on has stopped
    (2 s at most: then it returns, and the test sees who ran the step)."""

    def __init__(self) -> None:
        self.last_runner: int | None = None
        self.step_ran = threading.Event()
        self.held = 0
        self.released = False  # the steps have ended: nothing more to wait for

    def sleep_until(self, t: float) -> None:
        super().sleep_until(t)
        if threading.get_ident() == self.last_runner and not self.released:
            self.held += 1
            self.step_ran.wait(timeout=2.0)


def test_a_stopped_sleeper_does_not_hold_up_the_step() -> None:
    clock = StoppedCpuClock()
    relay = WakeRelay(clock, two_cpus())
    assert len(relay.cpus) == 2
    ran: list[tuple[int, int]] = []  # (step, thread)

    def steps() -> Iterator[float]:
        t = clock.now()
        for k in range(20):
            me = threading.get_ident()
            ran.append((k, me))
            clock.last_runner = me
            clock.step_ran.set()  # the one held on the step before may go on
            clock.step_ran.clear()
            t += 0.005
            yield t
        clock.released = True
        clock.step_ran.set()

    relay.run(steps())
    assert [k for k, _ in ran] == list(range(20))  # each once, in order
    # the thread that ran a step was held on the next one: the other ran it, every time
    assert all(a != b for (_, a), (_, b) in itertools.pairwise(ran))
    assert clock.held >= 1
    assert sum(relay.steps_by_thread.values()) == 20
    assert len(relay.steps_by_thread) == 2
    assert [cpu for cpu, _ in relay.helper_tuning] == sorted(relay.cpus)


def test_with_a_backup_delay_the_steps_stay_on_one_thread() -> None:
    """backup_s: the thread that ran the last step wakes first, the others that much later,
    so a machine that wakes its threads on time runs every step on one of them; with the
    one that ran them held, another takes over after the delay, and keeps them."""
    relay = WakeRelay(MonotonicClock(), two_cpus(), backup_s=0.004)
    ran: list[int] = []

    def steps() -> Iterator[float]:
        t = time.monotonic()
        for _ in range(30):
            ran.append(threading.get_ident())
            t += 0.002
            yield t

    relay.run(steps())
    assert len(ran) == 30 and len(set(ran[1:])) == 1, relay.steps_by_thread
    clock = StoppedCpuClock()
    relay = WakeRelay(clock, two_cpus(), backup_s=0.003)
    late: list[float] = []

    def held_steps() -> Iterator[float]:
        t = clock.now()
        for _ in range(6):
            late.append(clock.now() - t)
            me = threading.get_ident()
            clock.last_runner = me
            clock.step_ran.set()
            clock.step_ran.clear()
            t = clock.now() + 0.002
            yield t
        clock.released = True
        clock.step_ran.set()

    relay.run(held_steps())
    assert len(relay.steps_by_thread) == 2 and clock.held >= 1
    assert min(late[1:]) >= 0.003 - 1e-4  # taken over only after the backup delay


def test_steps_never_overlap() -> None:
    relay = WakeRelay(MonotonicClock(), two_cpus())
    inside = 0
    overlaps = 0
    n = 0

    def steps() -> Iterator[float]:
        nonlocal inside, overlaps, n
        t = time.monotonic()
        while n < 200:
            inside += 1
            overlaps += inside > 1
            time.sleep(0.0002)  # the GIL released inside a step: the other could come in
            inside -= 1
            n += 1
            yield t  # due at once: both sleepers race for every step
    relay.run(steps())
    assert n == 200
    assert overlaps == 0


def test_an_error_in_a_step_reaches_the_caller_and_no_sleeper_is_left() -> None:
    relay = WakeRelay(MonotonicClock(), two_cpus(), name="relay-test")

    def steps() -> Iterator[float]:
        t = time.monotonic()
        for k in range(10):
            if k == 6:
                raise ValueError("step 6 failed")
            t += 0.002
            yield t

    with pytest.raises(ValueError, match="step 6 failed"):
        relay.run(steps())
    assert not [th for th in threading.enumerate() if th.name.startswith("relay-test")]


def test_one_cpu_is_the_calling_thread_alone() -> None:
    relay = WakeRelay(MonotonicClock(), thread_cpus()[:1])
    assert relay.cpus == ()
    before = threading.active_count()
    who: set[int] = set()

    def steps() -> Iterator[float]:
        t = time.monotonic()
        for _ in range(5):
            who.add(threading.get_ident())
            assert threading.active_count() == before
            t += 0.001
            yield t

    relay.run(steps())
    assert who == {threading.get_ident()}
    assert relay.steps_by_thread == {threading.current_thread().name: 5}
