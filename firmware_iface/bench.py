"""Micro-benchmarks of the firmware interface hot paths (called by the team's ``rov-bench``).

* :func:`serial_decode_mbps` - :class:`~firmware_iface.board_protocol.BoardDecoder`
  throughput on a realistic mixed frame stream fed in 4 KiB chunks, MB/s (10^6 bytes/s).
* :func:`can_encode_us` - :class:`~firmware_iface.thruster_protocol.ThrusterCommandEncoder`
  cost of one control cycle (both command frames), µs.

``python -m firmware_iface.bench`` prints both. Timings are wall-clock on a shared machine:
take the best of a few runs.
"""

from __future__ import annotations

import math
import random
import time

import numpy as np

from firmware_iface import board_protocol as bp
from firmware_iface.thruster_protocol import ThrusterCommandEncoder

__all__ = ["can_encode_us", "main", "mixed_board_stream", "serial_decode_mbps"]

CHUNK_BYTES = 4096  # bytes per feed() call, about what one serial read returns at 921600 Bd

# Nominal board output rates, Hz (docs/protocol.md §1.7); they set the mix of frame types.
_RATES_HZ: dict[bp.MessageType, float] = {
    bp.MessageType.HEADING: 50.0,
    bp.MessageType.ATTITUDE: 100.0,
    bp.MessageType.ACCEL: 100.0,
    bp.MessageType.PRESSURE: 50.0,
    bp.MessageType.ANGULAR_RATE: 100.0,
    bp.MessageType.POSITION_FIX: 5.0,
    bp.MessageType.BOARD_STATUS: 1.0,
}


def _random_message(kind: bp.MessageType, rng: random.Random) -> bp.BoardMessage:
    g = rng.gauss
    if kind is bp.MessageType.HEADING:
        return bp.Heading(rng.uniform(0.0, 2.0 * math.pi))
    if kind is bp.MessageType.ATTITUDE:
        return bp.Attitude(g(0.0, 0.1), g(0.0, 0.1))
    if kind is bp.MessageType.ACCEL:
        return bp.Accel(g(0.0, 0.5), g(0.0, 0.5), g(-9.81, 0.5))
    if kind is bp.MessageType.PRESSURE:
        return bp.Pressure(101_325.0 + rng.uniform(0.0, 5e5), rng.uniform(2.0, 25.0))
    if kind is bp.MessageType.ANGULAR_RATE:
        return bp.AngularRate(g(0.0, 0.2), g(0.0, 0.2), g(0.0, 0.2))
    if kind is bp.MessageType.POSITION_FIX:
        return bp.PositionFix(g(0.0, 50.0), g(0.0, 50.0), rng.uniform(0.05, 3.0),
                              bp.PositionSource.USBL, rng.randint(0, 100))
    return bp.BoardStatus(1, 0, 0, bp.PROTOCOL_VERSION, 12.0, bp.BoardFlag.NONE,
                          0, 0, 0, 0, 0, 1, rng.randint(0, 100_000))


def mixed_board_stream(n_frames: int = 20_000, seed: int = 1) -> bytes:
    """A contiguous stream of ``n_frames`` valid frames mixed as the nominal rates (bytes)."""
    rng = random.Random(seed)
    kinds = list(_RATES_HZ)
    weights = [_RATES_HZ[k] for k in kinds]
    out = bytearray()
    t_us = rng.randrange(bp.BOARD_TIME_MODULUS_US)
    seq = rng.randrange(bp.SEQ_MODULUS)
    for kind in rng.choices(kinds, weights, k=n_frames):
        out += bp.encode(_random_message(kind, rng), seq, t_us)
        seq += 1
        t_us += 2_000
    return bytes(out)


def serial_decode_mbps(seconds: float = 1.0, objects: bool = False) -> float:
    """Decode throughput of :class:`BoardDecoder`, MB/s (10^6 bytes of wire stream per second).

    Feeds a mixed stream of valid frames in ~4 KiB chunks for about ``seconds`` s after a
    warm-up pass, and checks that every frame was delivered. ``objects`` False: the control
    service's path, :meth:`~BoardDecoder.feed_arrays` (every check, the frames as rows of
    raw fields); True: :meth:`~BoardDecoder.feed`, a :class:`BoardFrame` with its message
    object per frame (tools, tests).
    """
    stream = mixed_board_stream()
    chunks = [stream[i : i + CHUNK_BYTES] for i in range(0, len(stream), CHUNK_BYTES)]
    dec = bp.BoardDecoder()
    feed = dec.feed if objects else dec.feed_arrays
    for c in chunks:  # warm-up
        feed(c)
    n_bytes = 0
    t0 = time.perf_counter()
    deadline = t0 + seconds
    while True:
        for c in chunks:
            feed(c)
        n_bytes += len(stream)
        t1 = time.perf_counter()
        if t1 >= deadline:
            break
    if dec.stats.rejected:
        raise RuntimeError(f"benchmark stream was not decoded cleanly: {dec.stats}")
    return n_bytes / (t1 - t0) / 1e6


def can_encode_us(cycles: int = 20_000) -> float:
    """Mean cost of one :meth:`ThrusterCommandEncoder.encode` call (8 speeds, 2 frames), µs."""
    enc = ThrusterCommandEncoder()
    rng = np.random.default_rng(1)
    speeds = [rng.uniform(-50.0, 50.0, 8) for _ in range(64)]
    for i in range(1_000):  # warm-up
        enc.encode(speeds[i % 64], True)
    t0 = time.perf_counter()
    for i in range(cycles):
        enc.encode(speeds[i & 63], True)
    return (time.perf_counter() - t0) / cycles * 1e6


def main() -> None:
    """Print both figures (command-line use only)."""
    print(f"serial decode: {serial_decode_mbps(2.0):.1f} MB/s (arrays, the service's path), "
          f"{serial_decode_mbps(2.0, objects=True):.1f} MB/s (a message object per frame)")
    print(f"CAN command encode: {can_encode_us():.1f} µs per cycle (2 frames)")


if __name__ == "__main__":
    main()
