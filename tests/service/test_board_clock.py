"""The board clock mapping (controller/estimation/board_input.py, docs/protocol.md §1.11):
board resets, clock jumps, backlogs and old position fixes, frame by frame (sans-I/O)."""

from __future__ import annotations

import math

from controller.estimation.board_input import BoardClockMapper, ClockEvent

US = 1_000_000


def feed(m: BoardClockMapper, frames: list[tuple[float, float, int]]) -> list[float]:
    """(board time s, host rx s, seq) → mapped times (NaN: dropped)."""
    return [m.host_time(round(b * US) & 0xFFFFFFFF, h, seq) for b, h, seq in frames]


def stream(t0: float, n: int, b0: float, seq0: int, latency: float = 0.002,
           dt: float = 0.01) -> list[tuple[float, float, int]]:  # fmt: skip
    return [(b0 + k * dt, t0 + k * dt + latency, (seq0 + k) & 0xFFFF) for k in range(n)]


def test_steady_stream_maps_to_the_measurement_instant() -> None:
    m = BoardClockMapper()
    out = feed(m, stream(100.0, 200, 5.0, 7))
    assert all(abs(t - (100.0 + k * 0.01)) <= 0.0021 for k, t in enumerate(out))
    assert m.resyncs == 0 and m.dropped == 0


def test_a_backlog_after_a_host_stall_is_old_not_a_jump() -> None:
    """The service stalls 1 s, then reads 1 s of buffered frames in one poll: each keeps its
    own measurement time."""
    m = BoardClockMapper()
    feed(m, stream(100.0, 100, 5.0, 0))
    backlog = [(6.0 + k * 0.01, 102.0, 100 + k) for k in range(100)]
    out = feed(m, backlog)
    assert m.resyncs == 0 and m.dropped == 0
    assert all(abs(t - (101.0 + k * 0.01)) <= 0.003 for k, t in enumerate(out))


def test_an_old_position_fix_is_no_break() -> None:
    m = BoardClockMapper()
    feed(m, stream(100.0, 100, 5.0, 0))
    t = m.host_time(round(4.0 * US), 101.0, 100, timing=False)  # valid 1 s before
    assert abs(t - 99.0) < 0.003 and m.dropped == 0


def test_a_board_reset_drops_one_frame_and_re_syncs() -> None:
    m = BoardClockMapper()
    feed(m, stream(100.0, 100, 3000.0, 40000))
    out = feed(m, stream(101.3, 50, 0.001, 0))  # brown-out 0.3 s; clock and seq restart
    assert math.isnan(out[0]) and not any(math.isnan(t) for t in out[1:])
    assert m.resyncs == 1 and m.dropped == 1 and m.last_resync is ClockEvent.SEQ_RESTART
    assert all(abs(t - (101.3 + k * 0.01)) <= 0.0021 for k, t in enumerate(out) if k)


def test_a_reset_soon_after_power_up_is_seen_by_the_seq() -> None:
    """Up 0.3 s, reset: the clock goes back by less than the jump bound; seq restarts."""
    m = BoardClockMapper()
    feed(m, stream(100.0, 30, 0.0, 0))
    out = feed(m, stream(100.5, 20, 0.01, 0))
    assert math.isnan(out[0]) and m.resyncs == 1 and m.last_resync is ClockEvent.SEQ_RESTART
    assert all(abs(t - (100.5 + k * 0.01)) <= 0.0021 for k, t in enumerate(out) if k)


def test_a_lone_frame_from_the_future_is_dropped_and_the_mapping_stays() -> None:
    m = BoardClockMapper()
    feed(m, stream(100.0, 50, 5.0, 0))
    assert math.isnan(m.host_time(round(605.5 * US), 100.5 + 0.002, 50))
    out = feed(m, stream(100.51, 20, 5.51, 51))
    assert not any(math.isnan(t) for t in out) and m.resyncs == 0 and m.dropped == 1
    assert abs(out[0] - 100.51) <= 0.0021


def test_the_clock_running_back_for_good_re_syncs() -> None:
    m = BoardClockMapper()
    feed(m, stream(100.0, 50, 500.0, 0))
    out = feed(m, stream(100.5, 50, 400.0, 50))
    assert math.isnan(out[0]) and m.resyncs == 1 and m.last_resync is ClockEvent.BACKWARDS
    assert all(abs(t - (100.5 + k * 0.01)) <= 0.0021 for k, t in enumerate(out) if k)


def test_a_mapping_left_behind_is_caught_up_by_the_late_window() -> None:
    """The board clock stops for 0.8 s and runs on (seq continuous, never going back): no
    frame breaks the mapping, but a whole window of frames 0.8 s late moves it forward."""
    m = BoardClockMapper(jump_s=0.5)
    feed(m, stream(100.0, 50, 10.0, 0))
    feed(m, [(10.49, 100.5 + k * 0.01, 50 + k) for k in range(80)])  # stuck clock
    out = feed(m, stream(101.3, 300, 10.5, 130))
    assert m.resyncs >= 1 and m.last_resync is ClockEvent.LATE and m.dropped == 0
    assert abs(out[-1] - (101.3 + 299 * 0.01)) <= 0.0021  # within 3 s (2 windows)
    steady = BoardClockMapper()
    feed(steady, stream(100.0, 1000, 10.0, 0, latency=0.09))  # a slow but steady link
    assert steady.resyncs == 0
