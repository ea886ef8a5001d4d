"""The sensor board's frames as the estimator's inputs: each stamped on the host's clock.

The board stamps every frame with its own microsecond clock (docs/protocol.md §1); the
:class:`BoardClockMapper` maps it onto the host's monotonic clock so that a frame's time is
when it was *measured*, not when it arrived. :class:`BoardInput` hands each message to the
matching ``StateEstimator.on_*`` method and keeps the board's last status.
"""

from __future__ import annotations

import math

from controller.estimation.estimator import StateEstimator
from controller.kinematics import wrap_to_pi
from firmware_iface.board_protocol import (
    Accel,
    AngularRate,
    Attitude,
    BoardFrame,
    BoardStatus,
    BoardTimeUnwrapper,
    Heading,
    PositionFix,
    Pressure,
)

__all__ = ["BoardClockMapper", "BoardInput"]


class BoardClockMapper:
    """Board time (µs, wrapping) → host time (s): offset = the smallest host − board seen.

    The smallest observed delay is the transport's fixed latency; it is allowed to grow
    by ``drift_ppm`` so that a board clock slower than the host is followed.
    """

    def __init__(self, drift_ppm: float = 200.0) -> None:
        self._unwrap = BoardTimeUnwrapper()
        self._offset = math.inf
        self._last_host = -math.inf
        self._drift = drift_ppm * 1e-6

    def host_time(self, board_time_us: int, host_rx_s: float) -> float:
        b = self._unwrap.unwrap(board_time_us) * 1e-6
        if math.isfinite(self._last_host):
            self._offset += self._drift * max(0.0, host_rx_s - self._last_host)
        self._last_host = host_rx_s
        off = host_rx_s - b
        if off < self._offset:
            self._offset = off
        return min(b + self._offset, host_rx_s)


class BoardInput:
    """Board frames → :class:`StateEstimator` inputs, on the host clock."""

    def __init__(self, estimator: StateEstimator) -> None:
        self.estimator = estimator
        self.clock = BoardClockMapper()
        self.status: BoardStatus | None = None  # the board's last BOARD_STATUS
        self.last_frame_t = -math.inf  # host time of the last valid frame (s)

    def on_frame(self, host_t: float, frame: BoardFrame) -> None:
        """One decoded frame received at host time ``host_t`` (s)."""
        t = self.clock.host_time(frame.board_time_us, host_t)
        m = frame.message
        est = self.estimator
        if isinstance(m, Attitude):
            est.on_attitude(t, m.roll_rad, m.pitch_rad)
        elif isinstance(m, Heading):
            est.on_heading(t, wrap_to_pi(m.heading_rad))
        elif isinstance(m, Accel):
            est.on_accel(t, m.fx_mps2, m.fy_mps2, m.fz_mps2)
        elif isinstance(m, Pressure):
            est.on_pressure(t, m.pressure_Pa, m.temperature_C)
        elif isinstance(m, AngularRate):
            est.on_angular_rate(t, m.p_radps, m.q_radps, m.r_radps)
        elif isinstance(m, PositionFix):
            est.on_position(t, m.x_m, m.y_m)
        elif isinstance(m, BoardStatus):
            self.status = m
        self.last_frame_t = host_t
