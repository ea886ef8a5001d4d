"""The telemetry schedule on a stepped clock: each message exactly at its interval, as
configured, as a ground station asks (REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL), never
in bursts. Deterministic: no wall clock, so the intervals are checked exactly."""

from __future__ import annotations

import itertools
import math

import pytest

from controller.config.gcs import MavlinkConfig
from controller.gcs.telemetry import PERIODIC, STREAM_GROUPS, Schedule
from tests.mavlink.gcs import M

ATT, HB, HUD = M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_VFR_HUD
HOME, NAMED = M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT


def defaults(cfg: MavlinkConfig | None = None) -> dict[int, float]:
    cfg = cfg or MavlinkConfig()
    return {p.msg_id: getattr(cfg, p.rate_key) for p in PERIODIC if p.rate_key}


def run(s: Schedule, t0: float, seconds: float, step: float = 0.001) -> dict[int, list[float]]:
    """Step the clock by ``step`` and record when each message was due."""
    times: dict[int, list[float]] = {}
    n = round(seconds / step)
    for k in range(n):
        t = t0 + k * step
        for msg_id in s.due(t):
            times.setdefault(msg_id, []).append(t)
    return times


def test_every_message_at_its_configured_interval() -> None:
    cfg = MavlinkConfig()
    s = Schedule(defaults(cfg), 0.0)
    times = run(s, 0.0, 10.0)
    for p in PERIODIC:
        hz = getattr(cfg, p.rate_key) if p.rate_key else 0.0
        got = times.get(p.msg_id, [])
        if hz == 0.0:
            assert got == [], p.name
            continue
        assert abs(len(got) - hz * 10.0) <= 1, (p.name, len(got), hz)
        gaps = [b - a for a, b in itertools.pairwise(got)]
        assert all(abs(g - 1.0 / hz) < 0.0011 for g in gaps), p.name  # the 1 ms step
        assert s.interval_us(p.msg_id) == round(1e6 / hz)


def test_a_data_stream_request_sets_its_group_as_ardusub() -> None:
    s = Schedule(defaults(), 0.0)
    changed = s.set_stream(M.MAV_DATA_STREAM_EXTRA1, 20.0, 0.0)  # QGC's ArduSub plugin: 20 Hz
    assert changed == ["ATTITUDE"]
    s.set_stream(M.MAV_DATA_STREAM_POSITION, 3.0, 0.0)
    times = run(s, 0.0, 5.0)
    assert abs(len(times[ATT]) - 100) <= 1
    assert abs(len(times[M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]) - 15) <= 1
    assert abs(len(times[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED]) - 15) <= 1
    assert abs(len(times[HUD]) - 20) <= 1  # EXTRA2 untouched: 4 Hz
    # stop (rate 0), and ALL at 4 Hz (MAVProxy's streamrate); HEARTBEAT is in no group
    s.set_stream(M.MAV_DATA_STREAM_EXTRA1, 0.0, 5.0)
    assert s.interval_us(ATT) == -1
    s.set_stream(M.MAV_DATA_STREAM_ALL, 4.0, 5.0)
    times = run(s, 5.0, 5.0)
    for p in PERIODIC:
        if p.group in STREAM_GROUPS:
            assert abs(len(times[p.msg_id]) - 20) <= 1, p.name
    assert abs(len(times[HB]) - 5) <= 1


def test_a_repeated_request_does_not_reset_the_schedule() -> None:
    s = Schedule(defaults(), 0.0)
    s.set_stream(M.MAV_DATA_STREAM_ALL, 4.0, 0.0)
    times: list[float] = []
    for k in range(5000):
        t = k * 0.001
        if k % 100 == 0:
            s.set_stream(M.MAV_DATA_STREAM_ALL, 4.0, t)  # every 0.1 s: no extra sends
        times += [t for i in s.due(t) if i == ATT]
    assert abs(len(times) - 20) <= 1


def test_set_message_interval_and_its_bounds() -> None:
    s = Schedule(defaults(), 0.0)
    assert s.set_interval(ATT, 50_000, 0.0) is None  # 20 Hz
    assert s.interval_us(ATT) == 50_000
    assert s.set_interval(HOME, 1_000_000, 0.0) is None  # on request only by default
    times = run(s, 0.0, 3.0)
    assert abs(len(times[ATT]) - 60) <= 1 and abs(len(times[HOME]) - 3) <= 1
    assert s.set_interval(ATT, -1, 3.0) is None and s.interval_us(ATT) == -1
    assert s.set_interval(ATT, 0, 3.0) is None and s.interval_us(ATT) == 100_000  # default
    assert "cannot be turned off" in (s.set_interval(HB, -1, 3.0) or "")
    assert "at most 50 Hz" in (s.set_interval(ATT, 1000, 3.0) or "")  # 1 kHz refused
    assert "at most 20 Hz" in (s.set_interval(NAMED, 10_000, 3.0) or "")
    assert "not one this vehicle sends" in (s.set_interval(9999, 100_000, 3.0) or "")
    assert s.interval_us(ATT) == 100_000  # refusals change nothing


def test_no_burst_after_a_late_wake_up() -> None:
    s = Schedule(defaults(), 0.0)
    assert ATT in s.due(0.0)  # 10 Hz
    assert ATT not in s.due(0.05)
    assert ATT in s.due(1.0)  # woke 0.9 s late: one ATTITUDE, not nine
    assert ATT not in s.due(1.0001)
    assert ATT not in s.due(1.0999)
    assert ATT in s.due(1.1)  # and the next one interval after the late one
    assert s.next_due() <= 1.2 and math.isfinite(s.next_due())


@pytest.mark.parametrize("rate", [0.0, 1.0, 50.0, 1000.0])
def test_stream_rates_are_bounded_per_message(rate: float) -> None:
    s = Schedule(defaults(), 0.0)
    s.set_stream(M.MAV_DATA_STREAM_ALL, rate, 0.0)
    for p in PERIODIC:
        if p.group is not None:
            assert s.rate_hz(p.msg_id) == min(rate, p.max_hz), p.name
