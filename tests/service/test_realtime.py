"""Fixed-rate scheduling on a simulated clock: no drift, late cycles counted, no catch-up."""

from __future__ import annotations

import os
import socket
import tempfile

import pytest

from controller.service.realtime import (
    FixedRateScheduler,
    LoopStats,
    TuningReport,
    hold_cpu_latency,
    release_cpu_latency,
    tune_process,
    tune_thread,
)
from controller.service.systemd import SdNotifier


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.work = 0.0  # seconds each cycle "takes"

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        if t > self.t:
            self.t = t


def run(sched: FixedRateScheduler, clock: FakeClock, n: int, work: list[float]) -> list[float]:
    deadlines = []
    for i in range(n):
        deadline, woke = sched.wait()
        deadlines.append(deadline)
        clock.t += work[i] if i < len(work) else 0.0
        sched.done(deadline, woke)
    return deadlines


def test_deadlines_are_absolute_and_do_not_drift() -> None:
    clock = FakeClock()
    s = FixedRateScheduler(200.0, clock)
    d = run(s, clock, 1000, [0.001] * 1000)
    assert d[-1] == pytest.approx(100.0 + 999 * 0.005, abs=1e-9)
    assert s.stats.missed_deadlines == 0
    f = s.stats.snapshot()
    assert f.cycles == 1000
    assert f.cycle_us_p50 == pytest.approx(1000.0, rel=1e-6)


def test_overrun_skips_deadlines_instead_of_bursting() -> None:
    clock = FakeClock()
    s = FixedRateScheduler(100.0, clock)  # 10 ms
    work = [0.001] * 5 + [0.035] + [0.001] * 5  # one cycle takes 35 ms
    d = run(s, clock, 11, work)
    # after the 35 ms cycle that started at k=5 (t0+50 ms), the next is at t0+90 ms
    assert d[6] - d[5] == pytest.approx(0.040, abs=1e-9)
    assert s.stats.missed_deadlines == 3
    # the grid is kept: every deadline is on t0 + k·10 ms
    for x in d:
        k = (x - 100.0) / 0.01
        assert abs(k - round(k)) < 1e-6


def test_late_wakeups_are_counted() -> None:
    class LateClock(FakeClock):
        def sleep_until(self, t: float) -> None:
            self.t = max(self.t, t) + 0.004  # always wakes 4 ms late

    clock = LateClock()
    s = FixedRateScheduler(100.0, clock)
    run(s, clock, 20, [])
    f = s.stats.snapshot()
    assert f.late_cycles == 20  # threshold: a quarter period = 2.5 ms
    assert f.lateness_us_p50 == pytest.approx(4000.0, rel=1e-6)


def test_stats_window_is_bounded() -> None:
    st = LoopStats(window=16)
    for i in range(1000):
        st.record(float(i), 1.0)
    f = st.snapshot()
    assert f.cycles == 1000
    assert f.lateness_us_max == 999.0
    assert f.lateness_us_p50 > 900.0  # only the last 16 in the percentiles


def test_bad_rate_rejected() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        FixedRateScheduler(0.0, FakeClock())


def test_tune_process_reports_what_it_got() -> None:
    rep = tune_process(lock_memory=False)
    assert rep.gc_frozen and not rep.memory_locked and not rep.refused
    import gc

    gc.unfreeze()


def test_cpu_latency_request_is_a_held_signed_32_bit_write(tmp_path: object) -> None:
    """The kernel's PM QoS file takes one signed 32-bit value, held while the file is open
    (a regular file stands in for /dev/cpu_dma_latency: the bytes written are what the
    kernel would read)."""
    import pathlib

    dev = pathlib.Path(str(tmp_path)) / "cpu_dma_latency"
    dev.write_bytes(b"")
    try:
        assert hold_cpu_latency(0, str(dev)) == (0, "")
        assert dev.read_bytes() == b"\x00\x00\x00\x00"
        assert hold_cpu_latency(0, str(dev)) == (0, "")  # held already: not written again
        assert dev.read_bytes() == b"\x00\x00\x00\x00"
        assert hold_cpu_latency(75, str(dev)) == (75, "")  # another value replaces it
        assert dev.read_bytes()[-4:] == (75).to_bytes(4, "little")
        fds = set(os.listdir("/proc/self/fd"))
        release_cpu_latency()
        assert len(set(os.listdir("/proc/self/fd"))) == len(fds) - 1  # the request's file
        release_cpu_latency()  # idempotent
        assert hold_cpu_latency(-1, str(dev)) == (None, "")  # not asked: nothing opened
    finally:
        release_cpu_latency()


def test_cpu_latency_refused_is_reported_not_raised(tmp_path: object) -> None:
    held, why = hold_cpu_latency(0, f"{tmp_path}/missing/cpu_dma_latency")
    assert held is None
    assert why.startswith("CPU wake-up latency 0 µs refused (") and "No such file" in why
    import gc

    rep = tune_process(cpu_latency_us=-1)
    assert rep.cpu_latency_us is None and not rep.refused
    assert "idle CPUs free" in rep.describe()
    gc.unfreeze()
    held_rep = TuningReport(True, 1, None, None, False, (), cpu_latency_us=0)
    assert held_rep.describe().endswith("idle CPUs held at 0 µs wake-up latency")


def test_tune_thread_reports_refusals_and_never_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    import threading

    got: list[object] = []

    def in_thread(**kw: object) -> None:
        got.append(tune_thread(**kw))  # type: ignore[arg-type]

    def denied(*_a: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", denied)
    th = threading.Thread(target=in_thread, kwargs={"fifo_priority": 20,
                                                    "cpu_affinity": (1023,)})  # fmt: skip
    th.start()
    th.join()
    (rep,) = got
    assert isinstance(rep, TuningReport)
    assert rep.sched_fifo_priority is None and rep.cpu_affinity is None
    assert "SCHED_FIFO 20 refused (Operation not permitted" in rep.detail
    assert "CPU affinity [1023] refused" in rep.detail
    assert "SCHED_OTHER" in rep.describe()


def test_a_thread_gets_its_scheduling_back() -> None:
    """save → tune_thread (SCHED_FIFO and a CPU, where permitted) → restore: as before. In a
    thread of its own, so that a failure leaves the test process as it was."""
    import threading

    from controller.service.realtime import restore_thread_scheduling, save_thread_scheduling

    got: list[object] = []

    def in_thread() -> None:
        before = save_thread_scheduling()
        assert before is not None
        rep = tune_thread(fifo_priority=5, cpu_affinity=(min(os.sched_getaffinity(0)),))
        changed = (os.sched_getscheduler(0), tuple(sorted(os.sched_getaffinity(0))))
        restore_thread_scheduling(before)
        got.append((before, rep, changed, save_thread_scheduling()))

    th = threading.Thread(target=in_thread)
    th.start()
    th.join()
    ((before, rep, changed, after),) = got
    assert after == before
    # what was asked for took (root here), or was refused and reported (an unprivileged user)
    assert changed[0] == os.SCHED_FIFO or "SCHED_FIFO 5 refused" in rep.detail
    assert len(changed[1]) == 1 or "CPU affinity" in rep.detail
    restore_thread_scheduling(None)  # nothing saved: nothing done, no error


def test_helper_threads_go_above_the_machine_and_come_back() -> None:
    """tune_helper_threads raises every thread of the process (SCHED_FIFO, where
    permitted) but those it is told to leave (the loop's, the main thread);
    restore_helper_threads gives each its own back."""
    import threading

    from controller.service.realtime import restore_helper_threads, tune_helper_threads

    release = threading.Event()
    seen: list[tuple[int, int]] = []

    def helper() -> None:
        release.wait(10.0)

    def loop() -> None:
        release.wait(10.0)

    th_helper = threading.Thread(target=helper, name="helper")
    th_loop = threading.Thread(target=loop, name="loop")
    th_helper.start()
    th_loop.start()
    try:
        def policy(th: threading.Thread) -> tuple[int, int]:
            assert th.native_id is not None
            return (os.sched_getscheduler(th.native_id),
                    os.sched_getparam(th.native_id).sched_priority)  # fmt: skip

        before = {th.name: policy(th) for th in (th_helper, th_loop, threading.main_thread())}
        tuning = tune_helper_threads(3, (th_loop, threading.main_thread()))
        for th in (th_helper, th_loop, threading.main_thread()):
            seen.append(policy(th))
        restore_helper_threads(tuning)
        after = {th.name: policy(th) for th in (th_helper, th_loop, threading.main_thread())}
    finally:
        release.set()
        th_helper.join()
        th_loop.join()
    assert after == before
    assert seen[1] == before["loop"] and seen[2] == before["MainThread"]  # left alone
    if tuning.refused:  # an unprivileged user: reported, nothing changed
        assert "SCHED_FIFO 3 refused" in tuning.describe()
        assert seen[0] == before["helper"] and tuning.saved == ()
    else:  # root here
        assert seen[0] == (os.SCHED_FIFO, 3)
        names = {th.name for th, *_ in tuning.saved}
        assert "helper" in names and not names & {"loop", "MainThread"}
        assert "helper threads at SCHED_FIFO 3 (" in tuning.describe()
        assert "helper" in tuning.describe().split("(", 1)[1]  # named, for the log line
    assert tune_helper_threads(0, ()).describe() == "helper threads at their own priority"


def test_helpers_go_ten_below_the_loop_and_not_without_it() -> None:
    """tune_helpers_below: HELPER_PRIORITY_BELOW under the loop's priority, at least 1;
    nothing when the loop has no SCHED_FIFO (its helpers would run above it)."""
    import threading

    from controller.service.realtime import (
        HELPER_PRIORITY_BELOW,
        restore_helper_threads,
        tune_helpers_below,
    )

    me = (threading.current_thread(),)
    for loop_prio in (0, None):
        t = tune_helpers_below(loop_prio, me)
        assert t.priority == 0 and t.saved == () and not t.refused
    release = threading.Event()
    th = threading.Thread(target=release.wait, args=(10.0,), name="helper")
    th.start()
    try:
        for loop_prio, want in ((20, 20 - HELPER_PRIORITY_BELOW), (5, 1)):
            t = tune_helpers_below(loop_prio, me)
            try:
                if t.refused:  # an unprivileged user
                    assert f"SCHED_FIFO {want} refused" in t.describe()
                else:
                    assert t.priority == want
                    assert th.native_id is not None
                    assert os.sched_getparam(th.native_id).sched_priority == want
            finally:
                restore_helper_threads(t)
    finally:
        release.set()
        th.join()

def test_sd_notify_sends_ready_and_rate_limited_watchdog() -> None:
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "notify")
        srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        srv.bind(path)
        srv.settimeout(1.0)
        try:
            n = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})
            assert n.enabled and n.watchdog_interval_s == pytest.approx(0.2)
            n.ready("running")
            assert srv.recv(100) == b"READY=1\nSTATUS=running"
            for i in range(100):
                n.watchdog(10.0 + i * 0.005)  # 0.5 s of cycles at 200 Hz
            srv.setblocking(False)
            pings = []
            while True:
                try:
                    pings.append(srv.recv(100))
                except BlockingIOError:
                    break
            assert set(pings) == {b"WATCHDOG=1"}
            assert 4 <= len(pings) <= 6  # every 0.1 s over 0.5 s
            n.close()
        finally:
            srv.close()


def test_sd_notify_is_a_no_op_outside_systemd() -> None:
    n = SdNotifier({})
    assert not n.enabled
    n.ready()
    n.watchdog(0.0)
    n.stopping()


def test_spin_sleeps_to_the_margin_then_spins_to_the_deadline() -> None:
    """On the wall clock the scheduler sleeps to spin_s before the deadline and spins the
    rest, so it never returns before the deadline; on a simulated clock it never spins."""
    from controller.service.realtime import MonotonicClock

    class Recording(MonotonicClock):
        def __init__(self) -> None:
            self.targets: list[float] = []

        def sleep_until(self, t: float) -> None:
            self.targets.append(t)
            super().sleep_until(t)

    clock = Recording()
    s = FixedRateScheduler(200.0, clock, spin_s=0.002)
    for _ in range(20):
        deadline, woke = s.wait()
        assert woke >= deadline
        assert clock.targets[-1] == pytest.approx(deadline - 0.002, abs=1e-12)
        s.done(deadline, woke)
    assert s.stats.snapshot().cycles == 20
    assert FixedRateScheduler(200.0, FakeClock(), spin_s=0.002).spin_s == 0.0


def test_bad_spin_rejected() -> None:
    with pytest.raises(ValueError, match="spin_s"):
        FixedRateScheduler(200.0, FakeClock(), spin_s=0.005)  # a whole period
    with pytest.raises(ValueError, match="spin_s"):
        FixedRateScheduler(200.0, FakeClock(), spin_s=-1e-6)
