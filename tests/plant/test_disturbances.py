"""hil_sim.disturbances: seeded Gauss-Markov wrench, tether, current."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hil_sim.disturbances import (
    SERIES_STEPS,
    CurrentSettings,
    DisturbanceGenerator,
    DisturbanceSettings,
    RandomWrenchSettings,
    TetherFrame,
    TetherSettings,
)
from hil_sim.plant import Plant, PlantParams


def _run(gen: DisturbanceGenerator, n: int, dt: float) -> np.ndarray:
    out = np.empty((n, 6))
    for k in range(n):
        out[k] = gen.sample(k * dt, dt)
    return out


def test_same_seed_same_sequence_different_seed_differs() -> None:
    s = DisturbanceSettings.paper()
    a = _run(DisturbanceGenerator(s, seed=7), 2000, 0.01)
    b = _run(DisturbanceGenerator(s, seed=7), 2000, 0.01)
    c = _run(DisturbanceGenerator(s, seed=8), 2000, 0.01)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


class _PerStep:
    """The random wrench one draw per step, as sample() computed it before it drew ahead."""

    def __init__(self, gen: DisturbanceGenerator) -> None:
        self.g = gen
        self.reset()

    def reset(self) -> None:
        g = self.g
        self.rng = np.random.default_rng(g.seed)
        self.xi = np.zeros(6)
        self.rng.standard_normal(out=self.xi)
        self.state = g._mean + g._std * self.xi

    def sample(self, dt: float) -> np.ndarray:
        g = self.g
        p = np.clip(self.state, -g._bound, g._bound)
        if dt > 0.0:
            a = np.exp(-dt / g._tc)
            self.rng.standard_normal(out=self.xi)
            step = g._std * np.sqrt(1.0 - a * a) * self.xi
            self.state = g._mean + a * (self.state - g._mean) + step
        return p


def test_drawn_ahead_is_one_draw_per_step_through_dt_changes_and_resets() -> None:
    """sample() draws SERIES_STEPS steps at once: the numbers are those of one draw per step,
    bit for bit, across a series' end, a dt changed in the middle of a series (replayed from
    the saved state), dt = 0 (no advance), a reset, and random_wrench_series in between."""
    gen = DisturbanceGenerator(DisturbanceSettings.paper(), seed=11)
    ref = _PerStep(gen)
    plan = [(1e-3, SERIES_STEPS + 300), (5e-4, 7), (0.0, 2), (1e-3, 3), ("reset", 0),
            (1e-3, 12), (2e-3, SERIES_STEPS), (1e-3, 5)]  # fmt: skip
    n = 0
    for dt, steps in plan:
        if dt == "reset":
            gen.reset()
            ref.reset()
            continue
        for _ in range(steps):
            np.testing.assert_array_equal(gen.sample(0.0, dt), ref.sample(dt))
            n += 1
    series = gen.random_wrench_series(50, 1e-3)  # where sample() left off
    np.testing.assert_array_equal(series, np.array([ref.sample(1e-3) for _ in range(50)]))
    np.testing.assert_array_equal(gen.sample(0.0, 1e-3), ref.sample(1e-3))
    assert n > 2 * SERIES_STEPS


def test_reset_restarts_the_sequence() -> None:
    gen = DisturbanceGenerator(DisturbanceSettings.paper(), seed=3)
    a = _run(gen, 500, 0.01)
    gen.reset()
    np.testing.assert_array_equal(_run(gen, 500, 0.01), a)


def test_paper_bounds_are_respected_and_reached() -> None:
    gen = DisturbanceGenerator(DisturbanceSettings.paper(), seed=1)
    p = _run(gen, 40_000, 0.01)
    bound = np.array([5.0, 5.0, 15.0, 1.0, 1.0, 1.0])  # N, N*m
    assert (np.abs(p) <= bound).all()
    for i in (0, 1, 3, 4, 5):  # std = bound/2: the clip is active over 400 s
        assert np.abs(p[:, i]).max() == bound[i]
    assert np.abs(p).min(axis=0).max() < 0.1  # zero-mean processes cross zero


def test_gauss_markov_statistics_match_settings() -> None:
    """Unclipped: stationary std and autocorrelation exp(-lag/T) as configured, for any dt."""
    tc = 0.5  # s
    rw = RandomWrenchSettings(
        force_std_N=(2.0, 3.0, 4.0),
        force_time_constant_s=(tc, tc, tc),
        force_bound_N=(math.inf,) * 3,
        moment_std_Nm=(0.5, 0.5, 0.5),
        moment_time_constant_s=(tc, tc, tc),
        moment_bound_Nm=(math.inf,) * 3,
        force_mean_N=(1.0, 0.0, 0.0),
    )
    for dt in (0.05, 0.25):
        n = round(2500 / dt)
        p = _run(DisturbanceGenerator(DisturbanceSettings(random_wrench=rw), seed=5), n, dt)
        np.testing.assert_allclose(p.std(axis=0), [2.0, 3.0, 4.0, 0.5, 0.5, 0.5], rtol=0.1)
        assert p[:, 0].mean() == pytest.approx(1.0, abs=0.3)
        lag = round(tc / dt)
        z = p[:, 1] - p[:, 1].mean()
        rho = float(z[:-lag] @ z[lag:]) / float(z @ z)
        assert rho == pytest.approx(math.exp(-1.0), abs=0.06)


def test_no_random_part_gives_zero() -> None:
    gen = DisturbanceGenerator(DisturbanceSettings(), seed=0)
    np.testing.assert_array_equal(_run(gen, 10, 0.1), 0.0)


def test_tether_body_force_and_moment_with_paper_sign() -> None:
    tether = TetherSettings(force_N=(0.0, 0.0, -20.0), attachment_body_m=(-0.5, 0.0, 0.0))
    gen = DisturbanceGenerator(DisturbanceSettings(tether=tether), seed=0)
    # pull up (-z) at the stern: physical wrench [0, 0, -20, 0, -10, 0]; P is its negative
    np.testing.assert_allclose(gen.sample(0.0, 0.01), [0, 0, 20.0, 0, 10.0, 0], atol=1e-15)


def test_tether_ned_force_is_rotated_and_needs_attitude() -> None:
    tether = TetherSettings(force_N=(10.0, 0.0, 0.0), frame=TetherFrame.NED)
    gen = DisturbanceGenerator(DisturbanceSettings(tether=tether), seed=0)
    # heading east: a northward pull is a pull to port (-y body)
    p = gen.sample(0.0, 0.01, attitude_rad=[0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(p, [0, 10.0, 0, 0, 0, 0], atol=1e-14)
    with pytest.raises(ValueError, match="attitude"):
        gen.sample(0.0, 0.01)


def test_tether_slow_variation() -> None:
    tether = TetherSettings(
        force_N=(5.0, 0.0, 0.0), variation_amplitude_N=(2.0, 0.0, 0.0), variation_period_s=40.0
    )
    gen = DisturbanceGenerator(DisturbanceSettings(tether=tether), seed=0)
    np.testing.assert_allclose(gen.tether_force_body(10.0), [7.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(gen.tether_force_body(30.0), [3.0, 0, 0], atol=1e-12)


def test_current_constant_step_and_sine() -> None:
    cur = CurrentSettings(
        velocity_ned_mps=(0.2, 0.0, 0.0),
        step_time_s=5.0,
        step_delta_ned_mps=(0.0, 0.3, 0.0),
        sine_amplitude_ned_mps=(0.1, 0.0, 0.0),
        sine_period_s=100.0,
    )
    gen = DisturbanceGenerator(DisturbanceSettings(current=cur), seed=0)
    np.testing.assert_allclose(gen.current_ned(0.0), [0.2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(
        gen.current_ned(4.999), [0.2 + 0.1 * math.sin(2 * math.pi * 4.999 / 100), 0, 0]
    )
    np.testing.assert_allclose(gen.current_ned(25.0), [0.3, 0.3, 0], atol=1e-12)
    np.testing.assert_array_equal(
        DisturbanceGenerator(DisturbanceSettings(), 0).current_ned(3.0), 0.0
    )


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"force_std_N": (-1.0, 0.0, 0.0)}, ">= 0"),
        ({"moment_time_constant_s": (0.0, 1.0, 1.0)}, "positive"),
        ({"force_mean_N": (6.0, 0.0, 0.0)}, "mean"),
        ({"force_bound_N": (1.0, 1.0)}, "3 entries"),
        ({"moment_std_Nm": (math.nan, 0.0, 0.0)}, "finite"),
    ],
)
def test_settings_validation(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(RandomWrenchSettings.paper(), **change)


def test_sample_and_seed_validation() -> None:
    gen = DisturbanceGenerator(DisturbanceSettings.paper(), seed=0)
    for dt in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            gen.sample(0.0, dt)
    with pytest.raises(ValueError, match="t must be finite"):
        gen.sample(math.nan, 0.1)
    with pytest.raises(ValueError, match="seed"):
        DisturbanceGenerator(DisturbanceSettings.paper(), seed=-1)
    with pytest.raises(ValueError, match="period"):
        TetherSettings(force_N=(0.0, 0.0, 0.0), variation_period_s=0.0)
    a = gen.sample(0.0, 0.0)
    np.testing.assert_array_equal(gen.sample(0.0, 0.01), a)  # dt = 0 does not advance


def test_closed_with_plant_stays_finite_and_reproducible() -> None:
    settings = dataclasses.replace(
        DisturbanceSettings.paper(),
        tether=TetherSettings(force_N=(-3.0, 0.0, -2.0), attachment_body_m=(-0.6, 0.0, -0.2)),
        current=CurrentSettings(velocity_ned_mps=(0.2, 0.1, 0.0)),
    )
    finals = []
    for _ in range(2):
        gen = DisturbanceGenerator(settings, seed=42)
        plant = Plant(PlantParams.paper())
        dt = 0.01
        for k in range(2000):
            t = k * dt
            p = gen.sample(t, dt)
            plant.step(t, dt, np.zeros(6), p, gen.current_ned(t))
        finals.append(plant.state)
    assert np.isfinite(finals[0]).all()
    np.testing.assert_array_equal(finals[0], finals[1])
    assert np.hypot(finals[0][0], finals[0][1]) > 1.0  # drifted with the current


def test_ahead_rows_are_what_sample_returns_then_skip_keeps_the_sequence() -> None:
    """ahead() + skip() read the drawn series as sample() would, and the calls after go on
    with the same values; a tether (or a new dt) makes the next call sample()'s."""
    settings = DisturbanceSettings(random_wrench=RandomWrenchSettings.paper())
    a, b = DisturbanceGenerator(settings, seed=3), DisturbanceGenerator(settings, seed=3)
    dt = 0.001
    assert a.ahead(dt) is None  # nothing drawn yet: sample() draws
    want = [b.sample(0.0, dt) for _ in range(40)]
    got = [a.sample(0.0, dt)]
    ahead = a.ahead(dt)
    assert ahead is not None
    rows, first, stride, calls = ahead
    assert (first, stride) == (1, 1) and calls >= 30
    got += [rows[first + j * stride].copy() for j in range(30)]
    a.skip(30, stride)
    got += [a.sample(0.0, dt) for _ in range(9)]
    np.testing.assert_array_equal(np.array(got), np.array(want))
    assert a.ahead(2 * dt) is None
    calm = DisturbanceGenerator(DisturbanceSettings(), seed=0).ahead(dt)
    assert calm is not None and calm[2] == 0 and not calm[0].any()
    tether = TetherSettings(force_N=(5.0, 0.0, 0.0))
    assert DisturbanceGenerator(DisturbanceSettings(tether=tether), 0).ahead(dt) is None


def test_compiled_disturbance_is_the_numpy_formula() -> None:
    """hil_sim.simulator._disturbance_nb (what the truth trace's dist_accel and the
    simulator's disturbance_body read) against the formula in numpy: −P plus the current's
    change of the drag, then J(η) M⁻¹ F; with and without a current."""
    from controller.kinematics import jacobian_into
    from hil_sim.simulator import _disturbance_nb

    params = PlantParams.paper()
    d_lin, d_quad = np.array(params.D_lin), np.array(params.D_quad)
    m_inv = np.ascontiguousarray(params.M_inv)
    rng = np.random.default_rng(7)
    for k in range(200):
        x = rng.normal(0.0, 0.5, 12)
        p = rng.normal(0.0, 20.0, 6)
        current = rng.normal(0.0, 0.5, 3) if k % 2 else np.zeros(3)
        J = np.zeros((6, 6))
        force, accel = np.zeros(6), np.zeros(6)
        assert _disturbance_nb(x, p, current, J, d_lin, d_quad, m_inv, np.zeros(6), force,
                               accel) == 0  # fmt: skip
        Jr = jacobian_into(x[:6], np.zeros((6, 6)))
        f_ref = -p
        if current.any():
            v = x[6:9]
            vr = v - Jr[:3, :3].T @ current
            dl, dq = d_lin[:3], d_quad[:3]
            f_ref[:3] += (dl * v + dq * v * np.abs(v)) - (dl * vr + dq * vr * np.abs(vr))
        np.testing.assert_allclose(force, f_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(accel, Jr @ (m_inv @ f_ref), rtol=1e-10, atol=1e-12)
