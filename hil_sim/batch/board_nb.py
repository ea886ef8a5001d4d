"""The sensor board and the service's board clock mapping as numba kernels, for the batch
simulator's compiled episode loop.

Two ports, equal in behaviour to the Python originals on the path the batch simulator uses
(tests/campaign/test_board_nb.py runs both side by side):

* :func:`board_step_nb` is :meth:`hil_sim.board_emulation.BoardEmulation.step` with its
  frames handed over "direct" (no encoding): every enabled stream's sample (noise, bias,
  latency), the board clock's µs stamp, the status frames (their timing only: they carry no
  data here), seq numbering, the latency queue's order. Not ported (the batch simulator
  runs none of them): the faults (stopped, frozen streams, power loss and reset, garbage
  bytes). :class:`CompiledBoard` builds the state and refuses nothing: it simply has none
  of those controls.
* :func:`clock_host_time_nb` (re-exported from :mod:`controller.estimation.clock_nb`, where
  the service runs it too) is the whole
  :meth:`controller.estimation.board_input.BoardClockMapper.host_time`.

All state lives in preallocated numpy arrays (no jitclass: it cannot be cached), laid out
by the ``F_*``, ``I_*`` and ``C_*`` index constants below, so that a caller's own
``@njit`` loop can hold them and call the kernels directly.

Random numbers: ``BoardEmulation`` draws from ``np.random.default_rng(seed)`` per due
stream, in ``STREAMS`` order (no noise draw when ``noise_std`` is 0; pressure draws one
more for its temperature). ``standard_normal(n)`` calls on a generator give the numbers
one ``standard_normal(N)`` call gives, so :class:`CompiledBoard` pre-draws the episode's
normals in one array and the kernel consumes them in the same order (``I_NORM`` is the
next one). If they would run out, the kernel reads none past the end: it returns
``ERR_NORMALS`` (and keeps returning it, see ``I_ERR``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.estimation.clock_nb import (
    C_DROPPED,
    C_LAST_RESYNC,
    C_RESYNCS,
    C_SHIFT,
    C_SIZE,
    CompiledClockMapper,
    clock_host_time_nb,
    clock_state,
)
from hil_sim.board_emulation import GRID_EPS_S, STREAMS, BoardConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = [
    "C_DROPPED",
    "C_LAST_RESYNC",
    "C_RESYNCS",
    "C_SHIFT",
    "C_SIZE",
    "ERR_NORMALS",
    "ERR_OUT_FULL",
    "ERR_QUEUE_FULL",
    "F_NEXT_DUE",
    "I_ERR",
    "I_NORM",
    "I_SENT",
    "I_SEQ",
    "K_ACCEL",
    "K_ATTITUDE",
    "K_HEADING",
    "K_POSITION",
    "K_PRESSURE",
    "K_RATES",
    "K_STATUS",
    "CompiledBoard",
    "CompiledClockMapper",
    "board_step_nb",
    "clock_host_time_nb",
    "clock_state",
]

# --- frame kinds (out_kind); 0–5 are controller.estimation.health.Source's values --------
K_PRESSURE = 0  # val: pressure (Pa), temperature (°C), 0
K_ATTITUDE = 1  # roll, pitch (rad), 0
K_HEADING = 2  # heading as sent: magnetic, in [0, 2π) (rad), 0, 0
K_ACCEL = 3  # specific force fx, fy, fz (m/s²), body frame
K_RATES = 4  # p, q, r (rad/s)
K_POSITION = 5  # x, y (m, NED), 0
K_STATUS = 6  # 0, 0, 0 (BOARD_STATUS: only its timing is emulated)
N_STREAMS = 6  # the sensor streams, STREAMS order (= K_PRESSURE … K_POSITION)
N_RINGS = 7  # their latency rings, and the status frames' (K_STATUS)

# --- error codes (negative: board_step_nb returns them instead of n_out) -----------------
ERR_NORMALS = -1  # the pre-drawn normals would run out (none is read past the end)
ERR_OUT_FULL = -2  # the out_* buffers are full (a frame due could not be written)
ERR_QUEUE_FULL = -3  # a latency ring is full (cannot happen with CompiledBoard's capacity)

# --- the board's float64 state ``bf`` (length F_SIZE) --------------------------------------
F_NEXT_T = 0  # [0:7] next sample time of each stream, then the next status frame (s)
F_NEXT_DUE = 7  # nothing is due before this time (s): BoardEmulation._next_due
F_START = 8  # the first step's time (s); NaN before it
F_ORIGIN = 9  # clock_origin_s: simulated time at which the board clock read 0 (s), 0
F_JUMP = 10  # clock_jump_s: the board clock reads this much ahead (s), 0
F_RHO_G = 11  # water density × gravity (Pa/m)
F_SURFACE_P = 12  # surface pressure (Pa)
F_GRAVITY = 13  # g (m/s²)
F_WATER_T = 14  # water temperature (°C)
F_DECL = 15  # magnetic declination (rad, east positive)
F_PERIOD = 16  # [16:23] 1 / rate of each stream, then 1 / status rate (s)
F_STD = 23  # [23:29] each stream's noise_std (its unit)
F_BIAS = 29  # [29:35] each stream's bias
F_LAT = 35  # [35:41] each stream's latency (s)
F_SIZE = 41

# --- the board's int64 state ``bi`` (length I_SIZE) ----------------------------------------
I_SEQ = 0  # the next frame's seq (u16)
I_ORDER = 1  # insertion counter of the latency queue (ties of send time: first in first)
I_NORM = 2  # index of the next unused normal in ``normals``
I_ERR = 3  # 0, or the first ERR_* met (sticky: every later call returns it)
I_ENABLED = 4  # [4:10] 1: the stream is enabled
I_HEAD = 10  # [10:17] index of each ring's oldest entry
I_COUNT = 17  # [17:24] entries in each ring
I_SENT = 24  # [24:31] samples taken per stream, then status frames (BoardEmulation.sent)
I_SIZE = 31

# --- the latency rings: qf (N_RINGS, cap, 4) float64, qi (N_RINGS, cap, 2) int64 -----------
Q_SEND = 0  # qf[..., 0]: send time (s); qf[..., 1:4]: the frame's values
Q_ORDER = 0  # qi[..., 0]: insertion order
Q_US = 1  # qi[..., 1]: board µs stamp

#: normals drawn per sample when noise_std > 0 (pressure: one more, the temperature, always)
_DIMS = (1, 2, 1, 3, 3, 2)
_U32 = 0xFFFFFFFF
_TWO_PI = 2.0 * math.pi
_HALF_PI = math.pi / 2


@njit(cache=True)
def _remainder_nb(x: float, y: float) -> float:
    """``math.remainder(x, y)`` (IEEE 754 remainder, exact), CPython's algorithm."""
    if math.isfinite(x) and math.isfinite(y):
        if y == 0.0:
            return math.nan
        absx = abs(x)
        absy = abs(y)
        m = np.fmod(absx, absy)
        c = absy - m
        if m < c:
            r = m
        elif m > c:
            r = -c
        else:  # half-way: the even multiple
            r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
        return math.copysign(1.0, x) * r
    if math.isnan(x):
        return x
    if math.isnan(y):
        return y
    if math.isinf(x):
        return math.nan
    return x


@njit(cache=True)
def _push_nb(s: int, t_send: float, t_sample: float, v0: float, v1: float, v2: float,
             bf: FloatArray, bi: IntArray, qf: FloatArray, qi: IntArray) -> int:  # fmt: skip
    """Queue one frame of ring ``s``, sent at ``t_send``, sampled at ``t_sample`` (s);
    returns 0 or ERR_QUEUE_FULL."""
    cap = qf.shape[1]
    n = bi[I_COUNT + s]
    if n >= cap:
        return ERR_QUEUE_FULL
    k = (bi[I_HEAD + s] + n) % cap
    us = np.int64(np.rint((t_sample - bf[F_ORIGIN] + bf[F_JUMP]) * 1e6)) & _U32
    qf[s, k, Q_SEND] = t_send
    qf[s, k, 1] = v0
    qf[s, k, 2] = v1
    qf[s, k, 3] = v2
    qi[s, k, Q_ORDER] = bi[I_ORDER]
    qi[s, k, Q_US] = us
    bi[I_ORDER] += 1
    bi[I_COUNT + s] = n + 1
    return 0


@njit(cache=True)
def board_step_nb(
    t: float,
    eta: FloatArray,
    nu: FloatArray,
    nu_dot: FloatArray,
    bf: FloatArray,
    bi: IntArray,
    normals: FloatArray,
    qf: FloatArray,
    qi: IntArray,
    out_seq: IntArray,
    out_us: IntArray,
    out_kind: IntArray,
    out_val: FloatArray,
    n_out: int,
) -> int:
    """Take the samples due at ``t`` (s) of the truth ``eta`` (6,) (m, rad), ``nu`` (6,)
    (m/s, rad/s), ``nu_dot`` (6,) (m/s², rad/s²) and append every frame due to ``out_seq``,
    ``out_us`` (board clock, µs, u32), ``out_kind`` (K_*), ``out_val`` (N, 3) from index
    ``n_out``; returns the new ``n_out``, or an ERR_* code (< 0; also left in
    ``bi[I_ERR]``, and returned by every later call).

    ``BoardEmulation.step`` with ``direct`` set, fault-free. ``bf[F_NEXT_DUE]`` says when
    the next call can do anything: a call before it returns ``n_out`` at once.
    """
    err = bi[I_ERR]
    if err != 0:
        return err
    if t < bf[F_NEXT_DUE]:
        return n_out
    if math.isnan(bf[F_START]):
        bf[F_START] = t
        for s in range(N_RINGS):
            bf[F_NEXT_T + s] = t
    n_norm = normals.shape[0]
    for s in range(N_STREAMS):
        if bi[I_ENABLED + s] == 0:
            continue
        nt = bf[F_NEXT_T + s]
        if t < nt - GRID_EPS_S:
            continue
        std = bf[F_STD + s]
        bias = bf[F_BIAS + s]
        noisy = not std <= 0.0
        need = (_DIMS[s] if noisy else 0) + (1 if s == K_PRESSURE else 0)
        j = bi[I_NORM]
        if j + need > n_norm:
            bi[I_ERR] = ERR_NORMALS
            return ERR_NORMALS
        period = bf[F_PERIOD + s]
        # keep the grid; skip samples the caller stepped over
        k = np.floor((t - nt) / period) + 1.0
        bf[F_NEXT_T + s] = nt + period * (k if k > 1.0 else 1.0)
        n0 = bias
        n1 = bias
        n2 = bias
        if noisy:
            n0 = bias + std * normals[j]
            if _DIMS[s] > 1:
                n1 = bias + std * normals[j + 1]
            if _DIMS[s] > 2:
                n2 = bias + std * normals[j + 2]
            j += _DIMS[s]
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        # Python's max(x, c) / min(x, c) keep x unless c is strictly beyond it (NaN kept)
        if s == K_PRESSURE:
            z = eta[2]
            depth = 0.0 if z < 0.0 else z
            p = bf[F_SURFACE_P] + bf[F_RHO_G] * depth + n0
            v0 = 0.0 if p < 0.0 else p
            v1 = bf[F_WATER_T] + 0.02 * normals[j]
            j += 1
        elif s == K_ATTITUDE:
            v0 = _remainder_nb(eta[3] + n0, _TWO_PI)
            pitch = eta[4] + n1
            if pitch < -_HALF_PI:
                pitch = -_HALF_PI
            if pitch > _HALF_PI:
                pitch = _HALF_PI
            v1 = pitch
        elif s == K_HEADING:
            v0 = (eta[5] - bf[F_DECL] + n0) % _TWO_PI
        elif s == K_ACCEL:
            cphi = math.cos(eta[3])
            sphi = math.sin(eta[3])
            cth = math.cos(eta[4])
            sth = math.sin(eta[4])
            g = bf[F_GRAVITY]
            u, v, w = nu[0], nu[1], nu[2]
            p_, q, r = nu[3], nu[4], nu[5]
            # (ν̇ + ω × v) − Rᵀ [0, 0, g]: Rᵀ's last column is R's last row
            v0 = (nu_dot[0] + (q * w - r * v) - (-sth) * g) + n0
            v1 = (nu_dot[1] + (r * u - p_ * w) - (cth * sphi) * g) + n1
            v2 = (nu_dot[2] + (p_ * v - q * u) - (cth * cphi) * g) + n2
        elif s == K_RATES:
            v0 = nu[3] + n0
            v1 = nu[4] + n1
            v2 = nu[5] + n2
        else:
            v0 = eta[0] + n0
            v1 = eta[1] + n1
        bi[I_NORM] = j
        e = _push_nb(s, t + bf[F_LAT + s], t, v0, v1, v2, bf, bi, qf, qi)
        if e != 0:
            bi[I_ERR] = e
            return e
        bi[I_SENT + s] += 1
    if t >= bf[F_NEXT_T + K_STATUS] - GRID_EPS_S:
        bf[F_NEXT_T + K_STATUS] += bf[F_PERIOD + K_STATUS]
        e = _push_nb(K_STATUS, t, t, 0.0, 0.0, 0.0, bf, bi, qf, qi)
        if e != 0:
            bi[I_ERR] = e
            return e
        bi[I_SENT + K_STATUS] += 1
    # send: the earliest (send time, insertion order) of the rings' heads, while due
    cap = qf.shape[1]
    lim = t + GRID_EPS_S
    n_max = out_seq.shape[0]
    best = -1
    b_send = math.inf
    while True:
        best = -1
        b_send = math.inf
        b_order = 0
        for s in range(N_RINGS):
            if bi[I_COUNT + s] == 0:
                continue
            h = bi[I_HEAD + s]
            ts = qf[s, h, Q_SEND]
            od = qi[s, h, Q_ORDER]
            if best < 0 or ts < b_send or (ts == b_send and od < b_order):
                best = s
                b_send = ts
                b_order = od
        if best < 0 or not b_send <= lim:
            break
        if n_out >= n_max:
            bi[I_ERR] = ERR_OUT_FULL
            return ERR_OUT_FULL
        h = bi[I_HEAD + best]
        out_seq[n_out] = bi[I_SEQ]
        out_us[n_out] = qi[best, h, Q_US]
        out_kind[n_out] = best
        out_val[n_out, 0] = qf[best, h, 1]
        out_val[n_out, 1] = qf[best, h, 2]
        out_val[n_out, 2] = qf[best, h, 3]
        n_out += 1
        bi[I_SEQ] = (bi[I_SEQ] + 1) & 0xFFFF
        bi[I_HEAD + best] = (h + 1) % cap
        bi[I_COUNT + best] -= 1
    nxt = bf[F_NEXT_T + K_STATUS]
    for s in range(N_STREAMS):
        if bi[I_ENABLED + s] != 0 and bf[F_NEXT_T + s] < nxt:
            nxt = bf[F_NEXT_T + s]
    if best >= 0 and b_send < nxt:  # the queue's earliest entry, not due yet
        nxt = b_send
    bf[F_NEXT_DUE] = nxt - GRID_EPS_S
    return n_out


class CompiledBoard:
    """The state of :func:`board_step_nb` for ``cfg``, its normals drawn from ``seed``
    (``np.random.default_rng(seed)``, as ``BoardEmulation(cfg, sink, seed)``), enough for
    ``duration_s`` (s) of steps after the first (one second more as a margin).

    Attributes (pass them to the kernel in this order): ``bf`` (F_SIZE,) float64, ``bi``
    (I_SIZE,) int64, ``normals`` (n,) float64, ``qf`` (7, cap, 4) float64, ``qi``
    (7, cap, 2) int64. ``max_frames`` bounds the frames one call can write (every frame
    queued); ``next_due`` is ``bf[F_NEXT_DUE]``. The faults of ``BoardEmulation``
    (stopped, frozen, power, clock jumps, garbage) are not modelled.
    """

    def __init__(self, cfg: BoardConfig, seed: int, duration_s: float) -> None:
        self.cfg = cfg
        models = [getattr(cfg, s) for s in STREAMS]
        bf = np.zeros(F_SIZE)
        bi = np.zeros(I_SIZE, dtype=np.int64)
        bf[F_NEXT_T:F_NEXT_T + N_RINGS] = 0.0
        bf[F_NEXT_DUE] = -math.inf
        bf[F_START] = math.nan
        bf[F_ORIGIN] = 0.0
        bf[F_JUMP] = 0.0
        bf[F_RHO_G] = cfg.water_density_kg_m3 * cfg.gravity_m_s2
        bf[F_SURFACE_P] = cfg.surface_pressure_Pa
        bf[F_GRAVITY] = cfg.gravity_m_s2
        bf[F_WATER_T] = cfg.water_temperature_C
        bf[F_DECL] = cfg.magnetic_declination_rad
        bf[F_PERIOD + K_STATUS] = 1.0 / cfg.status_rate_hz
        span = max(float(duration_s), 0.0) + 1.0  # s, the margin: one second more
        n_normals = 16
        cap = 2
        for s, m in enumerate(models):
            bf[F_PERIOD + s] = 1.0 / m.rate_hz
            bf[F_STD + s] = m.noise_std
            bf[F_BIAS + s] = m.bias
            bf[F_LAT + s] = m.latency_s
            bi[I_ENABLED + s] = 1 if m.enabled else 0
            if not m.enabled:
                continue
            # samples are a grid cell apart at least: ≤ span·rate + 2 in span, ≤ lat·rate
            # + 2 in flight
            draws = (_DIMS[s] if not m.noise_std <= 0.0 else 0) + (1 if s == K_PRESSURE else 0)
            n_normals += draws * (math.ceil(span * m.rate_hz) + 3)
            cap = max(cap, math.ceil(m.latency_s * m.rate_hz) + 4)
        self.bf = bf
        self.bi = bi
        self.normals = np.random.default_rng(seed).standard_normal(n_normals)
        self.qf = np.zeros((N_RINGS, cap, 4))
        self.qi = np.zeros((N_RINGS, cap, 2), dtype=np.int64)
        self.max_frames = N_RINGS * cap
        self._seq = np.zeros(self.max_frames, dtype=np.int64)
        self._us = np.zeros(self.max_frames, dtype=np.int64)
        self._kind = np.zeros(self.max_frames, dtype=np.int64)
        self._val = np.zeros((self.max_frames, 3))

    @property
    def next_due(self) -> float:
        """Nothing is due before this time (s) (``bf[F_NEXT_DUE]``)."""
        return float(self.bf[F_NEXT_DUE])

    def step(self, t: float, eta: FloatArray, nu: FloatArray, nu_dot: FloatArray
             ) -> list[tuple[int, int, int, tuple[float, float, float]]]:  # fmt: skip
        """The frames due at ``t`` (s), as (seq, board µs, kind K_*, values) in the order
        sent (testing; a compiled caller calls :func:`board_step_nb`). Raises
        RuntimeError on an ERR_* code."""
        n = board_step_nb(float(t), np.asarray(eta, dtype=np.float64),
                          np.asarray(nu, dtype=np.float64),
                          np.asarray(nu_dot, dtype=np.float64), self.bf, self.bi,
                          self.normals, self.qf, self.qi, self._seq, self._us, self._kind,
                          self._val, 0)  # fmt: skip
        if n < 0:
            raise RuntimeError(f"board_step_nb: error {n} ({_ERRORS.get(n, '?')})")
        v = self._val
        return [(int(self._seq[i]), int(self._us[i]), int(self._kind[i]),
                 (float(v[i, 0]), float(v[i, 1]), float(v[i, 2]))) for i in range(n)]  # fmt: skip


_ERRORS = {ERR_NORMALS: "the pre-drawn normals ran out: duration_s too short",
           ERR_OUT_FULL: "the out buffers are full",
           ERR_QUEUE_FULL: "a latency ring is full"}  # fmt: skip
