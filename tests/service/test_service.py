"""The control service against a scripted board (pty) and emulated drivers (virtual CAN),
on a stepped clock: rates, modes, every failsafe with its deadline and clearing, NaN, shutdown."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from controller.allocation.allocator import W_CT_FWD, W_CT_REV
from controller.service.pipeline import ControlPipeline, CycleStatus
from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import VehicleMode
from hil_sim.harness import Harness


@pytest.fixture
def h() -> Iterator[Harness]:
    harness = Harness()
    harness.settle(1.0)
    yield harness
    harness.close()


def speeds_on_bus(h: Harness) -> np.ndarray:
    return h.last_speeds()[0]


def test_board_frames_reach_the_estimator_and_every_dof_is_valid(h: Harness) -> None:
    st = h.service.status()
    assert st.valid == (True,) * 6
    assert h.serial.decoder.stats.ok > 100
    assert not h.service.failsafes.any_active


def test_one_command_pair_per_cycle_and_disarmed_is_zero(h: Harness) -> None:
    n0 = len(h.commands)
    h.step(50)
    new = h.commands[n0:]
    assert len(new) == 100  # THR_CMD_A + THR_CMD_B every cycle
    speeds, armed = h.last_speeds()
    assert not armed and (speeds == 0.0).all()


def test_depth_hold_pushes_down_when_above_target(h: Harness) -> None:
    h.truth.depth_m = 2.0
    h.settle(0.5)
    h.arm("depth_hold")
    h.truth.depth_m = 1.8  # the vehicle rises 20 cm: the vertical thrusters push down
    h.settle(0.5)
    speeds, armed = h.last_speeds()
    assert armed
    assert (speeds[4:] > 0.5).all(), speeds  # T5..T8 push along +z (down)


def test_arming_refused_with_reason_when_a_driver_is_silent(h: Harness) -> None:
    h.drivers.faults.silent.add(3)
    h.settle(0.5)
    fut = h.service.request_arm(VehicleMode.MANUAL)
    h.step()
    res = fut.result(timeout=1)
    assert not res.accepted
    assert "driver" in res.reason


@pytest.mark.parametrize(
    ("stream", "failsafe", "timeout"),
    [("pressure", Failsafe.DEPTH, 0.2), ("attitude", Failsafe.ATTITUDE, 0.2)],
)
def test_losing_depth_or_attitude_makes_the_vehicle_neutral_then_recovers(
    h: Harness, stream: str, failsafe: Failsafe, timeout: float
) -> None:
    h.truth.depth_m = 2.0
    h.settle(0.5)
    h.arm("depth_hold")
    h.truth.depth_m = 1.8
    h.settle(0.3)
    assert (np.abs(speeds_on_bus(h)) > 0).any()
    h.truth.send[stream] = False
    t_lost = h.clock.t
    rate = h.service.rate_hz
    for _ in range(round(1.0 * rate)):
        h.step()
        if h.service.failsafes.is_active(failsafe):
            break
    fired_after = h.clock.t - t_lost
    # deadline: the stream's timeout, plus the last frame's age and one cycle
    assert fired_after <= timeout + 0.02 + 2.0 / rate, fired_after
    h.step()
    speeds, armed = h.last_speeds()
    assert armed and (speeds == 0.0).all()  # the whole vehicle neutral, still armed
    h.truth.send[stream] = True
    h.settle(1.0)  # clear_after_s = 0.5 s
    assert not h.service.failsafes.is_active(failsafe)
    assert (np.abs(speeds_on_bus(h)) > 0).any()
    texts = [e.text for e in h.service.event_log]
    assert any(f"FAILSAFE {failsafe.value}" in t for t in texts)
    assert any(f"failsafe {failsafe.value} cleared" in t for t in texts)


def test_heading_loss_neutralises_only_yaw(h: Harness) -> None:
    h.arm("track")
    h.truth.heading = 0.3  # yaw error → yaw moment from T1..T4
    h.settle(0.5)
    before = speeds_on_bus(h)
    assert np.abs(before[:4]).max() > 0.5
    h.truth.send["heading"] = False
    h.settle(0.6)
    assert h.service.failsafes.is_active(Failsafe.HEADING)
    speeds, armed = h.last_speeds()
    assert armed
    assert np.abs(speeds[:4]).max() < np.abs(before[:4]).max()
    assert not h.service.status().valid[5]


def test_silent_driver_is_reported_and_the_rest_keep_working(h: Harness) -> None:
    h.truth.depth_m = 2.0
    h.settle(0.5)
    h.arm("depth_hold")
    h.truth.depth_m = 1.8
    h.settle(0.3)
    h.drivers.faults.silent.add(5)
    t0 = h.clock.t
    for _ in range(200):
        h.step()
        if h.service.failsafes.is_active(Failsafe.DRIVER):
            break
    # deadline: driver_timeout (0.25 s) plus one status period (0.05 s) and a cycle
    assert h.clock.t - t0 <= 0.25 + 0.05 + 0.01
    h.settle(0.2)
    speeds, armed = h.last_speeds()
    assert armed
    assert speeds[4] == 0.0  # the silent thruster is left out of the allocation
    # without T5 (fore-port), pure heave with no roll or pitch moment is T6 = T7, T8 = 0
    assert speeds[5] > 0.0 and speeds[6] > 0.0
    # (up to the small roll/pitch corrections of the noisy attitude)
    assert speeds[5] == pytest.approx(speeds[6], abs=2.0) and abs(speeds[7]) <= 5.0
    assert "T5 silent" in h.service.failsafes.reason()
    h.drivers.faults.silent.clear()
    h.settle(1.0)
    assert not h.service.failsafes.is_active(Failsafe.DRIVER)


def test_driver_fault_is_reported(h: Harness) -> None:
    from firmware_iface.thruster_protocol import DriverFault

    h.arm("manual")
    h.drivers.faults.hardware[2] = DriverFault.OVERCURRENT
    h.settle(0.3)
    assert h.service.failsafes.is_active(Failsafe.DRIVER)
    assert "T2 fault" in h.service.failsafes.reason()


def test_max_depth_makes_the_vehicle_ascend_and_clears_above_the_hysteresis(h: Harness) -> None:
    h.truth.depth_m = 99.0
    h.settle(1.0)
    h.arm("manual")
    assert not h.service.failsafes.is_active(Failsafe.MAX_DEPTH)
    h.truth.depth_m = 100.5  # max_depth_m = 100
    for _ in range(100):
        h.service.set_pilot((0.0, 0.0, 1.0, 0.0, 0.0, 0.0))  # the pilot dives hard
        h.step()
    assert h.service.failsafes.is_active(Failsafe.MAX_DEPTH)
    speeds, _ = h.last_speeds()
    assert (speeds[4:] < 0.0).all(), speeds  # vertical thrusters push up, dive input ignored
    h.truth.depth_m = 99.8  # inside the 0.5 m hysteresis: still active
    for _ in range(200):
        h.service.set_pilot((0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
        h.step()
    assert h.service.failsafes.is_active(Failsafe.MAX_DEPTH)
    h.truth.depth_m = 99.0
    h.settle(1.0)
    assert not h.service.failsafes.is_active(Failsafe.MAX_DEPTH)


def test_nan_on_the_path_never_reaches_the_bus(h: Harness, monkeypatch: pytest.MonkeyPatch) -> None:
    h.truth.depth_m = 2.0
    h.settle(0.5)
    h.arm("depth_hold")
    # the law refuses a non-finite output itself (its kernel zeroes and counts it), so the
    # poison goes in after it: thruster 1's thrust coefficient (the one compiled step)
    alloc = h.service.pipeline.alloc
    poisoned = alloc.work.copy()
    poisoned[W_CT_FWD, 0] = poisoned[W_CT_REV, 0] = math.nan
    monkeypatch.setattr(alloc, "work", poisoned)
    n0 = len(h.commands)
    h.step(20)
    for _, c in h.commands[n0:]:
        assert all(math.isfinite(v) for v in c.speeds_rps)
        assert all(v == 0.0 for v in c.speeds_rps)
    assert h.service.cycle_status is CycleStatus.NON_FINITE
    assert any("non_finite" in e.text for e in h.service.event_log)


def test_pilot_input_out_of_range_is_refused(h: Harness) -> None:
    res = h.service.set_pilot((0.0, 0.0, 2.0, 0.0, 0.0, 0.0)).result(timeout=1)
    assert not res.accepted and "[-1, 1]" in res.reason
    res = h.service.set_pilot((math.nan,) * 6).result(timeout=1)
    assert not res.accepted


def test_pilot_input_times_out(h: Harness) -> None:
    h.arm("manual")
    h.service.set_pilot((1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    h.step(2)
    assert (speeds_on_bus(h)[:2] > 10.0).all()  # surge thrusters
    h.settle(0.6)  # pilot_input_timeout_s = 0.5
    assert (speeds_on_bus(h) == 0.0).all()


def test_board_garbage_is_counted_and_survived(h: Harness) -> None:
    h.board.send_raw(bytes(range(1, 256)) * 20 + b"\x00")
    h.settle(0.3)
    st = h.serial.decoder.stats
    assert st.rejected > 0 or st.bytes_discarded > 0
    assert h.service.status().valid == (True,) * 6


def test_board_link_silence_is_a_failsafe(h: Harness) -> None:
    h.arm("track")
    for k in h.truth.send:
        h.truth.send[k] = False
    h.settle(0.7)
    assert h.service.failsafes.is_active(Failsafe.BOARD_LINK)
    speeds, _ = h.last_speeds()
    assert (speeds == 0.0).all()


def test_shutdown_sends_disarmed_neutral_frames(h: Harness) -> None:
    h.arm("manual")
    h.service.set_pilot((1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    h.step(5)
    assert h.last_speeds()[1]
    h.service.shutdown()
    h._sniff(h.clock.t)
    speeds, armed = h.last_speeds()
    assert not armed and (speeds == 0.0).all()


def test_stall_watchdog_sends_neutral_when_the_loop_stops() -> None:
    h = Harness(stall_timeout_s=0.05)
    try:
        h.settle(0.5)
        h.arm("manual")
        h.service.set_pilot((1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        h.step(3)
        assert h.last_speeds()[1]
        h.service.start_watchdog()
        time.sleep(0.3)  # the loop "stalls": no cycle runs
        h._sniff(h.clock.t)
        speeds, armed = h.last_speeds()
        assert not armed and (speeds == 0.0).all()
        assert h.service.stall_events == 1
    finally:
        h.close()


def test_a_cycle_matches_the_pure_pipeline_offline(h: Harness) -> None:
    h.truth.depth_m = 3.0
    h.settle(0.5)
    h.arm("track")
    fut = h.service.set_target((0.0, 0.0, 3.5, 0.0, 0.0, 0.2))
    h.step()
    assert fut.result(timeout=1).accepted
    h.truth.depth_m = 3.1
    offline = ControlPipeline(h.cfg)
    offline.law = h.service.pipeline.law.__class__.__new__(h.service.pipeline.law.__class__)
    import copy

    for _ in range(100):
        # copy the service's state, step it, compare with what it sent
        offline.law = copy.deepcopy(h.service.pipeline.law)
        svc = h.service
        h.step()
        est = svc.estimator.output
        offline_status = offline.compute(
            svc._last_cycle_t, svc.dt, svc.modes.mode, est.eta, est.eta_dot, est.valid,
            svc.eta_d, svc.eta_d_dot, svc.eta_d_ddot, svc.pilot, False, ~est.valid, False, False,
            est.disturbance,
        )  # fmt: skip
        assert offline_status is CycleStatus.OK
        # the same speeds to round-off: the service's B⁺ may have been recomputed when its
        # drivers joined the allocation (issue #12), the offline one once at start
        np.testing.assert_allclose(offline.speeds, svc.pipeline.speeds, rtol=1e-9, atol=1e-9)
        bus, _ = h.last_speeds()
        np.testing.assert_allclose(bus, offline.speeds, atol=0.025 + 1e-9)  # 0.05 rev/s LSB


def test_real_time_run_accounts_for_every_deadline() -> None:
    """The real loop on the wall clock: every deadline of the run is either a cycle or a
    counted miss, and each cycle sent its two frames. No bound on how many cycles a loaded
    machine manages (that is a benchmark's figure, not a test's)."""
    from controller.service.realtime import MonotonicClock

    h = Harness()
    try:
        h.service.clock = MonotonicClock()
        stop = threading.Event()
        th = threading.Thread(target=h.service.run, kwargs={"stop": stop, "duration_s": 1.0})
        th.start()
        th.join(timeout=30.0)
        assert not th.is_alive()
        f = h.service.stats.snapshot()
        assert f.cycles >= 1
        # 200 deadlines in 1 s: the last one may fall either side of the end
        assert 199 <= f.cycles + f.missed_deadlines <= 202, f
        h._sniff(0.0)
        n_cmd = len(h.commands)
        assert 2 * f.cycles <= n_cmd <= 2 * f.cycles + 6  # + the neutral frames at shutdown
    finally:
        h.close()


def test_the_first_deadline_is_set_after_the_start_up(h: Harness) -> None:
    """The deadlines' grid starts once the loop is up (the stall watchdog started, systemd
    told): a slow start-up step made the first cycle "late" and could count a missed one."""
    from controller.service.systemd import SdNotifier

    clock = h.clock

    class SlowReady(SdNotifier):
        def ready(self, status: str = "") -> None:
            clock.t += 0.020  # 20 ms: four periods at 200 Hz
            super().ready(status)

    h.service.notifier = SlowReady({})
    h.service.run(duration_s=0.1)
    f = h.service.stats.snapshot()
    assert f.cycles >= 15
    assert f.missed_deadlines == 0
    assert f.lateness_us_max < 1.0


def test_the_first_deadline_is_set_after_the_loops_sleepers_start(
        h: Harness, monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """The sleepers (WakeRelay) start after the scheduler is made: its grid starts at the
    first step, not before their start (a slow start made the first cycle late)."""
    from controller.service.realtime import WakeRelay

    clock = h.clock
    run = WakeRelay.run

    def slow_start(self: WakeRelay, steps: Iterator[float]) -> None:
        clock.t += 0.020  # 20 ms: four periods at 200 Hz
        run(self, steps)

    monkeypatch.setattr(WakeRelay, "run", slow_start)
    h.service.run(duration_s=0.1)
    f = h.service.stats.snapshot()
    assert f.cycles >= 15
    assert f.missed_deadlines == 0
    assert f.lateness_us_max < 1.0
