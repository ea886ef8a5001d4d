"""The service's serial path without a Python object per frame (BoardDecoder.feed_arrays →
BoardInput.on_arrays, one compiled call per read) against the object path (feed →
on_frame per frame): the same stream, cut into the same reads, must leave the estimator,
the clock mapping, the decoder's counters and the board status exactly equal."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controller.config import load_system_config
from controller.estimation import StateEstimator
from controller.estimation.board_input import BoardInput
from firmware_iface.board_protocol import BoardDecoder, BoardStatus
from hil_sim.board_emulation import BoardConfig, BoardEmulation


def _stream(seed: int) -> tuple[list[bytes], list[float]]:
    """Reads of an emulated board over 12 s (rates on, a position fix at 5 Hz): a brown-out
    and reset, a clock jump forward for a while, garbage bytes and a corrupted frame, cut
    into reads of random size; each read's host time (s)."""
    rng = np.random.default_rng(seed)
    cfg = BoardConfig()
    cfg = dataclasses.replace(cfg, rates=dataclasses.replace(cfg.rates, enabled=True))
    wire = bytearray()
    marks: list[tuple[int, float]] = []
    board = BoardEmulation(cfg, wire.extend, seed)
    t = 100.0
    eta = np.zeros(6)
    for k in range(12_000):
        t = 100.0 + 0.001 * k
        eta[:] = (0.3 * math.sin(0.3 * t), 0.1, 1.0 + 0.2 * math.sin(0.2 * t), 0.01, -0.02,
                  math.remainder(0.4 * t, 2 * math.pi))  # fmt: skip
        board.powered = not 104.0 <= t < 104.3
        board.clock_jump_s = 600.0 if 107.0 <= t < 108.0 else 0.0
        board.step(t, eta, np.full(6, 0.01), np.zeros(6))
        if k % 997 == 0:
            wire += bytes(rng.integers(0, 256, 40, dtype=np.uint8))  # garbage
        if k == 5_000 and len(wire) > 30:
            wire[-10] ^= 0x40  # a corrupted byte in the last frame
        marks.append((len(wire), t + 0.002))
    reads: list[bytes] = []
    times: list[float] = []
    start = 0
    i = 0
    while i < len(marks):
        i = min(len(marks) - 1, i + int(rng.integers(1, 12)))
        end, host = marks[i]
        reads.append(bytes(wire[start:end]))
        times.append(host)
        start = end
        i += 1
    return reads, times


def _state_equal(a: StateEstimator, b: StateEstimator) -> None:
    for x, y in zip(a.state, b.state, strict=True):
        np.testing.assert_array_equal(x, y)


def test_arrays_path_equals_object_path() -> None:
    cfg = load_system_config()
    for seed in (1, 2):
        reads, times = _stream(seed)
        est_o, est_a = StateEstimator(cfg.estimator), StateEstimator(cfg.estimator)
        bi_o = BoardInput(est_o, 0.5, 0.1)
        bi_a = BoardInput(est_a, 0.5, 0.1)
        dec_o, dec_a = BoardDecoder(), BoardDecoder()
        frames = 0
        for data, host in zip(reads, times, strict=True):
            for f in dec_o.feed(data):
                bi_o.on_frame(host, f)
                frames += 1
            n = dec_a.feed_arrays(data)
            bi_a.on_arrays(host, n, dec_a.header, dec_a.fields)
            if n:
                assert bi_a.last_frame_t == bi_o.last_frame_t == host
                assert ((math.isnan(bi_a.last_sample_t) and math.isnan(bi_o.last_sample_t))
                        or bi_a.last_sample_t == bi_o.last_sample_t)  # fmt: skip
        _state_equal(est_o, est_a)
        np.testing.assert_array_equal(bi_o.clock.state, bi_a.clock.state)
        assert dec_o.stats.as_dict() == dec_a.stats.as_dict()
        assert isinstance(bi_a.status, BoardStatus) and bi_a.status == bi_o.status
        st = dec_a.stats
        assert frames > 4_000 and st.rejected > 0  # the garbage and the corrupted frame
        assert bi_a.clock.resyncs >= 2 and bi_a.clock.dropped >= 2  # the reset, the jump
        t = 112.0
        a, b = est_a.estimate(t), est_o.estimate(t)
        np.testing.assert_array_equal(a.eta, b.eta)
        np.testing.assert_array_equal(a.eta_dot, b.eta_dot)
