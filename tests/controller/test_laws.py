"""Control laws on a decoupled 6-DOF plant η̈ = f(η, η̇, t) + g τ̄ they know nothing of."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controller.config import (
    ControllerConfig,
    ControllerKind,
    FuzzyConfig,
    RafsmcConfig,
    load_system_config,
)
from controller.control.laws import ControlLaw, Rafsmc, make_control_law

ALL = np.ones(6, dtype=bool)
G_TRUE = 1.0 / np.array([141.78, 178.51, 159.39, 49.25, 44.0, 57.82])


def f_true(eta: np.ndarray, eta_dot: np.ndarray, t: float) -> np.ndarray:
    # unknown drift: damping, a spring-like term and a slow disturbance
    return (
        -0.4 * eta_dot
        - 1.2 * eta_dot * np.abs(eta_dot)
        - 0.1 * np.sin(eta)
        + 0.05 * np.sin(0.3 * t + np.arange(6))
    )


def scalar_cfg(**over: object) -> RafsmcConfig:
    base = dict(
        k=(2.0,) * 6,
        lam=(2.0,) * 6,
        phi=(0.02,) * 6,
        eps0=1e-4,
        eps_m_bar=(0.01,) * 6,
        eps_f_bar=(0.5,) * 6,
        gamma_f=(2.0,) * 6,
        gamma_m=(1e-5,) * 6,
        mu0=0.1,
        gamma_0=(1e-3,) * 6,
        sigma0=(1.0,) * 6,
        sigma_min=(1e-3,) * 6,
        g_min=(1e-3,) * 6,
        g_max=(1.0,) * 6,
        theta_m0=(0.1,) * 6,
        fuzzy=FuzzyConfig(s_range=(0.5,) * 6),
    )
    base.update(over)
    return RafsmcConfig(**base)  # type: ignore[arg-type]


def simulate(law: ControlLaw, T: float = 40.0, dt: float = 1e-3) -> dict[str, np.ndarray]:
    n = int(T / dt)
    eta = np.zeros(6)
    eta_dot = np.zeros(6)
    s_hist = np.zeros((n, 6))
    e_hist = np.zeros((n, 6))
    for i in range(n):
        t = i * dt
        w = 0.2 + 0.05 * np.arange(6)
        eta_d = 0.5 * np.sin(w * t)
        eta_d_dot = 0.5 * w * np.cos(w * t)
        eta_d_ddot = -0.5 * w * w * np.sin(w * t)
        tau = law.step(t, dt, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, ALL)
        assert np.isfinite(tau).all()
        acc = f_true(eta, eta_dot, t) + G_TRUE * tau
        eta_dot = eta_dot + acc * dt
        eta = eta + eta_dot * dt
        s_hist[i] = law.s
        e_hist[i] = eta_d - eta
    return {"s": s_hist, "e": e_hist}


def test_rafsmc_drives_error_into_boundary_layer_and_stays_bounded() -> None:
    cfg = scalar_cfg()
    law = Rafsmc(cfg, np.full(6, 1e4))
    out = simulate(law)
    s_tail = np.abs(out["s"][-10000:])  # last 10 s
    phi = np.array(cfg.phi)
    # into the boundary layer (a small margin for the discrete loop) and staying there
    assert (s_tail.max(axis=0) <= 1.5 * phi).all(), s_tail.max(axis=0)
    e_tail = np.abs(out["e"][-10000:]).max(axis=0)
    assert (e_tail < 0.05).all(), e_tail
    sig = law.signals
    assert np.isfinite(sig["f_hat"]).all() and (np.abs(law.theta_f) <= cfg.theta_f_max).all()
    assert (law.theta_m >= 1e-3).all() and (law.theta_m <= 1.0).all()
    assert (sig["sigma"] >= 1e-3).all() and (sig["sigma"] <= 1.0).all()
    # f̂ actually learnt something: the fuzzy rules moved away from 0
    assert np.abs(law.theta_f).max() > 1e-2


def test_without_adaptation_the_error_is_larger() -> None:
    """The adaptive part matters: with a switching gain too small to dominate f, freezing
    the adaptation leaves a much larger error."""
    weak = (0.05,) * 6
    adaptive = simulate(Rafsmc(scalar_cfg(k=weak), np.full(6, 1e4)))
    frozen = simulate(
        Rafsmc(
            scalar_cfg(k=weak, gamma_f=(0.0,) * 6, gamma_m=(0.0,) * 6, gamma_0=(0.0,) * 6),
            np.full(6, 1e4),
        )
    )
    rms_a = np.sqrt(np.mean(adaptive["e"][-10000:] ** 2, axis=0))
    rms_f = np.sqrt(np.mean(frozen["e"][-10000:] ** 2, axis=0))
    assert (rms_a < 0.5 * rms_f).all(), (rms_a, rms_f)


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_every_law_tracks_on_the_same_interface(kind: ControllerKind) -> None:
    sysconf = load_system_config()
    cfg = dataclasses.replace(sysconf.controller, kind=kind)
    law = make_control_law(cfg, sysconf.vehicle)
    assert law.kind is kind
    out = simulate(law, T=30.0)
    e_tail = np.abs(out["e"][-5000:]).max(axis=0)
    # x, y: the vehicle's defaults are soft there (5 Hz position fixes), with a wide layer
    bound = np.array([0.3, 0.3, 0.15, 0.15, 0.15, 0.15])
    assert (e_tail < bound).all(), (kind, e_tail)
    assert "s" in law.signals and "tau_bar" in law.signals


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_extreme_inputs_never_give_nan_or_inf(kind: ControllerKind) -> None:
    sysconf = load_system_config()
    law = make_control_law(dataclasses.replace(sysconf.controller, kind=kind), sysconf.vehicle)
    z = np.zeros(6)
    for scale in (1e-300, 1.0, 1e6, 1e150, 1e300, -1e300):
        big = np.full(6, scale)
        for dt in (0.0, 1e-3, 10.0):
            tau = law.step(0.0, dt, z, z, big, big, big, ALL)
            assert np.isfinite(tau).all(), (scale, dt, tau)
            assert (np.abs(tau) <= np.array(sysconf.controller.output_limit)).all()
            for v in law.signals.values():
                assert np.isfinite(v).all()


def test_g_hat_towards_zero_stays_finite() -> None:
    law = Rafsmc(scalar_cfg(), np.full(6, 1e4))
    law.theta_m[:] = 1e-3  # at the projection floor: regularised inverse in play
    z = np.zeros(6)
    tau = law.step(0.0, 1e-3, z, z, np.full(6, 0.1), z, z, ALL)
    assert np.isfinite(tau).all()
    law.theta_m[:] = 0.0  # even if something bypassed the projection
    tau = law.step(0.0, 1e-3, z, z, np.full(6, 0.1), z, z, ALL)
    assert np.isfinite(tau).all()


def test_non_finite_input_gives_zero_output_and_no_adaptation() -> None:
    law = Rafsmc(scalar_cfg(), np.full(6, 1e4))
    z = np.zeros(6)
    law.step(0.0, 1e-3, z, z, np.full(6, 0.3), z, z, ALL)
    theta = law.theta_f.copy()
    bad = z.copy()
    bad[2] = np.nan
    tau = law.step(0.0, 1e-3, bad, z, np.full(6, 0.3), z, z, ALL)
    assert (tau == 0.0).all()
    assert law.input_faults == 1
    np.testing.assert_array_equal(law.theta_f, theta)


def test_dt_zero_does_not_adapt() -> None:
    law = Rafsmc(scalar_cfg(), np.full(6, 1e4))
    z = np.zeros(6)
    law.step(0.0, 0.0, z, z, np.full(6, 0.3), z, z, ALL)
    assert (law.theta_f == 0.0).all()
    assert (law.sigma == 1.0).all()


def test_inactive_dof_get_zero_and_do_not_adapt() -> None:
    law = Rafsmc(scalar_cfg(), np.full(6, 1e4))
    z = np.zeros(6)
    active = np.array([True, True, False, True, True, True])
    tau = law.step(0.0, 1e-3, z, z, np.full(6, 0.3), z, z, active)
    assert tau[2] == 0.0 and tau[0] != 0.0
    assert (law.theta_f[2] == 0.0).all() and (law.theta_f[0] != 0.0).any()


def test_yaw_error_is_taken_the_short_way() -> None:
    law = Rafsmc(scalar_cfg(), np.full(6, 1e4))
    z = np.zeros(6)
    eta = z.copy()
    eta[5] = np.pi - 0.1
    eta_d = z.copy()
    eta_d[5] = -np.pi + 0.1
    law.step(0.0, 0.0, eta, z, eta_d, z, z, ALL)
    assert law.e[5] == pytest.approx(0.2)


def test_controller_config_requires_gains_for_its_kind() -> None:
    from controller.config.loader import ConfigValueError

    with pytest.raises(ConfigValueError, match="needs a \\[pid\\] table"):
        ControllerConfig(kind=ControllerKind.PID)


@pytest.mark.parametrize("kind", ["rafsmc", "afsmc2", "smc", "pid"])
def test_set_gain_acts_as_a_law_built_with_that_gain(kind: str) -> None:
    """A live gain change (the ground station's PARAM_SET) gives the output of a law
    configured with that gain from the start: every derived copy follows."""
    from controller.config import ControllerKind, load_system_config

    base = load_system_config()
    ctrl = dataclasses.replace(base.controller, kind=ControllerKind(kind))
    live = make_control_law(ctrl, base.vehicle)
    rng = np.random.default_rng(3)
    eta, eta_dot = rng.normal(scale=0.3, size=6), rng.normal(scale=0.1, size=6)
    z, on = np.zeros(6), np.ones(6, dtype=bool)
    for attr, _unit in live.TUNABLE:
        v = float(live.gain(attr)[2]) * 1.7
        live.set_gain(attr, 2, v)
        gains = getattr(ctrl, kind)
        vals = list(getattr(gains, attr))
        vals[2] = v
        gains = dataclasses.replace(gains, **{attr: tuple(vals)})
        ctrl = dataclasses.replace(ctrl, **{kind: gains})
    fresh = make_control_law(ctrl, base.vehicle)
    live.reset()
    a = live.step(0.0, 0.005, eta, eta_dot, z, z, z, on).copy()
    b = fresh.step(0.0, 0.005, eta, eta_dot, z, z, z, on).copy()
    np.testing.assert_array_equal(a, b)


def test_set_gain_rejects_unknown_names_and_bad_values() -> None:
    from controller.config import load_system_config

    c = load_system_config()
    law = make_control_law(c.controller, c.vehicle)
    with pytest.raises(ValueError, match="no tunable gain 'kp'"):
        law.set_gain("kp", 0, 1.0)
    for bad in (math.nan, math.inf, -1.0, 0.0):
        with pytest.raises(ValueError, match="not a valid gain"):
            law.set_gain("phi", 0, bad)
    with pytest.raises(ValueError, match="out of range"):
        law.set_gain("k", 6, 1.0)
