"""The fault matrix (docs/reliability.md §2): one test per row, against a real
ControlService on a stepped clock (hil_sim/harness.py). Each row asserts the
reaction and its deadline, the event reported, the recovery when the fault clears, and
that every command on the bus was finite, within the thrusters' speed limits and carried a
good checksum. Rows covered elsewhere are referenced at the end of this file."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator

import can
import numpy as np
import pytest

from controller.estimation import Source, SourceStatus
from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import VehicleMode
from firmware_iface.thruster_protocol import DriverFault, DriverState
from hil_sim.driver_emulation import RogueCommander
from hil_sim.harness import Harness
from hil_sim.simulator import FaultyBus


@pytest.fixture
def h() -> Iterator[Harness]:
    harness = Harness()
    harness.truth.depth_m = 2.0
    harness.settle(1.0)
    yield harness
    assert_bus_clean(harness)
    harness.close()


def assert_bus_clean(h: Harness) -> None:
    """No NaN, no out-of-limit speed, no bad checksum ever reached the bus."""
    vmax = max(max(abs(t.min_speed_rps), t.max_speed_rps) for t in h.cfg.vehicle.thrusters)
    assert h.commands, "no command seen on the bus"
    for _, c in h.commands:
        assert c.checksum_ok
        assert all(math.isfinite(v) and abs(v) <= vmax + 0.05 for v in c.speeds_rps), c
        for k in range(4):  # a disarmed node's speed is 0 (one ARM bit per node)
            if not c.arm[k]:
                assert c.speeds_rps[k] == 0.0, c


def figure(what: str, took_s: float, when: str) -> None:
    """A measured deadline, for docs/reliability.md (shown with ``pytest -s``)."""
    print(f"\n[figure] {what}: {took_s:.3f} s {when}")


def until(h: Harness, pred: Callable[[], object], limit_s: float) -> float:
    """Step until ``pred()``; the simulated time it took (s). Fails after ``limit_s``."""
    t0 = h.clock.t
    for _ in range(round(limit_s * h.service.rate_hz) + 1):
        if pred():
            return h.clock.t - t0
        h.step()
    raise AssertionError(f"not within {limit_s} s")


def texts(h: Harness) -> list[str]:
    return [e.text for e in h.service.event_log]


def active(h: Harness, fs: Failsafe) -> bool:
    return h.service.failsafes.is_active(fs)


def neutral(h: Harness) -> bool:
    speeds, armed = h.last_speeds()
    return armed and bool((speeds == 0.0).all())


def pushing(h: Harness) -> bool:
    return bool((np.abs(h.last_speeds()[0]) > 0.0).any())


def hold_depth_with_error(h: Harness) -> None:
    h.arm("depth_hold")
    h.truth.depth_m = 1.8  # 20 cm above the held depth: the vertical thrusters push
    h.settle(0.3)
    assert pushing(h)


CYCLE = 1.0 / 200.0
SAMPLE_AGE = 0.02  # the last sample of a 50 Hz stream may be up to one period old


# ----------------------------------------------------------------------------- sensors: stop

STOP_ROWS = [  # stream, failsafe, timeout (s), whole vehicle neutral in closed loop
    ("pressure", Failsafe.DEPTH, 0.2, True),
    ("attitude", Failsafe.ATTITUDE, 0.2, True),
    ("heading", Failsafe.HEADING, 0.3, False),
    ("position", Failsafe.POSITION, 1.0, False),
]


@pytest.mark.parametrize(("stream", "fs", "timeout", "all_neutral"), STOP_ROWS,
                         ids=[r[0] for r in STOP_ROWS])  # fmt: skip
def test_sensor_stream_stops(h: Harness, stream: str, fs: Failsafe, timeout: float,
                             all_neutral: bool) -> None:  # fmt: skip
    h.arm("track")
    h.truth.depth_m, h.truth.heading, h.truth.x = 2.2, 0.2, 0.3  # errors in z, yaw, x
    h.settle(0.3)
    assert pushing(h)
    h.truth.send[stream] = False
    took = until(h, lambda: active(h, fs), 2.0)
    assert took <= timeout + SAMPLE_AGE + 2 * CYCLE, took
    h.step()
    dof = {"pressure": 2, "attitude": 3, "heading": 5, "position": 0}[stream]
    assert not h.service.status().valid[dof]
    if all_neutral:
        assert neutral(h)
    else:
        assert pushing(h)  # only the affected DOF leave the closed loop
    assert any(t.startswith(f"FAILSAFE {fs.value}") and "stale" in t for t in texts(h))
    h.truth.send[stream] = True
    took = until(h, lambda: not active(h, fs), 2.0)
    assert took <= 0.5 + 0.1 + 2 * CYCLE  # clear_after_s + one position period
    assert any(t.startswith(f"failsafe {fs.value} cleared") for t in texts(h))
    h.settle(0.2)
    assert h.service.status().valid == (True,) * 6 and pushing(h)


def test_sensor_stream_stops_accel(h: Harness) -> None:
    """The accelerometer's failsafe is a warning (finding F3): depth falls back to the
    pressure-only model and the vehicle keeps holding depth."""
    hold_depth_with_error(h)
    assert h.service.estimator.output.accel_fused
    h.truth.send["accel"] = False
    took = until(h, lambda: not h.service.estimator.output.accel_fused, 1.0)
    assert took <= 0.2 + 0.01 + 2 * CYCLE
    assert h.service.estimator.output.status[Source.ACCEL] is SourceStatus.STALE
    h.settle(0.5)
    assert h.service.status().valid[2] and pushing(h)  # depth still held
    assert set(h.service.failsafes.active) == {Failsafe.ACCEL}  # reported, nothing else
    assert any("FAILSAFE accel" in e.text for e in h.service.event_log)
    h.truth.send["accel"] = True
    until(h, lambda: h.service.estimator.output.accel_fused, 0.5)
    h.settle(1.0)
    assert not h.service.failsafes.any_active


# ----------------------------------------------------------------- sensors: out of range

def _oor_pressure(h: Harness, on: bool) -> None:
    h.truth.pressure_override_Pa = 5.0e6 if on else None  # > pressure_max_Pa (2 MPa)


def _oor_attitude(h: Harness, on: bool) -> None:
    h.truth.roll = 1.4 if on else 0.0  # > roll_limit_rad (1.2)


def _oor_position(h: Harness, on: bool) -> None:
    h.truth.x = 2.0e4 if on else 0.0  # > position_limit_m (10 km)


OOR_ROWS = [
    ("pressure", _oor_pressure, Failsafe.DEPTH, 0.2, True),
    ("attitude", _oor_attitude, Failsafe.ATTITUDE, 0.2, True),
    ("position", _oor_position, Failsafe.POSITION, 1.0, False),
]


@pytest.mark.parametrize(("stream", "inject", "fs", "timeout", "all_neutral"), OOR_ROWS,
                         ids=[r[0] for r in OOR_ROWS])  # fmt: skip
def test_sensor_jumps_out_of_range(h: Harness, stream: str,
                                   inject: Callable[[Harness, bool], None], fs: Failsafe,
                                   timeout: float, all_neutral: bool) -> None:  # fmt: skip
    h.arm("track")
    h.truth.depth_m = 2.2
    h.settle(0.3)
    inject(h, True)
    took = until(h, lambda: active(h, fs), 2.0)
    # a rejected sample does not refresh the stream: raised once the last good one is stale
    assert took <= timeout + SAMPLE_AGE + 2 * CYCLE, took
    h.step()
    if all_neutral:
        assert neutral(h)
    assert any(t.startswith(f"FAILSAFE {fs.value}") and "out_of_range" in t for t in texts(h))
    assert h.service.estimator.output.counters[Source[stream.upper()], 2] > 0
    inject(h, False)
    until(h, lambda: not active(h, fs), 2.0)
    h.settle(0.2)
    assert h.service.status().valid == (True,) * 6 and pushing(h)


def test_sensor_jumps_out_of_range_accel(h: Harness, monkeypatch: pytest.MonkeyPatch) -> None:
    from firmware_iface.board_protocol import Accel

    hold_depth_with_error(h)
    real = h.board.send

    def wild(msg: object, t: float) -> None:
        real(Accel(0.0, 0.0, -80.0) if isinstance(msg, Accel) else msg, t)  # type: ignore[arg-type]

    monkeypatch.setattr(h.board, "send", wild)  # > accel_limit_m_s2 (50)
    until(h, lambda: h.service.estimator.output.status[Source.ACCEL] is SourceStatus.OUT_OF_RANGE,
          1.0)  # fmt: skip
    assert not h.service.estimator.output.accel_fused
    assert h.service.status().valid[2] and pushing(h)
    monkeypatch.setattr(h.board, "send", real)
    until(h, lambda: h.service.estimator.output.accel_fused, 0.5)


def test_sensor_jumps_heading(h: Harness) -> None:
    """A compass cannot be out of range on the wire (a u16 binary angle covers the circle):
    a 180° jump is a valid reading. The loop follows it with bounded commands."""
    h.arm("track")
    h.settle(0.2)
    h.truth.heading = math.pi - 0.01
    h.settle(1.0)
    assert not active(h, Failsafe.HEADING)
    yaw_rate_cap = max(abs(v) for v in h.last_speeds()[0][:4])
    assert yaw_rate_cap > 1.0  # it turns back towards the reference ...
    h.truth.heading = 0.0
    h.settle(1.0)  # ... and all commands stayed finite and in limits (fixture)


# ----------------------------------------------------------------------------- serial line

def test_garbage_bursts_on_the_serial_line(h: Harness) -> None:
    hold_depth_with_error(h)
    rng = np.random.default_rng(8)
    for _ in range(20):  # 20 bursts of 50-2000 bytes, one every 50 ms, for 1 s
        h.board.send_raw(rng.integers(0, 256, int(rng.integers(50, 2000)), dtype=np.uint8)
                         .tobytes())  # fmt: skip
        h.step(10)
        assert not active(h, Failsafe.DEPTH) and not active(h, Failsafe.BOARD_LINK)
        assert h.service.status().valid == (True,) * 6
    st = h.serial.decoder.stats
    assert st.rejected > 0 and st.ok > 0
    assert h.serial.decoder.buffered <= 128
    assert pushing(h)


class _VanishedPort:
    """What the kernel gives for an unplugged USB serial adapter: EIO on every call."""

    @property
    def in_waiting(self) -> int:
        raise OSError(5, "Input/output error")

    def read(self, n: int) -> bytes:
        raise OSError(5, "Input/output error")

    def close(self) -> None:
        pass


def test_serial_port_vanishes_and_returns(h: Harness, monkeypatch: pytest.MonkeyPatch) -> None:
    hold_depth_with_error(h)
    link = h.serial
    real_open = link._open
    gone = threading.Event()

    def open_or_fail() -> object:
        if gone.is_set():
            raise OSError(2, "No such file or directory (USB adapter unplugged)")
        return real_open()

    monkeypatch.setattr(link, "_open", open_or_fail)
    gone.set()
    assert link._port is not None
    link._port.close()
    link._port = _VanishedPort()  # type: ignore[assignment]  # the device is gone: EIO
    took = until(h, lambda: active(h, Failsafe.BOARD_LINK), 1.0)
    assert took <= 2 * CYCLE
    h.step()
    assert neutral(h)
    assert any("FAILSAFE board_link: serial port down" in t for t in texts(h))
    a0 = link.stats.reopen_attempts
    h.settle(3.0)
    assert 2 <= link.stats.reopen_attempts - a0 <= 4  # retried every 1 s
    assert neutral(h)
    gone.clear()  # plugged back in
    took = until(h, lambda: link.link_up, 1.1)
    assert took <= 1.0 + CYCLE
    took = until(h, lambda: not active(h, Failsafe.BOARD_LINK), 1.0)
    assert took <= 0.5 + 0.05
    assert any(t.startswith("failsafe board_link cleared") for t in texts(h))
    h.settle(0.3)
    assert h.service.status().valid == (True,) * 6 and pushing(h)


# ----------------------------------------------------------------------------- drivers, CAN

def test_driver_silent(h: Harness) -> None:
    hold_depth_with_error(h)
    h.drivers.faults.silent.add(6)
    took = until(h, lambda: active(h, Failsafe.DRIVER), 1.0)
    assert took <= 0.25 + 0.05 + CYCLE
    h.settle(0.1)
    speeds, armed = h.last_speeds()
    assert armed and speeds[5] == 0.0 and (np.abs(speeds[[4, 6, 7]]) > 0).any()
    assert any("FAILSAFE driver: T6 silent" in t for t in texts(h))
    h.drivers.faults.silent.clear()
    until(h, lambda: not active(h, Failsafe.DRIVER), 1.0)
    assert any(t.startswith("failsafe driver cleared") for t in texts(h))
    h.settle(0.3)
    assert abs(h.last_speeds()[0][5]) > 0  # T6 back in the allocation


def test_driver_fault(h: Harness) -> None:
    hold_depth_with_error(h)
    h.drivers.faults.hardware[7] = DriverFault.OVERTEMPERATURE
    took = until(h, lambda: active(h, Failsafe.DRIVER), 1.0)
    assert took <= 0.05 + 2 * CYCLE  # the next status frame reports it
    h.settle(0.1)
    speeds, armed = h.last_speeds()
    assert armed and speeds[6] == 0.0 and (np.abs(speeds[[4, 5, 7]]) > 0).any()
    assert any("FAILSAFE driver: T7 fault" in t for t in texts(h))
    # recovery once the cause is gone: the driver stays in FAULT until an ARM = 0 frame,
    # which the service never sends while armed (finding F4, test_findings.py); after a
    # disarm/arm by the pilot it is back
    del h.drivers.faults.hardware[7]
    h.drivers.gates[7].clear_fault(DriverFault.OVERTEMPERATURE)
    assert h.service.request_disarm()
    h.step(2)
    until(h, lambda: not active(h, Failsafe.DRIVER), 2.0)
    assert any(t.startswith("failsafe driver cleared") for t in texts(h))
    h.arm("depth_hold")
    h.truth.depth_m = 1.6
    h.settle(0.5)
    assert abs(h.last_speeds()[0][6]) > 0


def test_thruster_lost_is_reallocated_on_the_rest(h: Harness) -> None:
    """A lost thruster the service can see (its driver faulted or silent) leaves the
    allocation: pure heave without T5 is T6 = T7, T8 = 0 (no roll/pitch moment)."""
    hold_depth_with_error(h)
    h.drivers.faults.hardware[5] = DriverFault.STALL
    until(h, lambda: active(h, Failsafe.DRIVER), 1.0)
    h.settle(0.1)
    s = h.last_speeds()[0]
    # (up to the small roll/pitch corrections of the harness's noisy attitude)
    assert s[4] == 0.0 and s[5] > 0 and s[6] == pytest.approx(s[5], abs=2.0)
    assert abs(s[7]) <= 5.0


def test_can_send_errors(h: Harness) -> None:
    hold_depth_with_error(h)
    failing = threading.Event()
    h.can._bus = FaultyBus(h.can._bus, failing.is_set)
    n0 = len(h.commands)
    failing.set()
    took = until(h, lambda: active(h, Failsafe.CAN_SEND), 1.0)
    assert took <= 3 * CYCLE + CYCLE
    assert len(h.commands) == n0  # nothing reached the bus
    assert any(t.startswith("FAILSAFE can_send") for t in texts(h))
    h.settle(0.3)  # the drivers' 250 ms watchdog stops the motors
    assert all(g.state.name == "WATCHDOG" for g in h.drivers.gates.values())
    assert all(g.setpoint_rps(h.clock.t) == 0.0 for g in h.drivers.gates.values())
    failing.clear()
    until(h, lambda: not active(h, Failsafe.CAN_SEND), 1.0)
    assert any(t.startswith("failsafe can_send cleared") for t in texts(h))
    # the service runs the drivers' re-arm sequence (one disarmed cycle) and carries on
    until(h, lambda: all(g.state.name == "ARMED" for g in h.drivers.gates.values()), 1.0)
    h.settle(0.2)
    assert pushing(h) and h.last_speeds()[1]


# ----------------------------------------------------------------------------- vehicle level

def test_pilot_input_lost(h: Harness) -> None:
    h.arm("manual")
    h.service.set_pilot((1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    h.step(2)
    assert (h.last_speeds()[0][:2] > 10.0).all()
    took = until(h, lambda: (h.last_speeds()[0] == 0.0).all(), 1.0)
    assert 0.5 - 2 * CYCLE <= took <= 0.5 + 2 * CYCLE
    assert h.last_speeds()[1]  # still armed
    h.service.set_pilot((1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    h.step(2)
    assert (h.last_speeds()[0][:2] > 10.0).all()  # the next input is flown at once


def test_maximum_depth(h: Harness) -> None:
    h.truth.depth_m = 99.5
    h.settle(1.0)
    h.arm("depth_hold")
    h.truth.depth_m = 100.3
    took = until(h, lambda: active(h, Failsafe.MAX_DEPTH), 1.0)
    assert took <= SAMPLE_AGE + 0.15  # the depth filter's step response + 1 cycle
    h.step()
    assert (h.last_speeds()[0][4:] < 0.0).all()  # ascend
    assert any(t.startswith("FAILSAFE max_depth") for t in texts(h))
    h.truth.depth_m = 99.0
    until(h, lambda: not active(h, Failsafe.MAX_DEPTH), 2.0)
    assert any(t.startswith("failsafe max_depth cleared") for t in texts(h))


def test_loop_stalled_for_one_second() -> None:
    h = Harness(stall_timeout_s=0.1)
    sniff = can.Bus(interface="virtual", channel=h.cfg.can.channel)
    try:
        h.truth.depth_m = 2.0
        h.settle(1.0)
        hold_depth_with_error(h)
        h.service.start_watchdog()
        while sniff.recv(timeout=0.0) is not None:
            pass
        t_stall = time.time()
        time.sleep(1.0)  # the loop stalls: no cycle for 1 s
        first_neutral = None
        n_neutral = 0
        while (m := sniff.recv(timeout=0.0)) is not None:
            if m.arbitration_id in (0x100, 0x101):
                c = h.decoder.decode(m.arbitration_id, bytes(m.data))
                assert not c.armed and all(v == 0.0 for v in c.speeds_rps)  # type: ignore[union-attr]
                n_neutral += 1
                first_neutral = first_neutral or m.timestamp
        assert first_neutral is not None
        assert first_neutral - t_stall <= 0.1 + 0.025 + 0.05  # deadline + scheduling slack
        assert n_neutral >= 2 * 20  # kept sending (every stall_timeout/4) during the stall
        assert h.service.stall_events == 1
        assert any(t.startswith("FAILSAFE loop_stall") for t in [  # logged by the watchdog
            e.text for e in h.service.failsafes.events])
        h.settle(0.5)  # cycles resume: the drivers re-arm and the vehicle holds depth again
        assert pushing(h) and h.last_speeds()[1]
        assert_bus_clean(h)
    finally:
        sniff.shutdown()
        h.close()


# Rows run elsewhere (same assertions, with real processes):
# * killed with SIGKILL: tests/hil/test_processes.py (two processes in a network namespace;
#   the drivers' 250 ms command watchdog stops the motors in time);
# * SIGTERM / SIGINT: tests/service/test_cli.py (neutral commands sent first, exit 0);
# * ground-station heartbeat lost: tests/mavlink/test_gcs_failsafe.py (each loss action,
#   deadline timeout + 0.35 s) — and test_gcs_heartbeat_lost below as this matrix's row;
# * vehicle-level HIL runs with scripted faults: tests/hil/test_hil.py (sensor_loss,
#   thruster_failure scenarios) and tests/reliability/test_freeze.py (sensor freeze).


# --------------------------------------------------------- actuator supervision (issue #12)

def _states(h: Harness) -> list[DriverState]:
    return h.drivers.states()


def _all_armed(h: Harness) -> bool:
    return all(s is DriverState.ARMED for s in _states(h))


def test_arm_request_in_the_first_cycles() -> None:
    """The arming race: the arm is taken in the first cycle, while every driver is still in
    BOOT; each gets its own sequence (two disarmed cycles after its DISARMED status) and is
    ARMED within 1 s of the service saying armed, with no failsafe on the way."""
    h = Harness()
    try:
        h.truth.depth_m = 2.0
        fut = h.service.request_arm(VehicleMode.MANUAL)
        h.step()
        assert fut.result(timeout=1.0).accepted
        assert h.drivers.states() == [DriverState.BOOT] * 8
        took = until(h, lambda: _all_armed(h), 1.0)
        assert took <= 1.0
        figure("arm request in the first cycles: every driver ARMED", took, "after armed")
        # the service knows from their next status (50 ms) and allocates them
        until(h, lambda: h.service.drivers.all_armed(), 0.05 + 2 * CYCLE)
        h.step()
        assert h.service.drivers.available.all()
        assert not h.service.failsafes.counts[Failsafe.DRIVER]
        h.service.set_pilot((0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
        h.step(2)
        assert (h.last_speeds()[0][4:] > 1.0).all()  # and they are driven
        assert_bus_clean(h)
    finally:
        h.close()


def test_driver_reboot_while_armed(h: Harness) -> None:
    """A 300 ms brown-out of T6: silent → reallocated, failsafe named; back in BOOT, then
    its own disarm → arm sequence (the other drivers stay armed), ARMED and commanded
    again within 1 s of its power returning."""
    hold_depth_with_error(h)
    h.drivers.faults.powered_off.add(6)
    took = until(h, lambda: active(h, Failsafe.DRIVER), 1.0)
    assert took <= 0.25 + 0.05 + CYCLE
    figure("driver reboot: T6 named in the driver failsafe", took, "after its power went")
    assert any("FAILSAFE driver: T6 silent" in t for t in texts(h))
    h.step()
    speeds, _ = h.last_speeds()
    assert speeds[5] == 0.0 and (np.abs(speeds[[4, 6, 7]]) > 0).all()  # reallocated
    h.settle(0.3 - took)
    h.drivers.faults.powered_off.clear()  # power back: BOOT for up to 200 ms
    assert h.drivers.gates[6].state is DriverState.DISARMED  # (reset when power returns)
    h.step()
    assert h.drivers.gates[6].state is DriverState.BOOT
    others = [i for i in range(8) if i != 5]

    def back() -> bool:
        a = h.last_arm()
        return (h.drivers.gates[6].state is DriverState.ARMED and bool(a[5])
                and h.last_speeds()[0][5] != 0.0)  # fmt: skip

    took = until(h, lambda: (back() or assert_others_armed(h, others)) and back(), 1.0)
    assert took <= 1.0, took
    figure("driver reboot: T6 ARMED and commanded again", took, "after its power returned")
    assert any("T6 BOOT while armed (reset)" in t for t in texts(h))  # the restated failsafe
    until(h, lambda: not active(h, Failsafe.DRIVER), 1.0)
    assert h.drivers.resets[6] == 1


def assert_others_armed(h: Harness, others: list[int]) -> bool:
    """Meanwhile every other driver stays ARMED under its own ARM bit (returns False)."""
    arm = h.last_arm()
    assert all(arm[i] for i in others), arm
    assert all(_states(h)[i] is DriverState.ARMED for i in others)
    return False


def test_foreign_commander_while_disarmed(h: Harness) -> None:
    """Another node arms every driver at 20 rev/s with good checksums and the next counter:
    detected within 0.2 s, STATUSTEXT (the failsafe event), arming refused while it lasts."""
    events: list[object] = []
    h.service.event_hooks.append(events.append)
    h.rogue = RogueCommander(h.driver_bus, h.drivers, 20.0)
    took = until(h, lambda: active(h, Failsafe.FOREIGN_COMMANDER), 1.0)
    assert took <= 0.2, took
    figure("foreign commander (disarmed): detected", took, "after its first frame")
    text = next(t for t in texts(h) if t.startswith("FAILSAFE foreign_commander"))
    assert "another commander on the bus" in text and "arming refused" in text
    assert any(getattr(e, "text", "") == text for e in events)  # → STATUSTEXT (bridge hook)
    h.settle(0.3)
    fut = h.service.request_arm(VehicleMode.MANUAL)
    h.step()
    res = fut.result(timeout=1.0)
    assert not res.accepted and "foreign_commander" in res.reason
    h.rogue = None
    # its frames gone, our STANDBY heartbeat and ARM = 0 frames stop the drivers
    until(h, lambda: not any(s is DriverState.ARMED for s in _states(h)), 0.5)
    until(h, lambda: not active(h, Failsafe.FOREIGN_COMMANDER), 2.0)
    h.arm("manual")


def test_foreign_commander_while_armed_disarms(h: Harness) -> None:
    hold_depth_with_error(h)
    h.rogue = RogueCommander(h.driver_bus, h.drivers, 20.0)
    took = until(h, lambda: not h.service.modes.armed, 1.0)
    assert took <= 0.2
    figure("foreign commander (armed): disarmed", took, "after its first frame")
    assert active(h, Failsafe.FOREIGN_COMMANDER)
    h.rogue = None
    until(h, lambda: not active(h, Failsafe.FOREIGN_COMMANDER), 2.0)


def test_impersonated_status(h: Harness) -> None:
    """T6 is silent and another node replays its last status frame every 50 ms: the repeated
    COUNTER does not count, T6 is silent within 0.5 s and out of the allocation."""
    hold_depth_with_error(h)
    h.drivers.faults.spoofed.add(6)
    took = until(h, lambda: bool(h.service.drivers.silent[5]), 1.0)
    assert took <= 0.5, took
    figure("impersonated status: T6 counted silent", took, "after its real status stopped")
    assert active(h, Failsafe.DRIVER) and any("T6 silent" in t for t in texts(h))
    assert h.service.drivers.statuses_rejected > 0
    h.step()
    assert h.last_speeds()[0][5] == 0.0
    h.drivers.faults.spoofed.clear()
    until(h, lambda: not active(h, Failsafe.DRIVER), 2.0)
    h.settle(0.2)
    assert abs(h.last_speeds()[0][5]) > 0


def test_rotor_jammed_without_a_fault_bit_is_a_speed_fault(h: Harness) -> None:
    """The rotor does not follow its command and the driver reports no fault: beyond the
    model's band for driver_speed_fault_after_s (0.2 s) it is a speed fault, stopped and
    reallocated."""
    h.arm("depth_hold")
    h.truth.depth_m = 1.5  # 50 cm above the held depth: the vertical thrusters push hard
    h.settle(0.5)
    assert (np.abs(h.last_speeds()[0][4:]) > 8.0).all()
    h.drivers.faults.jammed.add(6)
    took = until(h, lambda: active(h, Failsafe.DRIVER), 1.0)
    assert took <= 0.05 + 0.2 + 2 * CYCLE, took  # the next status, then 0.2 s of them
    figure("jammed rotor: speed fault", took, "after the rotor stopped")
    assert any("FAILSAFE driver: T6 speed 0.0 rev/s" in t for t in texts(h))
    h.step()
    assert h.last_speeds()[0][5] == 0.0 and not h.last_arm()[5]
    h.drivers.faults.jammed.clear()
    until(h, lambda: bool(h.last_arm()[5]) and h.last_speeds()[0][5] != 0.0, 3.0)


# ------------------------------------------------------------ board resets, clock jumps

def _record_sample_times(h: Harness, monkeypatch: pytest.MonkeyPatch) -> list[tuple[float, float]]:
    """(time the estimator was given, harness time the board measured it) of every attitude
    and pressure sample."""
    from firmware_iface.board_protocol import MessageType

    got: list[tuple[float, float]] = []
    bi = h.service.board_input
    real = bi.on_arrays
    kinds = (int(MessageType.ATTITUDE), int(MessageType.PRESSURE))

    def on_arrays(host_t: float, n: int, header: np.ndarray, fields: np.ndarray) -> None:
        real(host_t, n, header, fields)
        for k, t in enumerate(bi.sample_times.tolist()):
            if int(header[k, 0]) in kinds and not math.isnan(t):  # fused at t
                got.append((t, h.board.measured[int(header[k, 2])]))

    monkeypatch.setattr(bi, "on_arrays", on_arrays)
    return got


#: A sample is mis-timed beyond this (s): the board's 1 µs stamp, plus the mapper's allowed
#: drift (200 ppm) over the 50 ms a loaded machine may hold the frames with the smallest
#: latency back (3 µs seen). A frame mapped on a wrong mapping is off by milliseconds or more.
MISTIMED_S = 1e-6 + 200e-6 * 0.05


def _all_valid(h: Harness) -> bool:
    return h.service.status().valid == (True,) * 6


def test_board_reset(h: Harness, monkeypatch: pytest.MonkeyPatch) -> None:
    """A 300 ms board brown-out: the board comes back with seq 0 and its clock near 0. The
    clock mapping re-syncs (one frame dropped, none mis-timed), every stream is valid
    again within 1 s of good frames returning and control resumes."""
    hold_depth_with_error(h)
    got = _record_sample_times(h, monkeypatch)
    for k in h.truth.send:
        h.truth.send[k] = False
    h.settle(0.3)
    assert active(h, Failsafe.DEPTH)  # neutral meanwhile
    h.board.reset(h.clock.t)
    for k in h.truth.send:
        h.truth.send[k] = True
    clock = h.service.board_input.clock
    d0, r0 = clock.dropped, clock.resyncs
    took = until(h, lambda: _all_valid(h), 1.5)
    assert took <= 1.0, took
    figure("board reset: every stream valid", took, "after good frames returned")
    assert clock.resyncs == r0 + 1 and clock.dropped == d0 + 1
    took = until(h, lambda: not h.service.failsafes.any_active and pushing(h), 1.5)
    assert took <= 1.0, took  # control resumed (clear_after_s 0.5 s)
    figure("board reset: control resumed, failsafes cleared", took, "later")
    assert got and max(abs(t - true) for t, true in got) <= MISTIMED_S  # none mis-timed


def test_board_clock_jumps(h: Harness, monkeypatch: pytest.MonkeyPatch) -> None:
    """One frame stamped 600 s in the future: dropped, the mapping stays. The clock then
    jumps 600 s forward for good, and back: each re-syncs after one dropped frame. No
    stream goes stale, no sample is mis-timed."""
    from firmware_iface.board_protocol import Attitude

    hold_depth_with_error(h)
    got = _record_sample_times(h, monkeypatch)
    clock = h.service.board_input.clock
    d0, r0 = clock.dropped, clock.resyncs
    h.board.clock_jump_s = 600.0
    h.board.send(Attitude(0.0, 0.0), h.clock.t)  # one frame, 600 s ahead
    h.board.clock_jump_s = 0.0
    h.settle(0.5)
    assert (clock.dropped, clock.resyncs) == (d0 + 1, r0)
    h.board.clock_jump_s = 600.0  # for good
    h.settle(0.5)
    assert (clock.dropped, clock.resyncs) == (d0 + 2, r0 + 1)
    h.board.clock_jump_s = -1000.0  # and back past where it was
    h.settle(0.5)
    assert (clock.dropped, clock.resyncs) == (d0 + 3, r0 + 2)
    assert not h.service.failsafes.counts[Failsafe.DEPTH]
    assert not h.service.failsafes.counts[Failsafe.ATTITUDE]
    assert _all_valid(h) and pushing(h)
    assert got and max(abs(t - true) for t, true in got) <= MISTIMED_S


# ------------------------------------------------------------------ surface pressure

def _arm(h: Harness, mode: VehicleMode) -> object:
    fut = h.service.request_arm(mode)
    h.step()
    return fut.result(timeout=1.0)


def test_arming_without_surface_pressure_is_refused_with_the_reason() -> None:
    """No depth-controlling mode before the surface pressure is known: refused with the
    reason until the capture at the surface succeeded (2 s), MANUAL meanwhile allowed."""
    h = Harness(capture_surface_pressure=True)
    try:
        h.settle(0.5)
        res = _arm(h, VehicleMode.DEPTH_HOLD)
        assert not res.accepted  # type: ignore[attr-defined]
        assert "surface pressure not known (being captured" in res.reason  # type: ignore[attr-defined]
        assert any("arming refused: DEPTH_HOLD: surface pressure not known" in t
                   for t in texts(h))  # an event: the STATUSTEXT  # fmt: skip
        assert not _arm(h, VehicleMode.TRACK).accepted  # type: ignore[attr-defined]
        until(h, lambda: h.service.surface_known, 2.0)
        assert _arm(h, VehicleMode.DEPTH_HOLD).accepted  # type: ignore[attr-defined]
    finally:
        h.close()


def test_no_capture_at_depth_and_no_silent_fallback() -> None:
    h = Harness(capture_surface_pressure=True)
    try:
        h.truth.depth_m = 1.0  # started at 1 m: 111 kPa is no surface pressure
        h.settle(4.5)
        assert not h.service.surface_known
        res = _arm(h, VehicleMode.DEPTH_HOLD)
        assert not res.accepted and "not plausible" in res.reason  # type: ignore[attr-defined]
        assert _arm(h, VehicleMode.MANUAL).accepted  # type: ignore[attr-defined]
        h.service.request_disarm()
        h.truth.depth_m = 0.0
        h.settle(3.0)  # back at the surface, but it has been armed: no capture now
        assert not h.service.surface_known
        res = _arm(h, VehicleMode.DEPTH_HOLD)
        assert not res.accepted  # type: ignore[attr-defined]
        assert "not captured before the first arming" in res.reason  # type: ignore[attr-defined]
    finally:
        h.close()
