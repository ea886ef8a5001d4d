"""The board clock mapping as a numba kernel, and one board sample into the estimator in
one compiled call.

* :func:`clock_host_time_nb` is the whole :meth:`BoardClockMapper.host_time
  <controller.estimation.board_input.BoardClockMapper.host_time>` (with its
  :class:`~firmware_iface.board_protocol.BoardTimeUnwrapper`): breaks, candidate mapping,
  late window, position fixes, on a float64 state array laid out by the ``C_*`` constants
  (:func:`clock_state`). :class:`CompiledClockMapper` wraps it with the Python class's
  interface; the service's :class:`~controller.estimation.board_input.BoardInput` and the
  batch simulator's episode kernel both run it (tests/campaign/test_board_nb.py holds it to
  the Python class, which stays as the reference).
* :func:`board_sample_nb`: a frame's host time and its sample into the estimator's kernel
  (:func:`~controller.estimation.kernels.est_sample_nb`), the compass's declination added;
  :func:`board_frames_nb` the same for every frame of a serial read, straight from the
  decoder's arrays (:meth:`~firmware_iface.board_protocol.BoardDecoder.feed_arrays`: raw
  fields scaled by the protocol's LSBs here, as the decoder's message objects scale them).
"""

from __future__ import annotations

import enum
import math

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.estimation.kernels import (
    K_ACCEL,
    K_ATTITUDE,
    K_HEADING,
    K_POSITION,
    K_PRESSURE,
    K_RATES,
    EstimatorState,
    _wrap_to_pi,
    est_sample_nb,
)
from firmware_iface.board_protocol import (
    ACCEL_LSB_MPS2,
    ANGLE_LSB_RAD,
    HEADING_LSB_RAD,
    POSITION_LSB_M,
    PRESSURE_LSB_PA,
    RATE_LSB_RADPS,
    TEMPERATURE_LSB_C,
    MessageType,
)

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "C_DROPPED",
    "C_LAST_RESYNC",
    "C_RESYNCS",
    "C_SHIFT",
    "C_SIZE",
    "SEQ_BACK_TOLERANCE",
    "ClockEvent",
    "CompiledClockMapper",
    "board_sample_nb",
    "clock_host_time_nb",
    "clock_state",
]

_U32 = 0xFFFFFFFF

#: seq going back by at most this many is no reset (the protocol says it cannot happen; a
#: board that numbers frames when it samples rather than when it sends would do it)
SEQ_BACK_TOLERANCE = 16


class ClockEvent(enum.Enum):
    """Why the clock mapping was re-synced (:attr:`BoardClockMapper.last_resync`)."""

    NONE = "none"
    SEQ_RESTART = "seq restarted"  # seq went back: the board reset
    BACKWARDS = "board clock went back"  # a reset restarts the clock near 0
    FORWARD = "board clock jumped forward"  # stamped further ahead than the bound allows
    LATE = "every frame late"  # a whole window of frames later than late_s: mapping behind


# --- the board clock mapping's float64 state ``cs`` (length C_SIZE) ------------------------
C_OFFSET = 0  # host − board offset (s); inf before the first timing frame
C_LAST_HOST = 1  # the last host_rx_s (s)
C_DRIFT = 2  # drift_ppm · 1e-6
C_JUMP = 3  # jump_s (s)
C_LATE = 4  # late_s (s)
C_WINDOW = 5  # window_s (s)
C_B_HW = 6  # newest board time of a timing frame on this mapping (s)
C_SEQ = 7  # the last seq seen (-1: none)
C_PENDING = 8  # 1: a candidate mapping is pending (the last break)
C_CAND_OFFSET = 9  # the candidate's offset (s)
C_CAND_B = 10  # the candidate's board time (s)
C_CAND_WHY = 11  # the candidate's ClockEvent (code: _EVENTS index)
C_WIN_END = 12  # the late window's end (host s)
C_WIN_MIN = 13  # the smallest lateness in the window (s)
C_RESYNCS = 14  # BoardClockMapper.resyncs
C_DROPPED = 15  # BoardClockMapper.dropped
C_LAST_RESYNC = 16  # BoardClockMapper.last_resync (code: _EVENTS index)
C_SHIFT = 17  # BoardClockMapper.last_resync_shift_s (s)
C_HAS_RAW = 18  # the unwrapper: 1 once a stamp was seen
C_LAST_RAW = 19  # the unwrapper's last raw u32 stamp (µs)
C_LAST = 20  # the unwrapper's unwrapped clock (µs; exact below 2^53 µs, 285 years)
C_SIZE = 21

#: ClockEvent ↔ the codes in C_CAND_WHY and C_LAST_RESYNC
_EVENTS = (ClockEvent.NONE, ClockEvent.SEQ_RESTART, ClockEvent.BACKWARDS, ClockEvent.FORWARD,
           ClockEvent.LATE)  # fmt: skip
_EV_SEQ_RESTART = 1.0
_EV_BACKWARDS = 2.0
_EV_FORWARD = 3.0
_EV_LATE = 4.0


def clock_state(drift_ppm: float = 200.0, jump_s: float = 0.5, late_s: float = 0.1,
                window_s: float = 1.0) -> FloatArray:  # fmt: skip
    """A fresh state for :func:`clock_host_time_nb`: ``BoardClockMapper(...)``'s."""
    cs = np.zeros(C_SIZE)
    cs[C_OFFSET] = math.inf
    cs[C_LAST_HOST] = -math.inf
    cs[C_DRIFT] = drift_ppm * 1e-6
    cs[C_JUMP] = jump_s
    cs[C_LATE] = late_s
    cs[C_WINDOW] = window_s
    cs[C_B_HW] = -math.inf
    cs[C_SEQ] = -1.0
    cs[C_CAND_OFFSET] = math.nan
    cs[C_CAND_B] = math.nan
    cs[C_WIN_END] = -math.inf
    cs[C_WIN_MIN] = math.inf
    return cs


@njit(cache=True)
def _fits_nb(cs: FloatArray, b: float, h: float, offset: float, b_ref: float) -> bool:
    j = cs[C_JUMP]
    return b >= b_ref - j and h - (b + offset) >= -j


@njit(cache=True)
def _break_nb(cs: FloatArray, b: float, h: float, why: float) -> float:
    cs[C_PENDING] = 1.0
    cs[C_CAND_OFFSET] = h - b
    cs[C_CAND_B] = b
    cs[C_CAND_WHY] = why
    cs[C_DROPPED] += 1.0
    return math.nan


@njit(cache=True)
def clock_host_time_nb(cs: FloatArray, board_time_us: int, host_rx_s: float, seq: int,
                       timing: bool) -> float:  # fmt: skip
    """Host time (s) of a frame stamped ``board_time_us`` (board clock, µs, wrapping u32)
    received at ``host_rx_s`` (s), ``seq`` (-1: unknown); NaN when the frame is dropped.
    ``timing`` False: a position fix (neither tests nor moves the mapping).

    ``BoardClockMapper.host_time`` on the state ``cs`` (:func:`clock_state`).
    """
    # BoardTimeUnwrapper.unwrap
    raw = np.int64(board_time_us) & _U32
    if cs[C_HAS_RAW] == 0.0:
        last = raw
        cs[C_HAS_RAW] = 1.0
    else:
        delta = ((raw - np.int64(cs[C_LAST_RAW]) + (1 << 31)) & _U32) - (1 << 31)
        last = np.int64(cs[C_LAST]) + delta
    cs[C_LAST_RAW] = float(raw)
    cs[C_LAST] = float(last)
    b = float(last) * 1e-6
    h = host_rx_s
    if math.isfinite(cs[C_LAST_HOST]):
        dh = h - cs[C_LAST_HOST]
        cs[C_OFFSET] += cs[C_DRIFT] * (dh if dh > 0.0 else 0.0)
    cs[C_LAST_HOST] = h
    jump = cs[C_JUMP]
    if not timing:
        if cs[C_PENDING] != 0.0 or not math.isfinite(cs[C_OFFSET]):
            return math.nan
        t = b + cs[C_OFFSET]
        if t > h + jump:
            return math.nan
        return h if h < t else t
    last_seq = np.int64(cs[C_SEQ])
    restart = 0 <= seq < last_seq - SEQ_BACK_TOLERANCE and not (
        last_seq > 0xFFFF - 1024 and seq < 1024)
    if seq >= 0:
        cs[C_SEQ] = float(seq)
    if not math.isfinite(cs[C_OFFSET]):
        cs[C_OFFSET] = h - b
        cs[C_B_HW] = b
        return h
    if cs[C_PENDING] != 0.0:
        old = not restart and _fits_nb(cs, b, h, cs[C_OFFSET], cs[C_B_HW])
        cand = not restart and _fits_nb(cs, b, h, cs[C_CAND_OFFSET], cs[C_CAND_B])
        if old and cand:  # both fit: the one this frame is less late on
            old = h - (b + cs[C_OFFSET]) <= h - (b + cs[C_CAND_OFFSET])
        if old:
            cs[C_PENDING] = 0.0  # the odd frame was an outlier: the old mapping holds
        elif cand:
            cs[C_PENDING] = 0.0
            c_off = cs[C_CAND_OFFSET]
            hb = h - b
            new = hb if hb < c_off else c_off
            cs[C_SHIFT] = new - cs[C_OFFSET]
            cs[C_OFFSET] = new
            c_b = cs[C_CAND_B]
            cs[C_B_HW] = b if b > c_b else c_b
            cs[C_RESYNCS] += 1.0
            cs[C_LAST_RESYNC] = cs[C_CAND_WHY]
            cs[C_WIN_END] = -math.inf
            cs[C_WIN_MIN] = math.inf
            t = b + new
            return h if h < t else t
        else:
            return _break_nb(cs, b, h, _EV_SEQ_RESTART if restart else cs[C_CAND_WHY])
    elif restart:
        return _break_nb(cs, b, h, _EV_SEQ_RESTART)
    elif b < cs[C_B_HW] - jump:
        return _break_nb(cs, b, h, _EV_BACKWARDS)
    elif h - (b + cs[C_OFFSET]) < -jump:
        return _break_nb(cs, b, h, _EV_FORWARD)
    off = h - b
    if off < cs[C_OFFSET]:
        cs[C_OFFSET] = off
    if b > cs[C_B_HW]:
        cs[C_B_HW] = b
    late = h - (b + cs[C_OFFSET])
    if late < cs[C_WIN_MIN]:
        cs[C_WIN_MIN] = late
    if h >= cs[C_WIN_END]:
        if math.isfinite(cs[C_WIN_END]) and cs[C_WIN_MIN] > cs[C_LATE]:
            cs[C_SHIFT] = cs[C_WIN_MIN]
            cs[C_OFFSET] += cs[C_WIN_MIN]
            cs[C_RESYNCS] += 1.0
            cs[C_LAST_RESYNC] = _EV_LATE
        cs[C_WIN_END] = h + cs[C_WINDOW]
        cs[C_WIN_MIN] = math.inf
    t = b + cs[C_OFFSET]
    return h if h < t else t


class CompiledClockMapper:
    """:class:`~controller.estimation.board_input.BoardClockMapper` on
    :func:`clock_host_time_nb` (``state``: the kernel's C_SIZE float64 array)."""

    def __init__(self, drift_ppm: float = 200.0, jump_s: float = 0.5, late_s: float = 0.1,
                 window_s: float = 1.0) -> None:  # fmt: skip
        self.state = clock_state(drift_ppm, jump_s, late_s, window_s)

    def host_time(self, board_time_us: int, host_rx_s: float, seq: int = -1,
                  timing: bool = True) -> float:  # fmt: skip
        """Host time (s) of a frame, or NaN when it is dropped (BoardClockMapper's)."""
        return float(clock_host_time_nb(self.state, int(board_time_us), float(host_rx_s),
                                        int(seq), bool(timing)))  # fmt: skip

    @property
    def resyncs(self) -> int:
        """Re-syncs of the mapping so far."""
        return int(self.state[C_RESYNCS])

    @property
    def dropped(self) -> int:
        """Frames dropped at breaks so far."""
        return int(self.state[C_DROPPED])

    @property
    def last_resync(self) -> ClockEvent:
        """Why the mapping was last re-synced."""
        return _EVENTS[int(self.state[C_LAST_RESYNC])]

    @property
    def last_resync_shift_s(self) -> float:
        """How far the mapping moved at the last re-sync (s)."""
        return float(self.state[C_SHIFT])


@njit(cache=True)
def board_sample_nb(cs: FloatArray, E: EstimatorState, kind: int, board_time_us: int,
                    host_rx_s: float, seq: int, a: float, b: float, c: float,
                    declination_rad: float) -> float:  # fmt: skip
    """A board frame's sample (``kind`` ``K_*``, values ``a, b, c`` as
    :func:`~controller.estimation.kernels.est_sample_nb` takes them; a heading magnetic)
    received at ``host_rx_s`` (s): its host time on the mapping ``cs`` (NaN: dropped at a
    break, nothing fused), then the sample into the estimator at that time, a heading
    made true by ``declination_rad``. Returns the host time (s) or NaN."""
    t = clock_host_time_nb(cs, board_time_us, host_rx_s, seq, kind != K_POSITION)
    if math.isnan(t):
        return t
    if kind == K_HEADING:
        a = _wrap_to_pi(a + declination_rad)
    est_sample_nb(E, kind, t, a, b, c)
    return t


IntArray = npt.NDArray[np.int64]
_T_HEADING, _T_ATTITUDE, _T_ACCEL = (int(MessageType.HEADING), int(MessageType.ATTITUDE),
                                     int(MessageType.ACCEL))  # fmt: skip
_T_PRESSURE, _T_RATE, _T_POSITION = (int(MessageType.PRESSURE), int(MessageType.ANGULAR_RATE),
                                     int(MessageType.POSITION_FIX))  # fmt: skip


@njit(cache=True)
def board_frames_nb(cs: FloatArray, E: EstimatorState, n: int, header: IntArray,
                    fields: IntArray, host_rx_s: float, declination_rad: float,
                    t_out: FloatArray) -> int:  # fmt: skip
    """The first ``n`` frames of a decoder's arrays (``header``: type byte, seq, board µs;
    ``fields``: raw payload), all received at ``host_rx_s`` (s), in order: each sensor
    frame through :func:`board_sample_nb`, any other (BOARD_STATUS) through the clock
    mapping only. ``t_out[k]``: frame k's host time (s; NaN: dropped at a break). Returns
    how many frames were not sensor samples (the caller reads those itself)."""
    others = 0
    for k in range(n):
        typ = header[k, 0]
        seq = header[k, 1]
        us = header[k, 2]
        f = fields[k]
        a = b = c = 0.0
        if typ == _T_ATTITUDE:
            kind, a, b = K_ATTITUDE, f[0] * ANGLE_LSB_RAD, f[1] * ANGLE_LSB_RAD
        elif typ == _T_HEADING:
            kind, a = K_HEADING, f[0] * HEADING_LSB_RAD
        elif typ == _T_ACCEL:
            kind = K_ACCEL
            a, b, c = f[0] * ACCEL_LSB_MPS2, f[1] * ACCEL_LSB_MPS2, f[2] * ACCEL_LSB_MPS2
        elif typ == _T_PRESSURE:
            kind, a, b = K_PRESSURE, f[0] * PRESSURE_LSB_PA, f[1] * TEMPERATURE_LSB_C
        elif typ == _T_RATE:
            kind = K_RATES
            a, b, c = f[0] * RATE_LSB_RADPS, f[1] * RATE_LSB_RADPS, f[2] * RATE_LSB_RADPS
        elif typ == _T_POSITION:
            kind, a, b = K_POSITION, f[0] * POSITION_LSB_M, f[1] * POSITION_LSB_M
        else:
            kind = -1
        if kind < 0:
            t_out[k] = clock_host_time_nb(cs, us, host_rx_s, seq, True)
            others += 1
        else:
            t_out[k] = board_sample_nb(cs, E, kind, us, host_rx_s, seq, a, b, c,
                                       declination_rad)  # fmt: skip
    return others
