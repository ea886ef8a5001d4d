"""The sensor board's frames as the estimator's inputs: each stamped on the host's clock.

The board stamps every frame with its own microsecond clock (docs/protocol.md §1); the
:class:`BoardClockMapper` maps it onto the host's monotonic clock so that a frame's time is
when it was *measured*, not when it arrived. :class:`BoardInput` hands each sample to the
estimator's kernel for its sensor and keeps the board's last status.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt

from controller.estimation.clock_nb import (
    SEQ_BACK_TOLERANCE,
    ClockEvent,
    CompiledClockMapper,
    board_frames_nb,
    board_sample_nb,
)
from controller.estimation.estimator import StateEstimator
from controller.estimation.kernels import (
    K_ACCEL,
    K_ATTITUDE,
    K_HEADING,
    K_POSITION,
    K_PRESSURE,
    K_RATES,
)
from firmware_iface.board_protocol import (
    Accel,
    AngularRate,
    Attitude,
    BoardFrame,
    BoardStatus,
    BoardTimeUnwrapper,
    Heading,
    MessageType,
    PositionFix,
    Pressure,
    message_from_fields,
)

__all__ = ["SEQ_BACK_TOLERANCE", "BoardClockMapper", "BoardInput", "ClockEvent"]

log = logging.getLogger("rov.estimation")

_T_STATUS = int(MessageType.BOARD_STATUS)


class BoardClockMapper:
    """Board time (µs, wrapping) → host time (s): offset = the smallest host − board seen.

    The smallest observed delay is the transport's fixed latency; it is allowed to grow
    by ``drift_ppm`` so that a board clock slower than the host is followed.

    Resets and jumps (docs/protocol.md §1.11): a frame whose ``seq`` went back, whose board
    time went back by more than ``jump_s`` against the newest one, or that maps more than
    ``jump_s`` into the future, breaks the mapping. It is dropped (:meth:`host_time`
    returns NaN) and becomes a *candidate* mapping: if the next timing frame fits the old
    mapping, the odd frame was an outlier and the old mapping stays; if it fits the
    candidate, the mapping is re-synced on the two (both fit: the one it is less late on);
    if neither, it is the next candidate (dropped too). So one frame is dropped per break,
    and no frame is ever mapped with a mapping it does not fit. A whole ``window_s`` of
    frames later than ``late_s`` (a step back no check above saw: the protocol has none
    without a reset) moves the mapping forward by the smallest lateness, window after
    window.

    Position fixes (``timing=False``) are stamped with the instant the fix is valid for,
    which may be long before they are sent: they neither test nor move the mapping.
    """

    def __init__(self, drift_ppm: float = 200.0, jump_s: float = 0.5, late_s: float = 0.1,
                 window_s: float = 1.0) -> None:  # fmt: skip
        self._unwrap = BoardTimeUnwrapper()
        self._offset = math.inf
        self._last_host = -math.inf
        self._drift = drift_ppm * 1e-6
        self.jump_s = jump_s
        self.late_s = late_s  # below the streams' timeouts (0.2 s): a late mapping makes them stale
        self.window_s = window_s
        self._b_hw = -math.inf  # newest board time (s) of a timing frame on this mapping
        self._seq = -1
        self._pending = False
        self._cand_offset = math.nan
        self._cand_b = math.nan
        self._cand_why = ClockEvent.NONE
        self._win_end = -math.inf
        self._win_min = math.inf
        self.resyncs = 0
        self.dropped = 0  # frames dropped at breaks
        self.last_resync = ClockEvent.NONE
        self.last_resync_shift_s = 0.0  # how far the mapping moved at the last re-sync (s)

    def _fits(self, b: float, h: float, offset: float, b_ref: float) -> bool:
        j = self.jump_s
        return b >= b_ref - j and h - (b + offset) >= -j

    def host_time(self, board_time_us: int, host_rx_s: float, seq: int = -1,
                  timing: bool = True) -> float:  # fmt: skip
        """Host time (s) of a frame stamped ``board_time_us`` received at ``host_rx_s`` (s),
        or NaN when the frame is dropped (a break of the mapping, see the class doc)."""
        b = self._unwrap.unwrap(board_time_us) * 1e-6
        h = host_rx_s
        if math.isfinite(self._last_host):
            self._offset += self._drift * max(0.0, h - self._last_host)
        self._last_host = h
        if not timing:
            if self._pending or not math.isfinite(self._offset):
                return math.nan
            t = b + self._offset
            return math.nan if t > h + self.jump_s else min(t, h)
        # seq went back by more than a few (a UART does not reorder; a reset restarts at 0)
        restart = 0 <= seq < self._seq - SEQ_BACK_TOLERANCE and not (
            self._seq > 0xFFFF - 1024 and seq < 1024)
        if seq >= 0:
            self._seq = seq
        if not math.isfinite(self._offset):
            self._offset = h - b
            self._b_hw = b
            return h
        if self._pending:
            old = not restart and self._fits(b, h, self._offset, self._b_hw)
            cand = not restart and self._fits(b, h, self._cand_offset, self._cand_b)
            if old and cand:  # both fit: the one this frame is less late on
                old = h - (b + self._offset) <= h - (b + self._cand_offset)
            if old:
                self._pending = False  # the odd frame was an outlier: the old mapping holds
            elif cand:
                self._pending = False
                new = min(self._cand_offset, h - b)
                self.last_resync_shift_s = new - self._offset
                self._offset = new
                self._b_hw = max(self._cand_b, b)
                self.resyncs += 1
                self.last_resync = self._cand_why
                self._win_end, self._win_min = -math.inf, math.inf
                return min(b + self._offset, h)
            else:
                return self._break(b, h, ClockEvent.SEQ_RESTART if restart else self._cand_why)
        elif restart:
            return self._break(b, h, ClockEvent.SEQ_RESTART)
        elif b < self._b_hw - self.jump_s:
            return self._break(b, h, ClockEvent.BACKWARDS)
        elif h - (b + self._offset) < -self.jump_s:
            return self._break(b, h, ClockEvent.FORWARD)
        off = h - b
        if off < self._offset:
            self._offset = off
        if b > self._b_hw:
            self._b_hw = b
        late = h - (b + self._offset)
        if late < self._win_min:
            self._win_min = late
        if h >= self._win_end:
            if math.isfinite(self._win_end) and self._win_min > self.late_s:
                self.last_resync_shift_s = self._win_min
                self._offset += self._win_min
                self.resyncs += 1
                self.last_resync = ClockEvent.LATE
            self._win_end = h + self.window_s
            self._win_min = math.inf
        return min(b + self._offset, h)

    def _break(self, b: float, h: float, why: ClockEvent) -> float:
        self._pending = True
        self._cand_offset = h - b
        self._cand_b = b
        self._cand_why = why
        self.dropped += 1
        return math.nan


class BoardInput:
    """Board frames → :class:`StateEstimator` inputs, on the host clock.

    :meth:`on_arrays` (the service's path) takes a serial read's frames as the decoder's
    arrays in one compiled call; :meth:`on_frame` takes one decoded :class:`BoardFrame`
    (:func:`~controller.estimation.clock_nb.board_sample_nb`). Both map the time with
    :attr:`clock`, :class:`BoardClockMapper` compiled (:class:`CompiledClockMapper`, the
    Python class's interface), then call the estimator's sample kernel."""

    def __init__(self, estimator: StateEstimator, clock_jump_s: float = 0.5,
                 magnetic_declination_rad: float = 0.0) -> None:  # fmt: skip
        self.estimator = estimator
        self.clock = CompiledClockMapper(jump_s=clock_jump_s)
        self._cs = self.clock.state
        self.declination_rad = magnetic_declination_rad  # east positive: true = magnetic + d
        self._resyncs = 0
        self.status: BoardStatus | None = None  # the board's last BOARD_STATUS
        self.last_frame_t = -math.inf  # host time of the last valid frame (s)
        #: the time (s, host clock) the last frame was measured at, as the estimator got it
        #: (NaN: dropped at a break of the mapping)
        self.last_sample_t = math.nan
        self._t_out = np.zeros(64)  # on_arrays' host times
        self._n_out = 0

    def on_frame(self, host_t: float, frame: BoardFrame) -> None:
        """One decoded frame received at host time ``host_t`` (s)."""
        m = frame.message
        a = b = c = 0.0
        if isinstance(m, Attitude):
            kind, a, b = K_ATTITUDE, m.roll_rad, m.pitch_rad
        elif isinstance(m, Heading):
            kind, a = K_HEADING, m.heading_rad  # magnetic: the kernel adds the declination
        elif isinstance(m, Accel):
            kind, a, b, c = K_ACCEL, m.fx_mps2, m.fy_mps2, m.fz_mps2
        elif isinstance(m, Pressure):
            kind, a, b = K_PRESSURE, m.pressure_Pa, m.temperature_C
        elif isinstance(m, AngularRate):
            kind, a, b, c = K_RATES, m.p_radps, m.q_radps, m.r_radps
        elif isinstance(m, PositionFix):
            kind, a, b = K_POSITION, m.x_m, m.y_m
        else:  # BOARD_STATUS (or a type this service does not fuse): its timing only
            kind = -1
        est = self.estimator
        if kind >= 0:
            resets = est.depth_resets
            t = float(board_sample_nb(self._cs, est.state, kind, frame.board_time_us, host_t,
                                      frame.seq, a, b, c, self.declination_rad))  # fmt: skip
            if est.depth_resets != resets:
                est.log_depth_reset()
        else:
            t = self.clock.host_time(frame.board_time_us, host_t, frame.seq, True)
            if not math.isnan(t) and isinstance(m, BoardStatus):
                self.status = m
        self.last_sample_t = t
        self._after(host_t)

    def on_arrays(self, host_t: float, n: int, header: npt.NDArray[np.int64],
                  fields: npt.NDArray[np.int64]) -> None:  # fmt: skip
        """The first ``n`` frames of a decoder's arrays
        (:meth:`~firmware_iface.board_protocol.BoardDecoder.feed_arrays`), all received at
        host time ``host_t`` (s): what :meth:`on_frame` does with each, in one compiled call
        (:func:`~controller.estimation.clock_nb.board_frames_nb`), with no Python object
        per frame but for a BOARD_STATUS."""
        if n <= 0:
            return
        if self._t_out.shape[0] < n:
            self._t_out = np.zeros(max(n, 2 * self._t_out.shape[0]))
        est = self.estimator
        resets = est.depth_resets
        t = self._t_out
        others = board_frames_nb(self._cs, est.state, n, header, fields, host_t,
                                 self.declination_rad, t)  # fmt: skip
        if est.depth_resets != resets:
            est.log_depth_reset()
        if others:
            for k in range(n):
                typ = int(header[k, 0])
                if typ == _T_STATUS and not math.isnan(t[k]):
                    m = message_from_fields(typ, fields[k].tolist())
                    if isinstance(m, BoardStatus):
                        self.status = m
        self._n_out = n
        self.last_sample_t = float(t[n - 1])
        self._after(host_t)

    @property
    def sample_times(self) -> npt.NDArray[np.float64]:
        """The host times (s; NaN: dropped) :meth:`on_arrays` gave its last call's frames."""
        return self._t_out[: self._n_out]

    def _after(self, host_t: float) -> None:
        """After a frame or a read's frames at ``host_t`` (s): a re-sync logged, the time."""
        clock = self.clock
        if clock.resyncs != self._resyncs:
            self._resyncs = clock.resyncs
            log.warning("board clock mapping re-synced (%s, moved %+.3f s); %d frame(s) "
                        "dropped at breaks so far", clock.last_resync.value,
                        clock.last_resync_shift_s, clock.dropped)  # fmt: skip
        self.last_frame_t = host_t
