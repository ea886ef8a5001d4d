"""Reference generators: exact derivatives, minimum-jerk endpoints, helix, setpoints."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from controller.config.loader import ConfigValueError
from controller.guidance.references import (
    Helix,
    Hold,
    PaperHeave,
    Reference,
    SetpointConfig,
    SetpointFollower,
    SetpointOutOfBoundsError,
    Waypoints,
    quintic_coefficients,
)

DEG = math.pi / 180.0


def sample(ref: Reference, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p, v, a = np.full(6, np.nan), np.full(6, np.nan), np.full(6, np.nan)
    ref.sample(t, p, v, a)
    return p, v, a


def assert_exact_derivatives(ref: Reference, times: np.ndarray, h: float = 1e-5) -> None:
    """Central differences of p and v match v and a (O(h²) error; O(h) at a knot,
    where the jerk of a minimum-jerk profile steps)."""
    for t in times:
        _, v, a = sample(ref, t)
        pp, vp, _ = sample(ref, t + h)
        pm, vm, _ = sample(ref, t - h)
        np.testing.assert_allclose((pp - pm) / (2 * h), v, atol=1e-6, err_msg=f"t={t}")
        np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-6, err_msg=f"t={t}")


def wp_reference() -> Waypoints:
    return Waypoints(
        [
            (0.0, [0, 0, 0, 0, 0, 170 * DEG]),
            (10.0, [5, -2, 3, 0.1, -0.1, -170 * DEG]),
            (25.0, [5, 4, 1, 0, 0, 90 * DEG]),
        ],
        t0_s=100.0,
    )


def test_hold_is_constant() -> None:
    eta = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    p, v, a = sample(Hold(eta), 5.0)
    np.testing.assert_array_equal(p, eta)
    assert not v.any() and not a.any()


def test_paper_heave_values_and_derivatives() -> None:
    ref = PaperHeave()
    p, v, a = sample(ref, 10.0)  # half a period: z = A (1 − cos π) = 2 m
    assert p[2] == pytest.approx(2.0)
    assert v[2] == pytest.approx(0.0, abs=1e-12)
    assert a[2] == pytest.approx(-((0.1 * math.pi) ** 2))
    assert not np.delete(p, 2).any()
    assert_exact_derivatives(ref, np.linspace(0.5, 40.0, 37))
    held = PaperHeave(hold=[1, 2, 5, 0, 0, 1], t0_s=3.0)
    p, v, a = sample(held, 1.0)  # before t0: held at rest
    np.testing.assert_array_equal(p, [1, 2, 5, 0, 0, 1])
    assert sample(held, 13.0)[0][2] == pytest.approx(7.0)


def test_waypoints_exact_derivatives() -> None:
    ref = wp_reference()
    times = np.concatenate([np.linspace(99.0, 126.0, 55), [100.0, 110.0, 125.0]])
    # at the knots themselves the central difference straddles two segments: still C²
    assert_exact_derivatives(ref, times)


def test_waypoints_min_jerk_endpoints_rest_and_positions() -> None:
    ref = wp_reference()
    for t_rel, k in ((0.0, 0), (10.0, 1), (25.0, 2)):
        for eps in (-1e-9, 0.0, 1e-9):
            p, v, a = sample(ref, 100.0 + t_rel + eps)
            np.testing.assert_allclose(p, ref.etas[k], atol=1e-7)
            np.testing.assert_allclose(v, 0.0, atol=1e-7)
            np.testing.assert_allclose(a, 0.0, atol=1e-6)
    # the classical profile: halfway is halfway, peak speed 1.875 d / T
    p, v, _ = sample(ref, 105.0)
    np.testing.assert_allclose(p[:3], [2.5, -1.0, 1.5], atol=1e-12)
    assert v[0] == pytest.approx(1.875 * 5.0 / 10.0)
    # after the end: held
    p, v, a = sample(ref, 1e6)
    np.testing.assert_array_equal(p, ref.etas[-1])
    assert not v.any() and not a.any()


def test_waypoints_yaw_goes_the_short_way() -> None:
    ref = wp_reference()
    yaws = np.array([sample(ref, t)[0][5] for t in np.linspace(100.0, 110.0, 201)])
    assert np.all(np.diff(yaws) >= -1e-12)  # 170° → 190° (= −170°): increasing, 20° only
    assert yaws[-1] == pytest.approx(190 * DEG)
    assert ref.etas[2, 5] == pytest.approx(90 * DEG)  # 190° → 90°: back 100°, not on 260°


def test_waypoints_durations_and_errors() -> None:
    ref = Waypoints([(2.0, [0] * 6), (3.0, [1, 0, 0, 0, 0, 0])], durations=True, t0_s=1.0)
    assert ref.times_s == (3.0, 6.0)
    assert sample(ref, 6.0)[0][0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="must be >"):
        Waypoints([(1.0, [0] * 6), (1.0, [0] * 6)])
    with pytest.raises(ValueError, match="finite"):
        Waypoints([(0.0, [0, 0, math.nan, 0, 0, 0])])
    with pytest.raises(ValueError, match="at least one"):
        Waypoints([])


def test_quintic_general_boundary_conditions() -> None:
    rng = np.random.default_rng(0)
    p0, v0, a0, p1 = (rng.normal(size=6) for _ in range(4))
    T = 2.7
    C = quintic_coefficients(p0, v0, a0, p1, T)
    taus = np.array([0.0, T])
    for i in range(6):
        poly = np.polynomial.Polynomial(C[i])
        np.testing.assert_allclose(poly(taus), [p0[i], p1[i]], atol=1e-12)
        np.testing.assert_allclose(poly.deriv()(taus), [v0[i], 0.0], atol=1e-12)
        np.testing.assert_allclose(poly.deriv(2)(taus), [a0[i], 0.0], atol=1e-11)


@pytest.mark.parametrize("omega", [0.2, -0.3])
def test_helix_geometry_and_derivatives(omega: float) -> None:
    ref = Helix((10.0, -5.0, 2.0), 3.0, 0.1, omega, phase_rad=0.4, t0_s=50.0)
    for t in np.linspace(40.0, 90.0, 41):
        p, v, a = sample(ref, t)
        assert math.hypot(p[0] - 10.0, p[1] + 5.0) == pytest.approx(3.0)
        assert p[2] == pytest.approx(2.0 + 0.1 * (t - 50.0))
        assert math.hypot(v[0], v[1]) == pytest.approx(3.0 * abs(omega))
        # tangent yaw: the heading of the horizontal velocity
        assert math.cos(p[5] - math.atan2(v[1], v[0])) == pytest.approx(1.0)
        assert v[5] == omega
        # centripetal acceleration R Ω² towards the axis
        to_axis = np.array([10.0 - p[0], -5.0 - p[1]]) / 3.0
        np.testing.assert_allclose(a[:2], 3.0 * omega**2 * to_axis, atol=1e-12)
    assert_exact_derivatives(ref, np.linspace(40.0, 90.0, 21))
    p, v, _ = sample(Helix((0, 0, 0), 1.0, 0.0, omega, yaw_rad=1.2), 3.0)
    assert p[5] == 1.2 and v[5] == 0.0
    with pytest.raises(ValueError, match="tangent"):
        Helix((0, 0, 0), 1.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="radius"):
        Helix((0, 0, 0), 0.0, 0.1, 0.1)


# --------------------------------------------------------------------------- setpoints


def follower() -> SetpointFollower:
    return SetpointFollower(SetpointConfig(), [0, 0, 1, 0, 0, 0], t0_s=0.0)


def test_setpoint_moves_within_limits_and_arrives_at_rest() -> None:
    cfg = SetpointConfig()
    f = follower()
    target = np.array([4.0, -2.0, 6.0, 0.1, 0.0, 3.0])
    T = f.set_target(1.0, target)
    assert f.within_limits
    assert cfg.min_duration_s <= T
    ts = np.linspace(1.0, 1.0 + T, 2001)
    vs = np.array([sample(f, t)[1] for t in ts])
    accs = np.array([sample(f, t)[2] for t in ts])
    assert (np.abs(vs).max(axis=0) <= np.array(cfg.max_speed) * (1 + 1e-9)).all()
    assert (np.abs(accs).max(axis=0) <= np.array(cfg.max_accel) * (1 + 1e-6)).all()
    # the binding DOF reaches its limit: the move is not needlessly slow
    ratio_v = np.abs(vs).max(axis=0) / np.array(cfg.max_speed)
    ratio_a = np.abs(accs).max(axis=0) / np.array(cfg.max_accel)
    assert max(ratio_v.max(), ratio_a.max()) == pytest.approx(1.0, rel=1e-3)
    p, v, a = sample(f, 1.0 + T + 5.0)
    np.testing.assert_allclose(p, target, atol=1e-9)
    assert not v.any() and not a.any()
    assert f.arrival_time_s == pytest.approx(1.0 + T)
    assert_exact_derivatives(f, np.linspace(0.5, 2.0 + T, 40))


def test_setpoint_retarget_midcourse_is_smooth() -> None:
    f = follower()
    f.set_target(0.0, [3.0, 0, 1, 0, 0, 0])
    t_switch = 4.0
    before = sample(f, t_switch)
    assert before[1][0] > 0.1  # moving
    f.set_target(t_switch, [-2.0, 1.0, 2.0, 0, 0, 0])
    after = sample(f, t_switch)
    for x, y in zip(before, after, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-12)  # position, rate and acceleration
    assert_exact_derivatives(f, np.linspace(t_switch + 1e-3, t_switch + 40.0, 60))
    # reversing at speed: no single quintic complies, so it brakes, then goes: in limits
    assert f.within_limits
    cfg = SetpointConfig()
    ts = np.linspace(t_switch, f.arrival_time_s, 4001)
    vs = np.array([sample(f, t)[1] for t in ts])
    accs = np.array([sample(f, t)[2] for t in ts])
    assert (np.abs(vs).max(axis=0) <= np.array(cfg.max_speed) * (1 + 1e-6)).all()
    assert (np.abs(accs).max(axis=0) <= np.array(cfg.max_accel) * (1 + 1e-3)).all()
    p, v, a = sample(f, f.arrival_time_s + 1e-9)
    np.testing.assert_allclose(p, [-2.0, 1.0, 2.0, 0, 0, 0], atol=1e-9)
    assert not v.any() and not a.any()


def test_setpoint_streamed_small_steps_stay_in_limits() -> None:
    # a MAVLink-like stream at 10 Hz of targets moving at 0.3 m/s: the follower replans
    # from its own state every time and stays smooth and within limits
    cfg = SetpointConfig()
    f = follower()
    vs, accs = [], []
    for k in range(300):
        t = 0.1 * k
        f.set_target(t, [0.03 * k, 0, 1, 0, 0, 0])
        for dt in (0.0, 0.05):
            _, v, a = sample(f, t + dt)
            vs.append(v[0])
            accs.append(a[0])
    assert max(np.abs(vs)) <= cfg.max_speed[0] * (1 + 1e-6)
    assert max(np.abs(accs)) <= cfg.max_accel[0] * (1 + 1e-3)
    assert np.mean(vs[-100:]) == pytest.approx(0.3, rel=0.1)


def test_setpoint_yaw_short_way_and_mask() -> None:
    f = SetpointFollower(SetpointConfig(), [0, 0, 1, 0, 0, 170 * DEG])
    f.set_target(0.0, [9.0, 9.0, 9.0, 0, 0, -170 * DEG], mask=[0, 0, 0, 0, 0, 1])
    p, _, _ = sample(f, 1e3)
    assert p[5] == pytest.approx(190 * DEG)  # 20° through 180°, not 340° back
    np.testing.assert_allclose(p[:5], [0, 0, 1, 0, 0])  # unmasked DOF keep their target


@pytest.mark.parametrize(
    ("eta", "dof"),
    [
        ([0, 0, -0.5, 0, 0, 0], "z"),  # above the surface
        ([0, 0, 150.0, 0, 0, 0], "z"),
        ([101.0, 0, 1, 0, 0, 0], "x"),
        ([0, -101.0, 1, 0, 0, 0], "y"),
        ([0, 0, 1, 0.5, 0, 0], "roll"),
        ([0, 0, 1, 0, -0.5, 0], "pitch"),
        ([0, 0, 1, 0, 0, math.nan], "yaw"),
    ],
)
def test_setpoint_out_of_bounds_refused(eta: list[float], dof: str) -> None:
    f = follower()
    f.set_target(0.0, [1, 1, 2, 0, 0, 0])
    before = sample(f, 2.0)
    with pytest.raises(SetpointOutOfBoundsError, match=f"setpoint refused: {dof} = ") as exc:
        f.set_target(1.0, eta)
    assert exc.value.dof == dof
    after = sample(f, 2.0)  # the current move goes on unchanged
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(f.target, [1, 1, 2, 0, 0, 0])


def test_setpoint_config_rules() -> None:
    with pytest.raises(ConfigValueError, match="position_min_m"):
        SetpointConfig(position_min_m=(0.0, 0.0, 10.0), position_max_m=(1.0, 1.0, 5.0))
    with pytest.raises(SetpointOutOfBoundsError):
        SetpointFollower(SetpointConfig(), [0, 0, -1, 0, 0, 0])


@pytest.mark.parametrize("make", [
    lambda: Waypoints([(0.0, np.zeros(6)), (5.0, [1.0, 0.0, 2.0, 0.0, 0.0, 3.0]),
                       (12.0, [1.0, -2.0, 2.0, 0.1, 0.0, -3.0])], t0_s=3.0),
    lambda: Waypoints([(1.0, np.ones(6))]),
    lambda: Hold([0.0, 1.0, 2.0, 0.0, 0.0, 0.5]),
    lambda: PaperHeave(t0_s=2.0),
])  # fmt: skip
def test_sample_series_equals_sample_at_each_time(make: Any) -> None:
    """What the batch simulator asks once per episode is what the service asks per cycle."""
    ref = make()
    t = np.concatenate([np.arange(-1.0, 20.0, 0.005), [3.0, 8.0, 15.0, 15.0 + 1e-12]])
    p, v, a = (np.full((t.size, 6), np.nan) for _ in range(3))
    ref.sample_series(t, p, v, a)
    q, w, b = np.zeros(6), np.zeros(6), np.zeros(6)
    for i, ti in enumerate(t):
        ref.sample(float(ti), q, w, b)
        assert (p[i] == q).all() and (v[i] == w).all() and (a[i] == b).all(), ti


def test_a_segment_sample_is_the_quintic_and_rest_after_its_end() -> None:
    """The compiled segment sample (one call a cycle) is the quintic inside [0, T), the
    start before it, and exactly its end at rest (zero rate and acceleration) from T on."""
    from controller.guidance.references import _eval_segment, _quintic_eval_nb

    rng = np.random.default_rng(11)
    for _ in range(200):
        p0, v0, a0, p1 = (rng.uniform(-3.0, 3.0, 6) for _ in range(4))
        T = float(rng.uniform(0.5, 20.0))
        C = quintic_coefficients(p0, v0, a0, p1, T)
        tau = float(rng.choice([-0.3, 0.0, rng.uniform(0.0, T), T, T + 1.0]))
        got = [np.full(6, np.nan) for _ in range(3)]
        _eval_segment(C, T, tau, *got)
        want = [np.zeros(6) for _ in range(3)]
        _quintic_eval_nb(C, min(max(tau, 0.0), T), *want)
        if tau >= T:
            want[1][:] = 0.0
            want[2][:] = 0.0
            np.testing.assert_allclose(want[0], p1, rtol=1e-9, atol=1e-9)
        for g, w in zip(got, want, strict=True):
            assert g.tobytes() == w.tobytes()
