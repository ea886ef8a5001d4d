"""The compiled board and clock mapping (hil_sim/batch/board_nb.py) against the Python
originals they port: BoardEmulation's frames (order, seq, µs stamps, values, next_due) over
a 20-s made-up truth, stepped every ms and irregularly, for the shipped board and two
others; BoardClockMapper's host times over resets, jumps, outliers, wraps, late windows and
position fixes; and the kernels called from another compiled function."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from numba import njit

from controller.estimation.board_input import BoardClockMapper, ClockEvent
from controller.estimation.health import Source
from firmware_iface.board_protocol import (
    Accel,
    AngularRate,
    Attitude,
    BoardMessage,
    BoardStatus,
    Heading,
    PositionFix,
    Pressure,
)
from hil_sim.batch.board_nb import (
    ERR_NORMALS,
    ERR_OUT_FULL,
    F_NEXT_DUE,
    I_ERR,
    I_NORM,
    I_SENT,
    K_ACCEL,
    K_ATTITUDE,
    K_HEADING,
    K_POSITION,
    K_PRESSURE,
    K_RATES,
    K_STATUS,
    CompiledBoard,
    CompiledClockMapper,
    _remainder_nb,
    board_step_nb,
    clock_host_time_nb,
    clock_state,
)
from hil_sim.board_emulation import STREAMS, BoardConfig, BoardEmulation, StreamModel
from hil_sim.scenario import load_hil_config

FloatArray = np.ndarray
Frame = tuple[int, int, int, tuple[float, float, float]]

DT = 0.001  # s, the HIL's physics step
DURATION_S = 20.0


# --- the truth: smooth, made up; roll around ±π, pitch past ±π/2, ψ over many turns ------


def truth(t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """eta, nu, nu_dot (n, 6) at the times ``t`` (n,) (s)."""
    eta = np.stack([
        2.0 * np.sin(0.3 * t) + 0.1 * t,
        1.5 * np.cos(0.2 * t),
        0.3 - 0.8 * np.cos(0.4 * t),  # above the surface part of the time
        3.0 + 0.4 * np.sin(1.3 * t),  # roll crosses π: the attitude's remainder wraps it
        1.65 * np.sin(0.7 * t),  # pitch + noise beyond ±π/2: clamped
        -1.0 + 0.9 * t,  # ψ: negative first, then many turns
    ], axis=1)  # fmt: skip
    nu = np.stack([0.5 * np.sin(1.1 * t), 0.3 * np.cos(0.9 * t), 0.2 * np.sin(0.5 * t),
                   0.1 * np.cos(2.1 * t), 0.2 * np.sin(1.7 * t), 0.15 + 0.05 * np.sin(t)],
                  axis=1)  # fmt: skip
    nu_dot = np.stack([0.55 * np.cos(1.1 * t), -0.27 * np.sin(0.9 * t), 0.1 * np.cos(0.5 * t),
                       -0.21 * np.sin(2.1 * t), 0.34 * np.cos(1.7 * t), 0.05 * np.cos(t)],
                      axis=1)  # fmt: skip
    return eta, nu, nu_dot


def hil_times(n: int) -> FloatArray:
    """t after each of ``n`` physics steps, accumulated as the HIL adds them (s)."""
    out = np.empty(n)
    t = 0.0
    for k in range(n):
        t = t + DT
        out[k] = t
    return out


def irregular_times(seed: int) -> FloatArray:
    """Steps of 1 ms to 2.6 s (the caller skips samples; after the longest gaps the status
    frames, one a step, catch up)."""
    rng = np.random.default_rng(seed)
    ks = rng.choice([1, 2, 3, 7, 13, 40, 150, 450, 1300, 2600], size=8000,
                    p=[0.6, 0.15, 0.1, 0.06, 0.04, 0.025, 0.015, 0.006, 0.002, 0.002])  # fmt: skip
    ms = np.cumsum(ks)
    return ms[ms <= DURATION_S * 1000] * DT


def half_us_times() -> FloatArray:
    """Steps of 1/128 s: t·1e6 = 7812.5·m exactly, half-way between two µs for m odd (the
    stamp is rounded half to even, as Python's round)."""
    return np.arange(1, round(DURATION_S * 128) + 1) / 128.0


# --- the configs ---------------------------------------------------------------------------


def shipped_board() -> BoardConfig:
    """What the HIL and the batch simulator build: ``load_hil_config().board``."""
    return load_hil_config().board


def latency_board() -> BoardConfig:
    """Rates on, latencies on several streams (several frames in flight per stream)."""
    return BoardConfig(
        pressure=StreamModel(rate_hz=50.0, noise_std=20.0, bias=3.0, latency_s=0.005),
        attitude=StreamModel(rate_hz=100.0, noise_std=0.0035, bias=0.002, latency_s=0.012),
        heading=StreamModel(rate_hz=40.0, noise_std=0.0087, latency_s=0.03),
        accel=StreamModel(rate_hz=200.0, noise_std=0.02, bias=0.01, latency_s=0.0075),
        rates=StreamModel(rate_hz=100.0, noise_std=0.005, bias=-0.001, latency_s=0.003),
        position=StreamModel(rate_hz=5.0, noise_std=0.05, latency_s=0.25),
        status_rate_hz=2.0,
        magnetic_declination_rad=0.2,
    )


def quiet_board() -> BoardConfig:
    """The shipped board, with no noise on pressure (its temperature still draws), heading
    and accel (its bias stays)."""
    b = shipped_board()
    return dataclasses.replace(
        b,
        pressure=dataclasses.replace(b.pressure, noise_std=0.0),
        heading=dataclasses.replace(b.heading, noise_std=0.0),
        accel=dataclasses.replace(b.accel, noise_std=0.0),
    )


CONFIGS: dict[str, Callable[[], BoardConfig]] = {
    "shipped": shipped_board,
    "default": BoardConfig,  # rates disabled
    "latency": latency_board,
    "quiet": quiet_board,
}


# --- the comparison -------------------------------------------------------------------------


def as_frame(seq: int, us: int, m: BoardMessage) -> Frame:
    """A Python frame in the compiled board's (seq, µs, kind, values)."""
    if isinstance(m, Pressure):
        return seq, us, K_PRESSURE, (m.pressure_Pa, m.temperature_C, 0.0)
    if isinstance(m, Attitude):
        return seq, us, K_ATTITUDE, (m.roll_rad, m.pitch_rad, 0.0)
    if isinstance(m, Heading):
        return seq, us, K_HEADING, (m.heading_rad, 0.0, 0.0)
    if isinstance(m, Accel):
        return seq, us, K_ACCEL, (m.fx_mps2, m.fy_mps2, m.fz_mps2)
    if isinstance(m, AngularRate):
        return seq, us, K_RATES, (m.p_radps, m.q_radps, m.r_radps)
    if isinstance(m, PositionFix):
        return seq, us, K_POSITION, (m.x_m, m.y_m, 0.0)
    assert isinstance(m, BoardStatus)
    return seq, us, K_STATUS, (0.0, 0.0, 0.0)


def assert_same_frames(want: list[Frame], got: list[Frame], t: float) -> None:
    assert [f[:3] for f in got] == [f[:3] for f in want], f"t={t}: seq, µs or kind differ"
    for (_, _, kind, w), (_, _, _, g) in zip(want, got, strict=True):
        if kind == K_ACCEL:  # Rᵀ g: numpy's matmul, written out in the kernel
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12, err_msg=f"t={t}")
        else:
            assert g == w, f"t={t}: kind {kind}: {g} != {w}"


def run_both(cfg: BoardConfig, seed: int, times: FloatArray) -> tuple[list[Frame], CompiledBoard]:
    """Step BoardEmulation and CompiledBoard at ``times``, checking each step's frames and
    next_due; returns all the frames and the compiled board."""
    eta, nu, nu_dot = truth(times)
    py = BoardEmulation(cfg, lambda b: None, seed)
    frames: list[Frame] = []
    py.direct = lambda seq, us, m: frames.append(as_frame(seq, us, m))
    nb = CompiledBoard(cfg, seed, float(times[-1] - times[0]))
    for k, t in enumerate(times):
        n0 = len(frames)
        assert py.step(float(t), eta[k], nu[k], nu_dot[k]) == 0  # direct: no bytes
        got = nb.step(float(t), eta[k], nu[k], nu_dot[k])
        assert_same_frames(frames[n0:], got, float(t))
        assert nb.next_due == py._next_due, f"t={t}"
    # the same normals consumed: the next one is the generator's next draw
    assert nb.normals[nb.bi[I_NORM]] == py.rng.standard_normal()
    for i, s in enumerate(STREAMS):
        assert nb.bi[I_SENT + i] == py.sent[s]
    return frames, nb


def test_kinds_are_the_estimators_sources() -> None:
    assert [K_PRESSURE, K_ATTITUDE, K_HEADING, K_ACCEL, K_RATES, K_POSITION] == [
        Source.PRESSURE, Source.ATTITUDE, Source.HEADING, Source.ACCEL, Source.RATES,
        Source.POSITION]  # fmt: skip
    assert [Source[s.upper()] for s in STREAMS] == list(range(6))
    assert len(Source) == K_STATUS


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_same_frames_as_board_emulation_every_ms(name: str) -> None:
    cfg = CONFIGS[name]()
    times = hil_times(round(DURATION_S / DT))
    frames, nb = run_both(cfg, 7, times)
    kinds = {f[2] for f in frames}
    enabled = {i for i, s in enumerate(STREAMS) if getattr(cfg, s).enabled}
    assert kinds == enabled | {K_STATUS}
    for i, s in enumerate(STREAMS):  # every sample of each stream's grid, none skipped
        m = getattr(cfg, s)
        n = sum(f[2] == i for f in frames)
        assert not m.enabled or abs(n - DURATION_S * m.rate_hz) <= 2 + m.latency_s * m.rate_hz
    assert [f[0] for f in frames] == [k & 0xFFFF for k in range(len(frames))]
    assert nb.bf[F_NEXT_DUE] > times[-1]


@pytest.mark.parametrize("name", ["shipped", "latency", "quiet"])
def test_same_frames_when_stepped_irregularly(name: str) -> None:
    times = irregular_times(3)
    assert np.diff(times).max() > 2.0
    frames, _ = run_both(CONFIGS[name](), 11, times)
    assert len(frames) > 1000
    frames, _ = run_both(CONFIGS[name](), 12, half_us_times())
    assert frames[0][1] == 7812  # sampled at 7812.5 µs: rounded to even


def test_seq_wraps_at_u16() -> None:
    """70 s of the latency board (over 65 536 frames): seq wraps as the Python's."""
    cfg = dataclasses.replace(latency_board(), accel=StreamModel(rate_hz=1000.0,
                                                                 noise_std=0.02))
    frames, _ = run_both(cfg, 5, hil_times(70_000))
    assert len(frames) > 0x10000 and frames[-1][0] == (len(frames) - 1) & 0xFFFF


def test_running_out_of_normals_is_an_error_and_reads_none_past_the_end() -> None:
    cfg = shipped_board()
    nb = CompiledBoard(cfg, 1, duration_s=0.5)  # normals for 1.5 s (the margin)
    times = hil_times(3000)
    eta, nu, nu_dot = truth(times)
    with pytest.raises(RuntimeError, match="normals ran out"):
        for k, t in enumerate(times):
            nb.step(float(t), eta[k], nu[k], nu_dot[k])
    assert 1.5 <= t < 2.0
    assert nb.bi[I_ERR] == ERR_NORMALS and nb.bi[I_NORM] <= nb.normals.size
    out = np.zeros(8, dtype=np.int64)
    r = board_step_nb(float(t) + 1.0, eta[0], nu[0], nu_dot[0], nb.bf, nb.bi, nb.normals,
                      nb.qf, nb.qi, out, out.copy(), out.copy(), np.zeros((8, 3)), 0)  # fmt: skip
    assert r == ERR_NORMALS  # sticky


def test_a_full_out_buffer_is_an_error() -> None:
    nb = CompiledBoard(shipped_board(), 1, duration_s=1.0)
    eta, nu, nu_dot = truth(np.array([0.0]))
    out = np.zeros(2, dtype=np.int64)
    r = board_step_nb(0.0, eta[0], nu[0], nu_dot[0], nb.bf, nb.bi, nb.normals, nb.qf, nb.qi,
                      out, out.copy(), out.copy(), np.zeros((2, 3)), 0)  # fmt: skip
    assert r == ERR_OUT_FULL and nb.bi[I_ERR] == ERR_OUT_FULL  # 5 frames due at the start


def test_remainder_is_math_remainder() -> None:
    rng = np.random.default_rng(0)
    xs = [*(rng.standard_normal(20_000) * 10.0), *(rng.standard_normal(2000) * 1e6), 0.0, -0.0,
          math.pi, -math.pi, 3.0, 5.0, -3.0, -5.0, 1.0, math.inf, -math.inf, math.nan]
    for y in (2.0 * math.pi, 2.0, -2.0):
        for x in xs:
            w, g = math.remainder(x, y) if math.isfinite(x) else math.nan, _remainder_nb(x, y)
            assert (math.isnan(w) and math.isnan(g)) or (w == g and math.copysign(
                1.0, w) == math.copysign(1.0, g)), (x, y, w, g)  # fmt: skip


# --- the clock mapping ---------------------------------------------------------------------

US = 1_000_000
Event = tuple[int, float, int, bool]  # board µs (raw u32), host rx s, seq, timing


def stream(h0: float, n: int, b0: float, seq0: int, latency: float = 0.002, dt: float = 0.01,
           pos_every: int = 0) -> list[Event]:  # fmt: skip
    """``n`` frames every ``dt`` from board time ``b0`` (s), seq ``seq0``, received
    ``latency`` later from host time ``h0`` (s); every ``pos_every``-th a position fix
    valid 0.1 s before."""
    out: list[Event] = []
    for k in range(n):
        b, h, s = b0 + k * dt, h0 + k * dt + latency, (seq0 + k) & 0xFFFF if seq0 >= 0 else -1
        out.append((round(b * US) & 0xFFFFFFFF, h, s, True))
        if pos_every and k % pos_every == pos_every - 1:
            out.append((round((b - 0.1) * US) & 0xFFFFFFFF, h, s, False))
    return out


def scripted_events() -> list[Event]:
    """The cases of tests/service/test_board_clock.py, one after the other."""
    ev: list[Event] = [(round(4.0 * US), 99.0, -1, False)]  # a fix before any timing frame
    ev += stream(100.0, 200, 5.0, 7, pos_every=10)  # normal, with position fixes
    ev += [(round(605.5 * US), 102.002, 207, True)]  # a lone frame from the future: outlier
    ev += [(round(5.0 * US), 102.005, 208, False)]  # a fix while pending: NaN
    ev += stream(102.01, 50, 7.01, 208)
    ev += [(round(3.0 * US), 102.55, 258, True)]  # back 4 s: a candidate
    ev += [(round(900.0 * US), 102.56, 259, True)]  # fits neither: the next candidate
    ev += stream(102.57, 50, 7.57, 260)  # the old mapping again: outlier x2
    ev += stream(103.3, 60, 0.001, 0, pos_every=7)  # board reset: seq and clock restart
    ev += stream(104.0, 30, 0.71, 60, latency=0.001)
    ev += stream(104.4, 60, 20.0, 90)  # the clock jumps forward for good
    ev += stream(105.1, 60, 10.0, 150)  # and back for good
    ev += [(round(10.59 * US), 105.7 + k * 0.01, 210 + k, True) for k in range(80)]  # stuck
    ev += stream(106.5, 300, 10.6, 290, pos_every=25)  # the late window catches up
    ev += [(round(13.6 * US) + US, 109.6, 590, False)]  # a fix from the future: NaN
    ev += [(round((13.6 + k * 0.01) * US), 110.5, 591 + k, True) for k in range(100)]  # backlog
    # the u32 wrap of the board clock, seq wrapping at 0xFFFF (no restart) on the way
    ev += stream(111.0, 60, 4294.7, 65_500, pos_every=9)  # 4294.967296 s: wraps at 27
    ev += stream(111.6, 20, 4295.3, 24, latency=0.05)  # host rx later: h - last_host > 0
    ev += [(round(4295.5 * US) & 0xFFFFFFFF, 111.7, 44, True)]  # host clock steps back
    ev += stream(111.81, 20, 4295.61, 45)
    ev += stream(112.1, 30, 4295.9, -1)  # seq unknown: no restart test
    return ev


def exact_tie_events() -> list[Event]:
    """With drift_ppm = 0: a candidate exactly as early as the mapping (both fit, equally
    late: the old one is kept); a seq gap across its wrap; a re-sync on a frame older than
    the candidate (the newest board time stays the candidate's)."""
    ev = stream(100.0, 64, 0.0, 65_000)
    ev += stream(100.64, 32, 0.64, 300)  # 1036 frames lost across the wrap: no restart
    tie = (round(0.96 * US), 100.96 + 0.001, 332, True)  # the least late: the offset
    ev += [tie, (tie[0], tie[1], 2, True)]  # seq back, same stamp: a candidate = the offset
    ev += stream(100.97, 30, 0.97, 3)
    ev += [(round(20.0 * US), 101.3, 40, True)]  # forward: a candidate at 20 s
    ev += [(round(19.75 * US), 101.35, 41, True)]  # fits it only, older: re-sync
    ev += [(round(19.46 * US), 101.4, 42, True)]  # > 0.5 s before 20 s: back
    ev += stream(101.45, 64, 19.5, 43)
    return ev


def random_events(seed: int, n: int = 6000) -> list[Event]:
    """Segments of steady streams with random resets, jumps, outliers, stalls, stuck
    clocks, fixes and seq gaps, board time anywhere in the u32 range."""
    rng = np.random.default_rng(seed)
    ev: list[Event] = []
    h = 50.0
    b = float(rng.uniform(0.0, 2**32 / US))
    seq = int(rng.integers(0, 0x10000))
    while len(ev) < n:
        k = int(rng.integers(1, 120))
        lat = float(rng.choice([0.001, 0.002, 0.02, 0.09, 0.15]))
        ev += stream(h, k, b, seq, latency=lat, dt=float(rng.choice([0.005, 0.01, 0.02])),
                     pos_every=int(rng.choice([0, 3, 11])))  # fmt: skip
        h += k * 0.01 + float(rng.uniform(0.0, 0.05))
        b += k * 0.01
        seq = (seq + k) & 0xFFFF
        what = rng.integers(0, 8)
        if what == 0:  # reset
            b, seq = float(rng.uniform(0.0, 0.01)), 0
        elif what == 1:  # jump for good
            b += float(rng.choice([-30.0, -0.7, -0.3, 0.3, 0.8, 40.0]))
        elif what == 2:  # a lone outlier (or two)
            for _ in range(int(rng.integers(1, 3))):
                ev.append((round((b + float(rng.uniform(-100, 100))) * US) & 0xFFFFFFFF, h,
                           seq, True))  # fmt: skip
                seq = (seq + 1) & 0xFFFF
        elif what == 3:  # the clock sticks
            for _ in range(int(rng.integers(10, 150))):
                ev.append((round(b * US) & 0xFFFFFFFF, h, seq, True))
                h += 0.01
                seq = (seq + 1) & 0xFFFF
        elif what == 4:  # a host stall: a backlog received at once
            for _ in range(int(rng.integers(10, 100))):
                ev.append((round(b * US) & 0xFFFFFFFF, h + 0.5, seq, True))
                b += 0.01
                seq = (seq + 1) & 0xFFFF
            h += 0.5
        elif what == 5:  # seq back a little (no reset) or a gap
            seq = (seq + int(rng.choice([-20, -10, -3, 50, 3000]))) & 0xFFFF
        elif what == 6:  # seq unknown for a while
            for _ in range(int(rng.integers(1, 30))):
                ev.append((round(b * US) & 0xFFFFFFFF, h, -1, bool(rng.integers(0, 2))))
                b += 0.01
                h += 0.01
    return ev


def assert_same_mapping(events: list[Event], **kw: float) -> BoardClockMapper:
    py, nb = BoardClockMapper(**kw), CompiledClockMapper(**kw)
    for i, (us, h, seq, timing) in enumerate(events):
        w = py.host_time(us, h, seq, timing)
        g = nb.host_time(us, h, seq, timing)
        assert (math.isnan(w) and math.isnan(g)) or w == g, (i, us, h, seq, timing, w, g)
        assert (nb.resyncs, nb.dropped, nb.last_resync, nb.last_resync_shift_s) == (
            py.resyncs, py.dropped, py.last_resync, py.last_resync_shift_s), i
    return py


def test_clock_mapper_scripted_cases() -> None:
    py = assert_same_mapping(scripted_events())
    assert py.resyncs >= 4 and py.dropped >= 5


def test_clock_mapper_exact_ties() -> None:
    py = assert_same_mapping(exact_tie_events(), drift_ppm=0.0)
    assert py.resyncs >= 2


def test_clock_mapper_random_cases() -> None:
    seen: set[ClockEvent] = set()
    for seed in range(6):
        for kw in ({}, {"jump_s": 0.25, "late_s": 0.05, "window_s": 0.5, "drift_ppm": 1000.0}):
            py = BoardClockMapper(**kw)
            events = random_events(seed)
            assert_same_mapping(events, **kw)
            for us, h, seq, timing in events:  # which re-syncs this set of cases makes
                r = py.resyncs
                py.host_time(us, h, seq, timing)
                if py.resyncs != r:
                    seen.add(py.last_resync)
    assert seen == {ClockEvent.SEQ_RESTART, ClockEvent.BACKWARDS, ClockEvent.FORWARD,
                    ClockEvent.LATE}  # fmt: skip


# --- the kernels from compiled code ----------------------------------------------------------


@njit
def _episode_nb(times, eta, nu, nu_dot, bf, bi, normals, qf, qi, out_seq, out_us, out_kind,
                out_val, cs, host):  # fmt: skip
    """Every step through board_step_nb, each frame mapped 2 ms after its step."""
    n = 0
    for k in range(times.shape[0]):
        if times[k] < bf[F_NEXT_DUE]:
            continue
        n0 = n
        n = board_step_nb(times[k], eta[k], nu[k], nu_dot[k], bf, bi, normals, qf, qi,
                          out_seq, out_us, out_kind, out_val, n)  # fmt: skip
        if n < 0:
            return n
        for i in range(n0, n):
            host[i] = clock_host_time_nb(cs, out_us[i], times[k] + 0.002, out_seq[i],
                                         out_kind[i] != K_POSITION)  # fmt: skip
    return n


def test_kernels_called_from_compiled_code() -> None:
    cfg = latency_board()
    times = hil_times(5000)
    eta, nu, nu_dot = truth(times)
    nb = CompiledBoard(cfg, 3, 5.0)
    N = 4000
    seq, us, kind = (np.zeros(N, dtype=np.int64) for _ in range(3))
    val, host = np.zeros((N, 3)), np.zeros(N)
    n = _episode_nb(times, eta, nu, nu_dot, nb.bf, nb.bi, nb.normals, nb.qf, nb.qi, seq, us,
                    kind, val, clock_state(), host)  # fmt: skip
    assert n > 2000
    py = BoardEmulation(cfg, lambda b: None, 3)
    mapper = BoardClockMapper()
    frames: list[Frame] = []
    want_host: list[float] = []
    py.direct = lambda s, u, m: frames.append(as_frame(s, u, m))
    for k, t in enumerate(times):
        n0 = len(frames)
        py.step(float(t), eta[k], nu[k], nu_dot[k])
        for f in frames[n0:]:
            want_host.append(mapper.host_time(f[1], float(t) + 0.002, f[0], f[2] != K_POSITION))
    got: list[Frame] = [(int(seq[i]), int(us[i]), int(kind[i]),
                         (float(val[i, 0]), float(val[i, 1]), float(val[i, 2])))
                        for i in range(n)]  # fmt: skip
    assert_same_frames(frames, got, math.nan)
    assert host[:n].tolist() == want_host
