"""The Analog Devices sensor board, emulated: the plant's truth → sensor models → frames.

Each stream samples the plant at its own rate and sends frames of docs/protocol.md
(``firmware_iface.board_protocol.encode``) through a byte sink, the pseudo-terminal's
master end in the simulator. Sensor models (from ``[board]`` in the simulator config):
white noise, a constant bias, the wire's quantisation (the encoder's LSB) and a latency
(a sample is sent ``latency_s`` after it was taken). The physics each sensor measures:

* pressure: P = P_surface + ρ g max(z, 0) (Pa), with the sensor's temperature (°C);
* attitude: roll φ and pitch θ (rad), the MEMS sensor;
* heading: ψ wrapped to [0, 2π) (rad), the compass;
* accelerometer: specific force in the body frame, gravity included:
  f = (v̇ + ω × v) − Rᵀ [0, 0, g] (m/s²); at rest and level it reads (0, 0, −g);
* angular rate (optional): p, q, r (rad/s);
* position fix (optional, a DVL/USBL): x, y (m) in NED.

Faults are injected per stream: ``stopped`` (nothing sent), ``frozen`` (the last value
sent again); garbage bytes can be written between frames; the whole board can lose power
(``powered``: when it returns, it resets as docs/protocol.md §1.3 says: seq 0, its clock
from 0, a ``0x00`` first) and its clock can jump (``clock_jump_s``). The heading is sent as
the compass measures it, from magnetic north (``magnetic_declination_rad``). Randomness
comes from the seed only. Time is passed in.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from controller.config.loader import bounded
from firmware_iface.board_protocol import (
    Accel,
    AngularRate,
    Attitude,
    BoardFlag,
    BoardMessage,
    BoardStatus,
    Heading,
    PositionFix,
    PositionSource,
    Pressure,
    encode,
)

FloatArray = NDArray[np.float64]

STREAMS: tuple[str, ...] = ("pressure", "attitude", "heading", "accel", "rates", "position")


@dataclass(frozen=True)
class StreamModel:
    """One sensor stream: rate, noise, bias, latency (units of the stream's quantity)."""

    enabled: bool = True
    rate_hz: float = bounded(50.0, gt=0.0, le=1000.0)
    noise_std: float = bounded(0.0, ge=0.0)  # Pa | rad | m/s² | rad/s | m, per axis
    bias: float = 0.0  # same unit, added to every axis
    latency_s: float = bounded(0.0, ge=0.0, le=1.0)


def _stream(**kw: float | bool) -> StreamModel:
    return StreamModel(**kw)  # type: ignore[arg-type]


@dataclass(frozen=True)
class BoardConfig:
    """``[board]``: the emulated sensor board (defaults: docs/protocol.md §1.7 rates)."""

    water_density_kg_m3: float = bounded(1025.0, ge=900.0, le=1100.0)
    surface_pressure_Pa: float = bounded(101_325.0, ge=70_000.0, le=110_000.0)
    gravity_m_s2: float = bounded(9.80665, ge=9.7, le=9.9)
    water_temperature_C: float = bounded(12.0, ge=-5.0, le=40.0)
    pressure: StreamModel = field(default_factory=lambda: _stream(rate_hz=50.0, noise_std=20.0,
                                                                  latency_s=0.005))
    attitude: StreamModel = field(default_factory=lambda: _stream(rate_hz=100.0,
                                                                  noise_std=0.0035))
    heading: StreamModel = field(default_factory=lambda: _stream(rate_hz=50.0, noise_std=0.0087))
    accel: StreamModel = field(default_factory=lambda: _stream(rate_hz=100.0, noise_std=0.02,
                                                               bias=0.01))
    rates: StreamModel = field(default_factory=lambda: _stream(enabled=False, rate_hz=100.0,
                                                               noise_std=0.005))
    position: StreamModel = field(default_factory=lambda: _stream(rate_hz=5.0, noise_std=0.05,
                                                                  latency_s=0.1))
    status_rate_hz: float = bounded(1.0, gt=0.0, le=10.0)
    supply_V: float = bounded(24.0, gt=0.0)  # fmt: skip
    # the site's declination (east positive, rad): the compass reads ψ − declination
    magnetic_declination_rad: float = bounded(0.0, ge=-math.pi, le=math.pi)


#: A sample, a status or a frame due within this of ``t`` (s) is taken at ``t``: the
#: simulator's time is a sum of physics steps, a stream's grid a sum of its periods, and
#: the two round apart by ≈ 1e-15 s a step. Without it 42 % of the default run's 100-Hz
#: samples fell one physics step (1 ms) late, off the grid.
GRID_EPS_S = 1e-9


class BoardEmulation:
    """Samples the truth at each stream's rate and writes the frames to ``sink``."""

    def __init__(self, cfg: BoardConfig, sink: Callable[[bytes], object], seed: int) -> None:
        self.cfg = cfg
        self.sink = sink
        self.rng = np.random.default_rng(seed)
        self.seq = 0
        self.models: dict[str, StreamModel] = {s: getattr(cfg, s) for s in STREAMS}
        self.next_t: dict[str, float] = dict.fromkeys(STREAMS, 0.0)
        self.next_status = 0.0
        self.stopped: set[str] = set()
        self.frozen: dict[str, BoardMessage | None] = {}
        self.sent: dict[str, int] = dict.fromkeys((*STREAMS, "status"), 0)
        self.bytes_sent = 0
        self.garbage_sent = 0
        # (send time, order, message, board time µs): built into a frame, with the next seq,
        # when it is sent (the board numbers frames in the order it sends them)
        self._queue: list[tuple[float, int, BoardMessage, int]] = []
        self._order = 0
        self._rho_g = cfg.water_density_kg_m3 * cfg.gravity_m_s2
        self._start = math.nan
        self._enabled = tuple(s for s in STREAMS if self.models[s].enabled)
        self._next_due = -math.inf  # nothing is due before this time (s): step returns at once
        self.powered = True  # False: a brown-out (nothing sent; a reset when it returns)
        self._was_off = False
        self.clock_origin_s = 0.0  # simulated time at which the board's clock read 0 (s)
        self.clock_jump_s = 0.0  # the board's clock reads this much ahead (s)
        self.resets = 0
        #: when set, each frame due goes to ``direct(seq, board_time_us, message)`` instead of
        #: being encoded into the sink (the batch simulator: no serial encoding)
        self.direct: Callable[[int, int, BoardMessage], object] | None = None

    def _noise(self, model: StreamModel, n: int) -> FloatArray:
        if model.noise_std <= 0.0:
            return np.full(n, model.bias)
        return model.bias + model.noise_std * self.rng.standard_normal(n)

    def _measure(self, stream: str, eta: FloatArray, nu: FloatArray, nu_dot: FloatArray
                 ) -> BoardMessage:  # fmt: skip
        m = self.models[stream]
        if stream == "pressure":
            depth = max(float(eta[2]), 0.0)
            p = self.cfg.surface_pressure_Pa + self._rho_g * depth + self._noise(m, 1)[0]
            temp = self.cfg.water_temperature_C + 0.02 * self.rng.standard_normal()
            return Pressure(max(p, 0.0), temp)
        if stream == "attitude":
            n = self._noise(m, 2)
            roll = math.remainder(float(eta[3]) + n[0], 2.0 * math.pi)
            pitch = min(max(float(eta[4]) + n[1], -math.pi / 2), math.pi / 2)
            return Attitude(roll, pitch)
        if stream == "heading":
            psi_m = float(eta[5]) - self.cfg.magnetic_declination_rad + self._noise(m, 1)[0]
            return Heading(psi_m % (2.0 * math.pi))
        if stream == "accel":
            # f = ν̇ + ω × v − Rᵀ (0, 0, g) + noise, in floats: Rᵀ (0, 0, g) is g times R's
            # last row (−sin θ, cos θ sin φ, cos θ cos φ), the cross product written out
            # (numpy's small arrays cost ≈ 20 µs a sample here)
            phi, theta = float(eta[3]), float(eta[4])
            cth = math.cos(theta)
            g = self.cfg.gravity_m_s2
            u, v, w, p, q, r = nu.tolist()
            nz = self._noise(m, 3).tolist()
            return Accel((float(nu_dot[0]) + (q * w - r * v)) - (-math.sin(theta)) * g + nz[0],
                         (float(nu_dot[1]) + (r * u - p * w)) - (cth * math.sin(phi)) * g + nz[1],
                         (float(nu_dot[2]) + (p * v - q * u)) - (cth * math.cos(phi)) * g + nz[2])
        if stream == "rates":
            n = self._noise(m, 3)
            return AngularRate(float(nu[3] + n[0]), float(nu[4] + n[1]), float(nu[5] + n[2]))
        n = self._noise(m, 2)
        return PositionFix(float(eta[0] + n[0]), float(eta[1] + n[1]),
                           max(m.noise_std, 0.01), PositionSource.USBL, 90)  # fmt: skip

    def _enqueue(self, t_send: float, msg: BoardMessage, t_sample: float) -> None:
        us = round((t_sample - self.clock_origin_s + self.clock_jump_s) * 1e6) & 0xFFFFFFFF
        heapq.heappush(self._queue, (t_send, self._order, msg, us))
        self._order += 1

    def idle_before(self) -> float:
        """The time (s) before which :meth:`step` does nothing (powered, no power change
        pending, no sample or frame due); −inf when not so."""
        if not self.powered or self._was_off:
            return -math.inf
        return self._next_due

    def step(self, t: float, eta: FloatArray, nu: FloatArray, nu_dot: FloatArray) -> int:
        """Take the samples due at ``t`` (s) and write every frame due; returns bytes written."""
        if not self.powered:
            if not self._was_off:
                self._was_off = True
                self._queue.clear()  # the TX queue and the samples in flight are lost
            return 0
        if self._was_off:  # power back: a reset
            self._was_off = False
            self.resets += 1
            self.seq = 0
            self.clock_origin_s = t
            self._start = math.nan
            self._next_due = -math.inf
            self.sink(b"\x00")  # the first frame cleanly delimited
        if t < self._next_due:
            return 0
        if math.isnan(self._start):
            self._start = t
            for s in STREAMS:
                self.next_t[s] = t
            self.next_status = t
        for s in self._enabled:
            m = self.models[s]
            if t < self.next_t[s] - GRID_EPS_S:
                continue
            period = 1.0 / m.rate_hz
            # keep the grid; skip samples the caller stepped over
            self.next_t[s] += period * max(1, math.floor((t - self.next_t[s]) / period) + 1)
            if s in self.stopped:
                continue
            if s in self.frozen:
                held = self.frozen[s]
                msg = held if held is not None else self._measure(s, eta, nu, nu_dot)
                self.frozen[s] = msg
            else:
                msg = self._measure(s, eta, nu, nu_dot)
            self._enqueue(t + m.latency_s, msg, t)
            self.sent[s] += 1
        if t >= self.next_status - GRID_EPS_S:
            self.next_status += 1.0 / self.cfg.status_rate_hz
            flags = BoardFlag.BROWNOUT if self.resets else BoardFlag.NONE
            st = BoardStatus(1, 0, 0, 1, self.cfg.supply_V, flags, 0, 0, 0, 0, 0,
                             min(self.resets, 0xFFFF), int(t - self._start))  # fmt: skip
            self._enqueue(t, st, t)
            self.sent["status"] += 1
        out = bytearray()
        direct = self.direct
        while self._queue and self._queue[0][0] <= t + GRID_EPS_S:
            _, _, msg, us = heapq.heappop(self._queue)
            if direct is None:
                out += encode(msg, self.seq, us)
            else:
                direct(self.seq, us, msg)
            self.seq = (self.seq + 1) & 0xFFFF
        if out:
            self.sink(bytes(out))
            self.bytes_sent += len(out)
        nxt = min([self.next_status, *(self.next_t[s] for s in self._enabled)])
        if self._queue:
            nxt = min(nxt, self._queue[0][0])
        self._next_due = nxt - GRID_EPS_S
        return len(out)

    def send_garbage(self, n_bytes: int) -> None:
        """Random bytes on the line (no 0x00, so the next frame's delimiter resyncs)."""
        junk = self.rng.integers(1, 256, size=n_bytes, dtype=np.uint8).tobytes()
        self.sink(junk)
        self.garbage_sent += n_bytes
