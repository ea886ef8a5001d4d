"""Fixed-rate scheduling on absolute deadlines, loop statistics and process tuning.

The loop runs at ``rate_hz`` on deadlines ``t0 + k/rate``. A cycle that wakes up late
is counted; a cycle whose work overruns past one or more following deadlines makes
the scheduler skip those (counted as missed) and keep the grid, rather than run a
burst of catch-up cycles. Time comes from an injected :class:`Clock`, so the same
scheduler runs on the wall clock or on a simulated one (lockstep HIL).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import logging
import math
import os
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np

log = logging.getLogger("rov.service.realtime")

_PR_SET_TIMERSLACK = 29


class Clock(Protocol):
    """Monotonic time source the loop runs on (seconds)."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """The host's ``time.monotonic`` with ``time.sleep``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0.0:
            time.sleep(dt)


@dataclass(frozen=True)
class LoopFigures:
    """A snapshot of the loop's own timing (µs), readable while it runs."""

    cycles: int
    late_cycles: int  # woke up more than ``late_threshold_us`` after the deadline
    missed_deadlines: int  # deadlines skipped because a cycle overran them
    lateness_us_p50: float
    lateness_us_p99: float
    lateness_us_max: float
    cycle_us_p50: float
    cycle_us_p99: float
    cycle_us_max: float

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


class LoopStats:
    """Lateness and cycle time of the last ``window`` cycles in preallocated rings."""

    def __init__(self, window: int = 8192, late_threshold_us: float = 1000.0) -> None:
        self.window = window
        self.late_threshold_us = late_threshold_us
        self._lateness = np.zeros(window)
        self._cycle = np.zeros(window)
        self._i = 0
        self.cycles = 0
        self.late_cycles = 0
        self.missed_deadlines = 0
        self.lateness_max_us = 0.0
        self.cycle_max_us = 0.0
        self._lock = threading.Lock()

    def record(self, lateness_us: float, cycle_us: float) -> None:
        i = self._i
        self._lateness[i] = lateness_us
        self._cycle[i] = cycle_us
        self._i = (i + 1) % self.window
        self.cycles += 1
        if lateness_us > self.late_threshold_us:
            self.late_cycles += 1
        if lateness_us > self.lateness_max_us:
            self.lateness_max_us = lateness_us
        if cycle_us > self.cycle_max_us:
            self.cycle_max_us = cycle_us

    def snapshot(self) -> LoopFigures:
        """Percentiles over the window; max over the whole run (off the hot path)."""
        n = min(self.cycles, self.window)
        if n == 0:
            return LoopFigures(0, 0, self.missed_deadlines, *(math.nan,) * 6)
        lat = self._lateness[:n].copy()
        cyc = self._cycle[:n].copy()
        p = np.percentile(lat, [50, 99])
        c = np.percentile(cyc, [50, 99])
        return LoopFigures(
            cycles=self.cycles,
            late_cycles=self.late_cycles,
            missed_deadlines=self.missed_deadlines,
            lateness_us_p50=float(p[0]),
            lateness_us_p99=float(p[1]),
            lateness_us_max=self.lateness_max_us,
            cycle_us_p50=float(c[0]),
            cycle_us_p99=float(c[1]),
            cycle_us_max=self.cycle_max_us,
        )


class FixedRateScheduler:
    """Deadlines ``t0 + k·period`` on ``clock``; see the module docstring."""

    def __init__(self, rate_hz: float, clock: Clock, stats: LoopStats | None = None,
                 spin_s: float = 0.0) -> None:  # fmt: skip
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        if not (math.isfinite(spin_s) and 0.0 <= spin_s < 1.0 / rate_hz):
            raise ValueError(f"spin_s must be in [0, one period), got {spin_s}")
        self.period = 1.0 / rate_hz
        self.clock = clock
        # sleep to spin_s before each deadline, then spin to it: on the wall clock only (a
        # simulated clock's time does not pass while one spins on it)
        self.spin_s = spin_s if isinstance(clock, MonotonicClock) else 0.0
        self.stats = stats or LoopStats(late_threshold_us=0.25e6 * self.period)
        self._k = 0
        self._t0 = clock.now()
        self.deadline = self._t0

    def reset(self) -> None:
        self._k = 0
        self._t0 = self.clock.now()
        self.deadline = self._t0

    def wait(self) -> tuple[float, float]:
        """Sleep until the next deadline (with ``spin_s``: until ``spin_s`` before it, then
        spin to it); returns (deadline, wake-up time)."""
        self.clock.sleep_until(self.wake_at())
        return self.woken()

    def wake_at(self) -> float:
        """When :meth:`wait` sleeps until (clock s): for a caller that sleeps by itself
        (:class:`WakeRelay`), then calls :meth:`woken`."""
        return self.deadline - self.spin_s

    def woken(self) -> tuple[float, float]:
        """After a sleep until :meth:`wake_at`: spin to the deadline (with ``spin_s``);
        returns (deadline, wake-up time)."""
        d = self.deadline
        clock = self.clock
        now = clock.now()
        if self.spin_s > 0.0:
            while now < d:
                now = clock.now()
        return d, now

    def done(self, deadline: float, woke: float) -> None:
        """Account for the cycle that started at ``woke`` and set the next deadline."""
        end = self.clock.now()
        self.stats.record((woke - deadline) * 1e6, (end - woke) * 1e6)
        self._k += 1
        nxt = self._t0 + self._k * self.period
        if end > nxt:
            # overran: skip the deadlines already past, keep the grid
            skipped = math.floor((end - nxt) / self.period) + 1
            self.stats.missed_deadlines += skipped
            self._k += skipped
            nxt = self._t0 + self._k * self.period
        self.deadline = nxt


class WakeRelay:
    """Runs steps one after another, each after a sleep until the time the step before gave,
    on whichever of its threads wakes first: one thread per CPU of ``cpus``, each pinned to
    its CPU (the calling thread is the first).

    A timer fires on the CPU that armed it. On a virtual machine the host stops a vCPU for
    milliseconds at a time, and a loop that slept on that CPU wakes only when it comes back,
    however idle the other is: beside two CPU burners a 200 Hz loop woke 4.8-7.3 ms late
    3-5 times a minute, each time just as the CPU it slept on came back (docs/benchmarks.md).
    With a sleeper on every CPU, the first to wake runs the step; the others find it done
    and sleep on to the next. A step is never run twice nor two at once (one lock), and it
    may run on a different thread each time: it must not depend on which.

    ``backup_s``: the thread that ran the last step sleeps to the time it gave, the others
    to ``backup_s`` later. So the steps stay on one CPU, its caches warm, with no second
    thread woken beside each (0, every sleeper at once, made a 200 Hz cycle 20-35 % dearer
    here, docs/benchmarks.md); they move to another thread only when the one that ran
    them did not wake within ``backup_s``, and that thread goes on with them.

    ``cpus`` of fewer than two: the calling thread alone, its CPUs left as they are.
    Each helper asks for SCHED_FIFO ``fifo_priority`` (0: not asked; the calling thread has
    its own already) and its CPU; :attr:`helper_tuning` says what each got.
    """

    def __init__(self, clock: Clock, cpus: tuple[int, ...] = (), fifo_priority: int = 0,
                 name: str = "control-loop", backup_s: float = 0.0) -> None:  # fmt: skip
        self.clock = clock
        self.cpus = tuple(cpus) if len(cpus) >= 2 else ()
        self.fifo_priority = fifo_priority
        self.name = name
        self.backup_s = max(0.0, float(backup_s))
        self.steps_by_thread: dict[str, int] = {}  # steps run, by thread name (read after run)
        # (CPU, what its sleeper got), the calling thread's too (pinned only), once started
        self.helper_tuning: tuple[tuple[int, TuningReport], ...] = ()
        self._lock = threading.Lock()
        # (steps run, when the next one is due, the thread that ran the last: 0 none): one
        # object, read and replaced whole
        self._state: tuple[int, float, int] = (0, -math.inf, 0)
        self._steps: Iterator[float] = iter(())
        self._done = False
        self._error: BaseException | None = None

    def run(self, steps: Iterator[float]) -> None:
        """Run ``steps`` to its end: each ``next(steps)`` is one step, and returns when the
        next is due (clock s). Returns when it ends; raises what it raised."""
        self._steps = steps
        self._state = (0, -math.inf, 0)
        self._done = False
        self._error = None
        self.steps_by_thread = {}
        self.helper_tuning = ()
        helpers: list[threading.Thread] = []
        try:
            if self.cpus:
                helpers = self._start_helpers()
            self._serve()
        finally:
            with self._lock:  # a step under way on a helper ends first
                self._done = True
            for th in helpers:
                th.join(timeout=1.0)
        if self._error is not None:
            raise self._error

    def _start_helpers(self) -> list[threading.Thread]:
        """One sleeper per CPU but the first, at its priority and pinned before the first
        step; the calling thread pinned to the first."""
        started = threading.Barrier(len(self.cpus), timeout=5.0)
        tuning: list[tuple[int, TuningReport]] = []

        def helper(cpu: int) -> None:
            tuning.append((cpu, tune_thread(self.fifo_priority, (cpu,))))
            try:
                started.wait()
            except threading.BrokenBarrierError:
                return
            self._serve()

        helpers: list[threading.Thread] = []
        try:
            for cpu in self.cpus[1:]:
                th = threading.Thread(target=helper, args=(cpu,), daemon=True,
                                      name=f"{self.name}-cpu{cpu}")  # fmt: skip
                th.start()
                helpers.append(th)
            tuning.append((self.cpus[0], tune_thread(0, (self.cpus[0],))))
            started.wait()
        except BaseException:
            started.abort()
            raise
        self.helper_tuning = tuple(sorted(tuning, key=lambda x: x[0]))
        for cpu, rep in self.helper_tuning:
            if rep.refused:
                log.warning("real-time: the loop's sleeper on CPU %d: %s", cpu, rep.detail)
        return helpers

    def _serve(self) -> None:
        name = threading.current_thread().name
        me = threading.get_ident()
        by_thread = self.steps_by_thread
        lock = self._lock
        backup = self.backup_s
        while not self._done:
            seen, t, last = self._state
            self.clock.sleep_until(t if last == me or last == 0 else t + backup)
            with lock:
                if self._done or self._state[0] != seen:
                    continue  # another thread woke first and ran it
                try:
                    t = next(self._steps)
                except StopIteration:
                    self._done = True
                    continue
                except BaseException as exc:
                    self._error = exc
                    self._done = True
                    continue
                self._state = (seen + 1, t, me)
                by_thread[name] = by_thread.get(name, 0) + 1


@dataclass(frozen=True)
class TuningReport:
    """What the loop asked the OS for to keep its deadlines, and what it got."""

    gc_frozen: bool
    timer_slack_ns: int | None
    sched_fifo_priority: int | None  # None: SCHED_OTHER (not asked for, or refused)
    cpu_affinity: tuple[int, ...] | None  # None: not set
    memory_locked: bool
    refused: tuple[str, ...]  # what was asked for and refused, with why
    wake_cpus: tuple[int, ...] = ()  # the loop sleeps on each of these CPUs (WakeRelay)
    cpu_latency_us: int | None = None  # the idle CPUs' wake-up latency held (None: not held)

    @property
    def detail(self) -> str:
        return "; ".join(self.refused)

    def describe(self) -> str:
        """One line for the log: what the loop runs with."""
        prio = self.sched_fifo_priority
        fifo = f"SCHED_FIFO {prio}" if prio else "SCHED_OTHER"
        cpus = f"CPUs {','.join(map(str, self.cpu_affinity))}" if self.cpu_affinity else "any CPU"
        if self.wake_cpus:
            cpus += f", a sleeper on each of CPUs {','.join(map(str, self.wake_cpus))}"
        slack = f"timer slack {self.timer_slack_ns} ns" if self.timer_slack_ns else "default slack"
        mem = "memory locked" if self.memory_locked else "memory not locked"
        gcs = "gc frozen" if self.gc_frozen else "gc running"
        lat = self.cpu_latency_us
        idle = (f"idle CPUs held at {lat} µs wake-up latency" if lat is not None
                else "idle CPUs free")  # fmt: skip
        return f"{fifo}, {cpus}, {slack}, {mem}, {gcs}, {idle}"


def _libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None


def set_timer_slack_ns(ns: int = 1) -> bool:
    """The calling thread's timer slack (Linux ``PR_SET_TIMERSLACK``; per thread). True if set."""
    libc = _libc()
    try:
        return libc is not None and bool(libc.prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0) == 0)
    except AttributeError:
        return False


_MCL_CURRENT, _MCL_FUTURE = 1, 2


def tune_thread(fifo_priority: int = 0, cpu_affinity: tuple[int, ...] = ()) -> TuningReport:
    """The calling thread's scheduling: 1 ns timer slack, SCHED_FIFO at ``fifo_priority``
    (0: not asked), the CPUs of ``cpu_affinity`` (empty: not asked). Refusals are reported,
    never raised (an unprivileged user runs on with the default scheduler)."""
    refused: list[str] = []
    slack = 1 if set_timer_slack_ns(1) else None
    if slack is None:
        refused.append("timer slack refused")
    prio: int | None = None
    if fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
            prio = fifo_priority
        except (OSError, AttributeError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            refused.append(f"SCHED_FIFO {fifo_priority} refused ({why}; needs CAP_SYS_NICE "
                           "or LimitRTPRIO)")  # fmt: skip
    cpus: tuple[int, ...] | None = None
    if cpu_affinity:
        try:
            os.sched_setaffinity(0, cpu_affinity)
            cpus = tuple(sorted(os.sched_getaffinity(0)))
        except (OSError, ValueError, AttributeError) as exc:
            refused.append(f"CPU affinity {list(cpu_affinity)} refused ({exc})")
    return TuningReport(False, slack, prio, cpus, False, tuple(refused))


def thread_cpus() -> tuple[int, ...]:
    """The CPUs the calling thread may run on (() where the OS does not say)."""
    try:
        return tuple(sorted(os.sched_getaffinity(0)))
    except (OSError, AttributeError):
        return ()


@dataclass(frozen=True, slots=True)
class ThreadScheduling:
    """A thread's scheduling policy, priority and CPUs, as :func:`save_thread_scheduling`
    found them."""

    policy: int
    priority: int
    cpus: tuple[int, ...] | None


def save_thread_scheduling() -> ThreadScheduling | None:
    """The calling thread's scheduling now (None where the OS does not say)."""
    try:
        return ThreadScheduling(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                                thread_cpus() or None)  # fmt: skip
    except (OSError, AttributeError):
        return None


def restore_thread_scheduling(saved: ThreadScheduling | None) -> None:
    """Give the calling thread back what :func:`save_thread_scheduling` saw: a loop that
    returns leaves no SCHED_FIFO behind (every process the thread starts later inherits
    it: two CPU-bound children at SCHED_FIFO stop a 2-core machine). Never raises."""
    if saved is None:
        return
    try:
        os.sched_setscheduler(0, saved.policy, os.sched_param(saved.priority))
    except (OSError, AttributeError) as exc:
        log.warning("real-time: scheduling not restored (%s)", exc)
    if saved.cpus is not None:
        try:
            os.sched_setaffinity(0, saved.cpus)
        except (OSError, ValueError, AttributeError) as exc:
            log.warning("real-time: CPU affinity not restored (%s)", exc)


#: the helper threads' SCHED_FIFO priority: this much below the loop's (tune_helper_threads)
HELPER_PRIORITY_BELOW = 10


@dataclass(frozen=True)
class HelperTuning:
    """What :func:`tune_helper_threads` changed, for :func:`restore_helper_threads`."""

    priority: int  # the helpers' SCHED_FIFO priority; 0: none changed
    saved: tuple[tuple[threading.Thread, int, int, int], ...]  # (thread, tid, policy, prio)
    refused: str  # why not, or ""

    def describe(self) -> str:
        if self.refused:
            return f"helper threads not raised ({self.refused})"
        if not self.priority:
            return "helper threads at their own priority"
        names = ", ".join(th.name for th, *_ in self.saved)
        return f"{len(self.saved)} helper threads at SCHED_FIFO {self.priority} ({names})"


def tune_helper_threads(priority: int, exclude: tuple[threading.Thread, ...]) -> HelperTuning:
    """Every thread of this process but those of ``exclude`` (the loop's; the main thread
    if it may start other programs meanwhile: they would inherit the priority) at
    SCHED_FIFO ``priority``, below the loop's, when permitted; threads they start later
    inherit it.

    They share the loop's GIL, and the GIL has no priority inheritance: a thread at the
    user's priority that holds it can be preempted by any other work on the machine, and
    the loop, woken on time at SCHED_FIFO, waits for it to run again (1-4 ms beside two CPU
    burners, docs/benchmarks.md). Refusals are reported, never raised. ``priority`` 0: not
    asked."""
    if priority <= 0:
        return HelperTuning(0, (), "")
    saved: list[tuple[threading.Thread, int, int, int]] = []
    for th in threading.enumerate():
        tid = th.native_id
        if tid is None or any(th is x for x in exclude):
            continue
        try:
            policy = os.sched_getscheduler(tid)
            prio = os.sched_getparam(tid).sched_priority
            if policy in (os.SCHED_FIFO, os.SCHED_RR) and prio >= priority:
                continue  # already above (the stall watchdog, started by the loop)
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:
            continue  # it ended meanwhile
        except (OSError, AttributeError) as exc:
            restore_helper_threads(HelperTuning(priority, tuple(saved), ""))
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            return HelperTuning(0, (), f"SCHED_FIFO {priority} refused: {why}")
        saved.append((th, tid, policy, prio))
    return HelperTuning(priority, tuple(saved), "")


def tune_helpers_below(loop_priority: int | None,
                       exclude: tuple[threading.Thread, ...]) -> HelperTuning:  # fmt: skip
    """:func:`tune_helper_threads` at :data:`HELPER_PRIORITY_BELOW` under the loop's
    SCHED_FIFO ``loop_priority`` (at least 1); the loop without SCHED_FIFO (0 or None):
    nothing is changed, as its helpers would then run above it."""
    if not loop_priority:
        return HelperTuning(0, (), "")
    return tune_helper_threads(max(1, loop_priority - HELPER_PRIORITY_BELOW), exclude)


def restore_helper_threads(tuning: HelperTuning) -> None:
    """Give each thread :func:`tune_helper_threads` raised its scheduling back (those still
    running: a thread's id can be reused after it ends). Never raises."""
    for th, tid, policy, prio in tuning.saved:
        if not th.is_alive() or th.native_id != tid:
            continue
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(prio))
        except (OSError, AttributeError) as exc:
            log.warning("real-time: %s's scheduling not restored (%s)", th.name, exc)


#: the kernel's PM QoS request for every CPU's wake-up latency (Documentation/power/
#: pm_qos_interface.rst): a signed 32-bit value in µs, held while the file stays open
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"

_cpu_latency_fd: int | None = None
_cpu_latency_us: int | None = None


def hold_cpu_latency(us: int, path: str = CPU_DMA_LATENCY) -> tuple[int | None, str]:
    """Ask the kernel to keep every idle CPU within ``us`` µs of waking (0: in its polling
    idle state, never halted), held until :func:`release_cpu_latency` or the process ends,
    as cyclictest does. Returns (the value held, or None; why not, or ""). Never raises.
    A second call with another value replaces the first.

    A loop asleep between its deadlines leaves its CPU idle; a halted CPU wakes late and,
    on a virtual machine, its vCPU goes back to the host, which runs other work there: the
    cycle after the wake-up runs on cold caches (a 200 Hz cycle costs 4-5 times its
    back-to-back cost here, docs/benchmarks.md). Polling keeps the CPU, and its caches,
    for the loop; it costs the idle CPUs' power (they never halt)."""
    global _cpu_latency_fd, _cpu_latency_us
    if us < 0:
        release_cpu_latency()
        return None, ""
    if _cpu_latency_fd is not None and _cpu_latency_us == us:
        return us, ""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        why = exc.strerror or str(exc)
        return None, (f"CPU wake-up latency {us} µs refused ({path}: {why}; needs root or "
                      "the device's group, deploy/99-rov-cpu-latency.rules)")
    try:
        os.write(fd, int(us).to_bytes(4, "little", signed=True))
    except OSError as exc:
        os.close(fd)
        return None, f"CPU wake-up latency {us} µs refused ({path}: {exc.strerror or exc})"
    release_cpu_latency()
    _cpu_latency_fd, _cpu_latency_us = fd, us
    return us, ""


def release_cpu_latency() -> None:
    """End the request of :func:`hold_cpu_latency` (the idle CPUs free again). Idempotent."""
    global _cpu_latency_fd, _cpu_latency_us
    fd, _cpu_latency_fd, _cpu_latency_us = _cpu_latency_fd, None, None
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)


def tune_process(lock_memory: bool = False, cpu_latency_us: int = -1) -> TuningReport:
    """Process-wide, once after start-up (configuration loaded, buffers allocated, kernels
    compiled): ``gc.freeze()``, ``mlockall`` when ``lock_memory`` and permitted, and the
    idle CPUs' wake-up latency at ``cpu_latency_us`` µs when permitted (:func:`hold_cpu_latency`;
    negative: not asked)."""
    refused: list[str] = []
    gc.collect()
    gc.freeze()
    locked = False
    if lock_memory:
        libc = _libc()
        try:
            if libc is not None and libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
                locked = True
            else:
                err = ctypes.get_errno()
                refused.append(f"mlockall refused ({os.strerror(err)}; needs LimitMEMLOCK)")
        except AttributeError:
            refused.append("mlockall unavailable")
    held, why = hold_cpu_latency(cpu_latency_us)
    if why:
        refused.append(why)
    return TuningReport(True, None, None, None, locked, tuple(refused), cpu_latency_us=held)


def merge(thread: TuningReport, process: TuningReport) -> TuningReport:
    return TuningReport(process.gc_frozen, thread.timer_slack_ns, thread.sched_fifo_priority,
                        thread.cpu_affinity, process.memory_locked,
                        process.refused + thread.refused, thread.wake_cpus,
                        process.cpu_latency_us)  # fmt: skip
