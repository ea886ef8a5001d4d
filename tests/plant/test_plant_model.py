"""hil_sim.plant: dynamics (numpy vs numba), energy, RK4 order, errors, current, restoring."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controller.kinematics import EulerSingularityError, rzyx
from hil_sim.plant import (
    INPUT_SIZE,
    U_CURRENT,
    U_P,
    U_TAU,
    Plant,
    PlantParams,
    dynamics,
    dynamics_fast,
    make_input,
    plant_step_us_median,
    rk4_step,
    rk4_step_reference,
)

PAPER = PlantParams.paper()


def _coupled_params(rng: np.random.Generator) -> PlantParams:
    """A non-diagonal SPD mass matrix with restoring on: exercises every term."""
    A = rng.normal(size=(6, 6)) * 5
    M = np.diag([141.78, 178.51, 159.39, 49.25, 44.0, 57.82]) + A @ A.T
    return dataclasses.replace(PAPER, M=M).with_restoring(
        W_N=1300.0, B_N=1280.0, r_g_m=[0.01, -0.02, 0.08], r_b_m=[0.0, 0.01, -0.02]
    )


def _random_state(rng: np.random.Generator) -> np.ndarray:
    eta = np.concatenate([rng.normal(size=3) * 5, rng.uniform(-1.2, 1.2, size=3)])
    return np.concatenate([eta, rng.normal(size=6)])


def _kinetic_energy(x: np.ndarray, params: PlantParams) -> float:
    nu = x[6:]
    return 0.5 * float(nu @ params.M @ nu)  # J


# --- parameters -------------------------------------------------------------------------


def test_paper_params() -> None:
    np.testing.assert_array_equal(np.diag(PAPER.M), [141.78, 178.51, 159.39, 49.25, 44, 57.82])
    np.testing.assert_array_equal(PAPER.D_lin, [5.8, 47.1, 33.5, 0, 0, 20.73])
    np.testing.assert_array_equal(PAPER.D_quad, [36.76, 246.43, 238.5, 40, 80, 40.5])
    np.testing.assert_allclose(PAPER.M_inv @ PAPER.M, np.eye(6), atol=1e-15)
    assert PAPER.restoring_enabled is False
    with pytest.raises(ValueError, match="read-only"):
        PAPER.M[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER.W_N = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"M": np.triu(np.ones((6, 6))) + 6 * np.eye(6)}, "symmetric"),
        ({"M": -np.eye(6)}, "positive definite"),
        ({"M": np.eye(5)}, r"shape \(6, 6\)"),
        ({"D_lin": -np.ones(6)}, ">= 0"),
        ({"D_quad": np.full(6, np.nan)}, "finite"),
        ({"W_N": -1.0}, ">= 0"),
    ],
)
def test_params_validation(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(PAPER, **change)


# --- numpy reference vs numba fast path --------------------------------------------------


@pytest.mark.parametrize("coupled", [False, True])
def test_numba_equals_numpy(coupled: bool) -> None:
    rng = np.random.default_rng(10)
    params = _coupled_params(rng) if coupled else PAPER
    for _ in range(200):
        x = _random_state(rng)
        u = make_input(rng.normal(size=6) * 30, rng.normal(size=6) * 5, rng.normal(size=3) * 0.5)
        ref = dynamics(0.0, x, u, params)
        fast = dynamics_fast(0.0, x, u, params)
        np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
        dt = float(rng.uniform(0.001, 0.05))
        np.testing.assert_allclose(
            rk4_step(0.0, x, u, dt, params),
            rk4_step_reference(0.0, x, u, dt, params),
            rtol=1e-12,
            atol=1e-12,
        )


def test_rk4_stage_sines_match_math_to_a_few_ulp() -> None:
    """The RK4 stages take sin/cos of a step of at most 1 mrad from the start angle's by the
    addition theorem and a series; every value agrees with math.sin/cos to 1e-15, over
    angles up to ±π and steps across the 1-mrad edge (where it switches to math)."""
    from hil_sim.plant import _SMALL_STEP_RAD, _sincos_step

    rng = np.random.default_rng(12)
    worst = 0.0
    for a0 in rng.uniform(-math.pi, math.pi, 400):
        s0, c0 = math.sin(a0), math.cos(a0)
        for d in np.concatenate([rng.uniform(-1.2, 1.2, 20) * _SMALL_STEP_RAD, [0.0]]):
            a = a0 + d
            s, c = _sincos_step(a, s0, c0, a0)
            worst = max(worst, abs(s - math.sin(a)), abs(c - math.cos(a)))
    assert worst < 1e-15, worst


def test_small_step_rk4_equals_the_numpy_reference() -> None:
    """1-kHz steps at up to a few rad/s: most stages' angles move by under 1 mrad and take
    their sines from the step's start, the rest call math; the result is the reference's."""
    rng = np.random.default_rng(13)
    params = _coupled_params(rng)
    for _ in range(200):
        x = _random_state(rng)
        x[9:] *= 0.5  # rad/s
        u = make_input(rng.normal(size=6) * 30, rng.normal(size=6) * 5, rng.normal(size=3) * 0.5)
        np.testing.assert_allclose(rk4_step(0.0, x, u, 0.001, params),
                                   rk4_step_reference(0.0, x, u, 0.001, params),
                                   rtol=1e-13, atol=1e-13)  # fmt: skip


def test_plant_class_equals_rk4_step() -> None:
    rng = np.random.default_rng(11)
    x0 = _random_state(rng)
    plant = Plant(PAPER, x0)
    x = x0.copy()
    t, dt = 0.0, 0.02
    for _ in range(50):
        tau, p, vc = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3) * 0.2
        got = plant.step(t, dt, tau, p, vc)
        x = rk4_step(t, x, make_input(tau, p, vc), dt, PAPER)
        t += dt
        np.testing.assert_array_equal(got, x)
    assert plant.t == pytest.approx(50 * dt)
    s = plant.state
    s[0] = 1e9  # a copy: the plant is unaffected
    assert plant.state[0] != 1e9


# --- physics ------------------------------------------------------------------------------


def test_unforced_damped_plant_loses_kinetic_energy_monotonically() -> None:
    rng = np.random.default_rng(12)
    for params in (PAPER, _coupled_params(rng)):
        params = dataclasses.replace(params, restoring_enabled=False)
        x = np.concatenate([np.zeros(6), rng.normal(size=6)])
        u = make_input(np.zeros(6))
        energy = [_kinetic_energy(x, params)]
        for _ in range(1000):
            x = rk4_step(0.0, x, u, 0.01, params)
            energy.append(_kinetic_energy(x, params))
        e = np.array(energy)
        assert (np.diff(e) < 0).all()
        assert e[-1] < 0.05 * e[0]


def test_undamped_plant_conserves_kinetic_energy() -> None:
    """C(nu) does no work (in the jitted kernel too): without damping 1/2 nu^T M nu is
    constant up to the integration error."""
    rng = np.random.default_rng(13)
    params = dataclasses.replace(
        _coupled_params(rng), D_lin=np.zeros(6), D_quad=np.zeros(6), restoring_enabled=False
    )
    x = np.concatenate([np.zeros(6), 0.5 * rng.normal(size=6)])
    e0 = _kinetic_energy(x, params)
    u = make_input(np.zeros(6))
    for _ in range(500):
        x = rk4_step(0.0, x, u, 0.01, params)
    assert _kinetic_energy(x, params) == pytest.approx(e0, rel=1e-8)
    assert np.abs(x[6:]).max() > 0.1  # it is still moving


def _decay_error(dt: float, dof: int) -> float:
    """Linear damping only in one DOF: nu(t) = nu0 exp(-t d/m), eta(t) = nu0 m/d (1 - ...)."""
    m = float(PAPER.M[dof, dof])
    d = m  # N*s/m: decay rate 1/s
    d_lin = np.zeros(6)
    d_lin[dof] = d
    params = dataclasses.replace(PAPER, D_lin=d_lin, D_quad=np.zeros(6))
    x = np.zeros(12)
    x[6 + dof] = 1.0
    t_end = 2.0
    u = make_input(np.zeros(6))
    n = round(t_end / dt)
    for k in range(n):
        x = rk4_step(k * dt, x, u, dt, params)
    rate = d / m
    exact = np.zeros(12)
    exact[6 + dof] = math.exp(-rate * t_end)
    exact[dof] = (1.0 - math.exp(-rate * t_end)) / rate
    return float(np.abs(x - exact).max())


@pytest.mark.parametrize("dof", [0, 5])  # surge (position), yaw (through T(theta))
def test_rk4_is_fourth_order(dof: int) -> None:
    errors = [_decay_error(dt, dof) for dt in (0.1, 0.05, 0.025)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert errors[-1] < 1e-8
    for r in ratios:
        assert 15.0 < r < 17.0, (errors, ratios)


def test_disturbance_sign_is_subtracted() -> None:
    """Paper's convention M nu_dot + ... + P = tau: +P pushes like -tau."""
    x = np.zeros(12)
    p = np.array([10.0, 0, 0, 0, 0, 2.0])
    xd = dynamics(0.0, x, make_input(np.zeros(6), p), PAPER)
    assert xd[6] == pytest.approx(-10.0 / 141.78)
    assert xd[11] == pytest.approx(-2.0 / 57.82)
    xd_tau = dynamics(0.0, x, make_input(p), PAPER)
    np.testing.assert_allclose(xd_tau, -xd, atol=1e-15)


def test_vehicle_drifting_with_current_feels_no_force() -> None:
    vc_ned = np.array([0.3, -0.2, 0.05])
    eta = np.array([1.0, 2.0, 3.0, 0.1, -0.2, 0.7])
    nu = np.concatenate([rzyx(*eta[3:]).T @ vc_ned, np.zeros(3)])
    x = np.concatenate([eta, nu])
    u = make_input(np.zeros(6), None, vc_ned)
    for f in (dynamics, dynamics_fast):
        xd = f(0.0, x, u, PAPER)
        np.testing.assert_allclose(xd[6:], 0.0, atol=1e-15)
        np.testing.assert_allclose(xd[:3], vc_ned, atol=1e-15)


def test_current_drags_vehicle_at_rest_in_body_axes() -> None:
    x = np.zeros(12)
    x[5] = math.pi / 2  # heading east: a north current comes from the vehicle's port side
    xd = dynamics(0.0, x, make_input(np.zeros(6), None, [0.5, 0.0, 0.0]), PAPER)
    assert xd[7] < -1e-3  # pushed towards body -y (port), i.e. north
    assert abs(xd[6]) < 1e-15


def test_rotating_in_a_current_keeps_the_ned_drift() -> None:
    """With a yaw rate the body-frame current rotates: nu_dot has the -omega x v_c term, so a
    vehicle drifting with the current keeps drifting with it while it turns."""
    vc_ned = np.array([0.4, 0.1, 0.0])
    x = np.zeros(12)
    x[6:9] = vc_ned  # psi = 0: body = NED
    x[11] = 0.3  # rad/s yaw
    params = dataclasses.replace(PAPER, D_lin=PAPER.D_lin * [1, 1, 1, 1, 1, 0], D_quad=np.zeros(6))
    plant = Plant(params, x)
    for k in range(200):
        plant.step(k * 0.01, 0.01, np.zeros(6), None, vc_ned)
    s = plant.state
    np.testing.assert_allclose(rzyx(*s[3:6]) @ s[6:9], vc_ned, atol=1e-9)
    assert s[5] == pytest.approx(0.6, abs=1e-9)


def test_restoring_forces_signs() -> None:
    params = PAPER.with_restoring(W_N=1300.0, B_N=1275.0, r_g_m=[0, 0, 0.05], r_b_m=[0, 0, 0])
    x = np.zeros(12)
    xd = dynamics(0.0, x, make_input(np.zeros(6)), params)
    assert xd[8] == pytest.approx(25.0 / 159.39)  # heavy: sinks (z down)
    x[3] = 0.2  # roll starboard down
    assert dynamics(0.0, x, make_input(np.zeros(6)), params)[9] < 0  # rights itself
    x[3], x[4] = 0.0, 0.2  # nose up
    assert dynamics(0.0, x, make_input(np.zeros(6)), params)[10] < 0
    x[4] = 0.0
    assert dynamics(0.0, x, make_input(np.zeros(6)), PAPER)[8] == 0.0  # off in the paper


# --- errors -------------------------------------------------------------------------------


def test_singularity_raises_in_numpy_and_numba_paths() -> None:
    x = np.zeros(12)
    x[4] = math.pi / 2
    u = make_input(np.zeros(6))
    plant = Plant(PAPER)
    plant.reset(x)
    for call in (
        lambda: dynamics(0.0, x, u, PAPER),
        lambda: dynamics_fast(0.0, x, u, PAPER),
        lambda: rk4_step(0.0, x, u, 0.01, PAPER),
        lambda: rk4_step_reference(0.0, x, u, 0.01, PAPER),
        lambda: plant.step(0.0, 0.01, np.zeros(6)),
    ):
        with pytest.raises(EulerSingularityError, match="singular"):
            call()
    np.testing.assert_array_equal(plant.state, x)


def test_pitching_through_90_deg_raises_instead_of_nan() -> None:
    x = np.zeros(12)
    x[10] = 1.0  # rad/s pitch rate
    plant = Plant(PAPER, x)
    tau = np.array([0, 0, 0, 0, 80.0, 0])  # N*m, keeps pitching
    with pytest.raises(EulerSingularityError, match="theta"):
        for k in range(10_000):
            plant.step(k * 0.01, 0.01, tau)
    state = plant.state
    assert np.isfinite(state).all()
    assert 1.2 < abs(state[4]) < math.pi / 2


@pytest.mark.parametrize(("index", "name"), [(2, r"tau\[2\]"), (7, r"P\[1\]"), (13, r"current")])
def test_nonfinite_input_raises(index: int, name: str) -> None:
    x = np.zeros(12)
    u = make_input(np.zeros(6))
    u[index] = math.nan
    for call in (
        lambda: dynamics(0.0, x, u, PAPER),
        lambda: dynamics_fast(0.0, x, u, PAPER),
        lambda: rk4_step(0.0, x, u, 0.01, PAPER),
    ):
        with pytest.raises(ValueError, match=name):
            call()
    plant = Plant(PAPER)
    bad = np.zeros(6)
    bad[1] = math.inf
    with pytest.raises(ValueError, match=r"tau\[1\]"):
        plant.step(0.0, 0.01, bad)
    np.testing.assert_array_equal(plant.state, np.zeros(12))


def test_nonfinite_state_dt_and_overflow_raise() -> None:
    u = make_input(np.zeros(6))
    x = np.zeros(12)
    x[6] = math.nan
    with pytest.raises(ValueError, match="state"):
        rk4_step(0.0, x, u, 0.01, PAPER)
    with pytest.raises(ValueError, match="state"):
        dynamics(0.0, x, u, PAPER)
    for dt in (0.0, -0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            rk4_step(0.0, np.zeros(12), u, dt, PAPER)
    with pytest.raises(ValueError, match="non-finite state"):
        rk4_step(0.0, np.zeros(12), make_input(np.full(6, 1e300)), 0.1, PAPER)


def test_input_shape_is_checked() -> None:
    with pytest.raises(ValueError, match="make_input"):
        rk4_step(0.0, np.zeros(12), np.zeros(6), 0.01, PAPER)
    with pytest.raises(ValueError, match="make_input"):
        dynamics(0.0, np.zeros(12), np.zeros(12), PAPER)
    with pytest.raises(ValueError, match=r"\(12,\)"):
        dynamics_fast(0.0, np.zeros(6), np.zeros(INPUT_SIZE), PAPER)


def test_make_input_layout() -> None:
    u = make_input(np.arange(6.0), np.arange(6.0) + 10, [20.0, 21.0, 22.0])
    np.testing.assert_array_equal(u[U_TAU], np.arange(6.0))
    np.testing.assert_array_equal(u[U_P], np.arange(6.0) + 10)
    np.testing.assert_array_equal(u[U_CURRENT], [20.0, 21.0, 22.0])
    np.testing.assert_array_equal(make_input(np.ones(6))[6:], 0.0)


def test_benchmark_helper_reports_a_plausible_time() -> None:
    us = plant_step_us_median(n=2000)
    assert math.isfinite(us)
    assert 0.0 < us < 100.0  # target 15 us; generous for a loaded CI machine
    with pytest.raises(ValueError):
        plant_step_us_median(n=0)
