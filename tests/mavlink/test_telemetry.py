"""Telemetry a ground station sees, at its rates, with the values of the loop."""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable

import pytest

from hil_sim.harness import P_SURFACE, RHO_G
from tests.mavlink.conftest import TEST_RATES, Rig
from tests.mavlink.gcs import M

#: message type → its rate key in TEST_RATES
RATE_OF = {
    "HEARTBEAT": "heartbeat_hz", "ATTITUDE": "attitude_hz",
    "SCALED_PRESSURE": "scaled_pressure_hz", "LOCAL_POSITION_NED": "local_position_hz",
    "VFR_HUD": "vfr_hud_hz", "SYS_STATUS": "sys_status_hz",
    "SERVO_OUTPUT_RAW": "servo_output_hz", "GLOBAL_POSITION_INT": "global_position_hz",
    "ALTITUDE": "altitude_hz", "SYSTEM_TIME": "system_time_hz", "BATTERY_STATUS": "battery_hz",
}  # fmt: skip


def test_every_message_at_its_interval(rig: Rig) -> None:
    """The bridge's own schedule holds each configured interval (MESSAGE_INTERVAL, its
    answer to GET_MESSAGE_INTERVAL), and every message arrives, never more often than its
    interval allows.

    Nothing here is timed on the wall clock: on a loaded machine a late wake-up of the
    bridge or of the GCS's thread delays messages and bunches their arrivals, so a count
    per second is no measure of the schedule. That the schedule sends each message at
    exactly its interval, with no catch-up bursts, is checked on a stepped clock
    (test_schedule.py). Here the count per type has only an upper bound, which no load
    can break: the schedule's due times are one interval apart and a late message never
    makes the next one early, so a window of ``dt`` holds at most ``dt × rate + 2``.
    """
    rig.h.truth.roll = 0.1
    for typ, key in RATE_OF.items():
        since = time.monotonic()
        msg_id = getattr(M, f"MAVLINK_MSG_ID_{typ}")
        assert rig.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id).result == M.MAV_RESULT_ACCEPTED
        mi = rig.wait_for("MESSAGE_INTERVAL", since, lambda m, i=msg_id: m.message_id == i)
        assert mi.interval_us == round(1e6 / TEST_RATES[key]), typ
    t0 = time.monotonic()
    rig.run(2.0)
    dt = time.monotonic() - t0 + 0.5  # + what was sent before t0 and arrived after it
    counts = Counter(m.get_type() for t, m in rig.gcs.received if t >= t0)
    for typ, key in RATE_OF.items():
        assert 1 <= counts[typ] <= dt * TEST_RATES[key] + 2, (typ, counts[typ])
    names = Counter(m.name for m in rig.gcs.messages("NAMED_VALUE_FLOAT", t0))
    for name in ("s_z", "fhat_z", "ghat_z", "sig_z", "tau_z", "s_pitch", "sig_yaw",
                 "PilotGain", "InputHold"):  # fmt: skip
        assert 1 <= names[name] <= dt * TEST_RATES["named_value_hz"] + 2, (name, names[name])
    assert "int_z" not in names  # RAFSMC has no integral term
    assert all(len(n) <= 10 for n in names)
    # disarmed: no target is shown
    assert counts["POSITION_TARGET_LOCAL_NED"] == 0


def test_heartbeat_says_ardusub_submarine_standby(rig: Rig) -> None:
    rig.run(0.5)
    hb = rig.gcs.messages("HEARTBEAT")[-1]
    assert hb.type == M.MAV_TYPE_SUBMARINE
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 19  # MANUAL: what arming enters
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert rig.gcs.conn.WIRE_PROTOCOL_VERSION == "2.0"


def test_values_follow_the_vehicle(rig: Rig) -> None:
    rig.h.truth.roll = 0.1
    rig.h.truth.pitch = -0.05
    rig.h.truth.heading = 1.0
    rig.h.truth.depth_m = 3.0
    rig.run(1.5)
    since = time.monotonic()
    rig.run(0.6)
    att = rig.gcs.messages("ATTITUDE", since)[-1]
    assert att.roll == pytest.approx(0.1, abs=0.01)
    assert att.pitch == pytest.approx(-0.05, abs=0.01)
    assert att.yaw == pytest.approx(1.0, abs=0.02)
    sp = rig.gcs.messages("SCALED_PRESSURE", since)[-1]
    assert sp.press_abs == pytest.approx((P_SURFACE + RHO_G * 3.0) / 100.0, rel=1e-4)
    assert sp.temperature == 1200  # 12 °C in cdegC
    hud = rig.gcs.messages("VFR_HUD", since)[-1]
    assert hud.alt == pytest.approx(-3.0, abs=0.05)
    assert hud.heading == round(math.degrees(1.0))
    lp = rig.gcs.messages("LOCAL_POSITION_NED", since)[-1]
    assert lp.z == pytest.approx(3.0, abs=0.05)
    servo = rig.gcs.messages("SERVO_OUTPUT_RAW", since)[-1]
    assert [getattr(servo, f"servo{i}_raw") for i in range(1, 9)] == [1500] * 8


def test_sys_status_health_follows_the_sources(rig: Rig) -> None:
    rig.run(0.6)
    baro, mag = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, M.MAV_SYS_STATUS_SENSOR_3D_MAG
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    # the pre-arm bit also says the loop is running: a loaded machine that stops this test's
    # thread (the loop's pacer) for stale_after_s clears it, rightly (CI saw a 0.57-s stop).
    # So the first report with it set, within 3 s; the other bits are read from that report
    st = rig.wait_for("SYS_STATUS", time.monotonic(),
                      lambda m: bool(m.onboard_control_sensors_health & prearm))  # fmt: skip
    for bit in (baro, mag, M.MAV_SYS_STATUS_SENSOR_3D_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, prearm):  # fmt: skip
        assert st.onboard_control_sensors_present & bit
        assert st.onboard_control_sensors_health & bit
    assert st.voltage_battery > 0  # the drivers' supply
    rig.h.truth.send["heading"] = False  # compass lost: MAG unhealthy, yaw NaN, failsafe
    rig.until(lambda: rig.svc.failsafes.active, 5.0, "heading failsafe")
    since = time.monotonic()
    rig.run(0.8)
    st = rig.gcs.messages("SYS_STATUS", since)[-1]
    assert not st.onboard_control_sensors_health & mag
    assert st.onboard_control_sensors_health & baro
    att = rig.gcs.messages("ATTITUDE", since)[-1]
    assert math.isnan(att.yaw) and math.isfinite(att.roll)
    hb = rig.gcs.messages("HEARTBEAT", since)[-1]
    assert hb.system_status == M.MAV_STATE_CRITICAL  # a failsafe is active
    assert any("FAILSAFE heading" in t for t in rig.gcs.texts())


def test_a_stalled_loop_is_reported_and_state_messages_stop(make_rig: Callable[..., Rig]) -> None:
    rig: Rig = make_rig(stale_after_s=0.3)
    rig.run(0.5)
    stop = time.monotonic()
    time.sleep(1.2)  # the loop does not run
    hbs = [m for t, m in rig.gcs.stamped("HEARTBEAT", stop) if t > stop + 0.45]
    assert hbs and all(m.system_status == M.MAV_STATE_EMERGENCY for m in hbs)
    late_att = [t for t, _ in rig.gcs.stamped("ATTITUDE", stop + 0.45)]
    assert not late_att  # a stale attitude is not shown as current
    assert any("stalled" in t for t in rig.gcs.texts(stop))
    resumed = time.monotonic()
    rig.run(0.8)
    assert rig.gcs.messages("HEARTBEAT", resumed)[-1].system_status == M.MAV_STATE_STANDBY
    assert rig.gcs.messages("ATTITUDE", resumed)


def test_the_hook_costs_the_loop_little(rig: Rig) -> None:
    # 2 s of the loop's time (400 cycles at 200 Hz), however long a loaded machine takes
    calls0 = rig.bridge.hook_stats.calls
    rig.until(lambda: rig.bridge.hook_stats.calls >= calls0 + 400, 15.0, "400 hook calls")
    st = rig.bridge.hook_stats
    assert st.copies >= 0.5 * 2.0 * 2 * max(TEST_RATES.values()), st
    # loose: measured p50 ≈ 2.4 µs; the mean is over every call, and one preemption of the
    # loop's thread inside a call (a loaded machine) weighs on it: only a gross bound
    assert st.p50_us < 20.0 and st.mean_us < 500.0, st
    # measured alone, the copy itself
    port = rig.bridge.port
    assert port is not None
    port.copy_period_s = 0.0
    n = 2000
    t0 = time.perf_counter()
    for i in range(n):
        port.on_cycle(1e6 + i)
    per_call_us = (time.perf_counter() - t0) / n * 1e6
    assert per_call_us < 50.0, per_call_us


def test_the_hook_never_waits_for_the_bridge(rig: Rig) -> None:
    """While the bridge holds the snapshot lock, the hook skips its copy."""
    b = rig.bridge
    port = b.port
    assert port is not None
    port.copy_period_s = 0.0
    before = b.hook_stats
    with port.shared.lock:
        t0 = time.perf_counter()
        port.on_cycle(1e7)
        took = time.perf_counter() - t0
    after = b.hook_stats
    assert after.skipped == before.skipped + 1 and after.copies == before.copies
    assert took < 0.01
