"""The vehicle default's adaptation learns: a constant disturbance ends up in f̂ (not in a
standing error), the leakage and projections keep it bounded, and the changes from the
paper are off unless configured (the paper's cases are untouched)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.config import ControllerKind, load_system_config
from controller.config.loader import ConfigValueError
from controller.control.laws import make_control_law

ALL = np.ones(6, dtype=bool)
SYSTEM = load_system_config()
M = np.array(SYSTEM.vehicle.mass_diag)


def hold_against(kind: ControllerKind, disturbance: np.ndarray, T: float = 40.0,
                 noise: float = 0.002, seed: int = 1, **rafsmc: object) -> dict[str, np.ndarray]:
    """Hold η_d = 0 on η̈ = a_dist + τ̄/M (the nominal mass, no damping) at 200 Hz with noisy
    rates; returns the final f̂ (the law's signal), the error and τ̄ over the last 10 s."""
    cc = SYSTEM.controller
    if rafsmc:
        cc = dataclasses.replace(cc, rafsmc=dataclasses.replace(cc.rafsmc, **rafsmc))
    law = make_control_law(dataclasses.replace(cc, kind=kind), SYSTEM.vehicle)
    rng = np.random.default_rng(seed)
    dt = 0.005
    eta, eta_dot = np.zeros(6), np.zeros(6)
    z = np.zeros(6)
    errs, taus = [], []
    n = int(T / dt)
    for k in range(n):
        meas = eta_dot + rng.normal(0.0, noise, 6)
        tau = law.step(k * dt, dt, eta.copy(), meas, z, z, z, ALL).copy()
        acc = disturbance + tau / M
        eta_dot = eta_dot + acc * dt
        eta = eta + eta_dot * dt
        if k * dt > T - 10.0:
            errs.append(eta.copy())
            taus.append(tau)
    return {"f_hat": np.array(law.signals.get("f_hat", np.zeros(6))), "err": np.array(errs),
            "tau": np.array(taus), "law": law}  # type: ignore[dict-item]


def test_a_constant_disturbance_is_learnt_by_f_hat_not_left_as_an_error() -> None:
    d = np.array([0.03, -0.03, 0.094, 0.02, -0.02, 0.02])  # m/s², rad/s² (0.094: 15 N / M_z)
    r = hold_against(ControllerKind.RAFSMC, d)
    f_hat = r["f_hat"]
    # f̂ has taken up (nearly) all of it: τ̄ = −f̂/ĝ with ĝ = 1/M, so f̂ → d
    np.testing.assert_allclose(f_hat, d, rtol=0.2)
    # and the standing error is small: a PD alone would leave d/(κλ)
    # and the standing error is small: a PD alone would leave d/(κλ): 2-6 cm, 1-2 mrad here
    mean_err = np.abs(r["err"].mean(axis=0))
    assert (mean_err[:2] < 0.005).all() and mean_err[2] < 0.001, mean_err
    assert (mean_err[3:] < 0.0005).all(), mean_err


def test_the_paper_s_dead_zone_on_the_layer_leaves_the_adaptation_inert() -> None:
    """What main did: adapting only outside the boundary layer, f̂ never moves at hold."""
    d = np.array([0.0, 0.0, 0.094, 0.0, 0.0, 0.0])
    r = hold_against(ControllerKind.RAFSMC, d, adapt_in_boundary_layer=True,
                     dead_zone=(0.0,) * 6)  # fmt: skip
    assert abs(r["f_hat"][2]) < 0.01  # inert
    assert abs(r["err"][:, 2].mean()) > 0.005  # and the error stands


def test_under_pure_noise_the_adaptive_states_stay_small_and_inside_their_sets() -> None:
    """No disturbance, rate noise 4x the estimator's (5 mm/s, 5 mrad/s), 2 minutes: the
    noise that leaks through the dead zone moves Θ̂_f a little, the leakage holds it."""
    r = hold_against(ControllerKind.RAFSMC, np.zeros(6), T=120.0, noise=0.005)
    law = r["law"]
    cfg = SYSTEM.controller.rafsmc
    assert cfg is not None
    centre = law.theta_f.shape[1] // 2  # the rule at s = 0: the learnt offset
    assert np.abs(law.theta_f[:, centre]).max() < 0.02  # m/s², rad/s²
    assert np.abs(law.theta_f).max() < 0.25  # the rules beside it learn a slope; bound 2
    assert (law.theta_m >= np.array(cfg.g_min)[:, None]).all()
    assert (law.theta_m <= np.array(cfg.g_max)[:, None]).all()
    assert (law.sigma >= np.array(cfg.sigma_min)).all()
    assert np.sqrt(np.mean(r["err"] ** 2, axis=0)).max() < 0.002


@pytest.mark.parametrize("kind", [ControllerKind.AFSMC2, ControllerKind.PID])
def test_the_baselines_also_remove_a_standing_offset(kind: ControllerKind) -> None:
    d = np.array([0.03, -0.03, 0.094, 0.02, -0.02, 0.02])
    r = hold_against(kind, d, T=60.0)
    mean_err = np.abs(r["err"].mean(axis=0))
    assert (mean_err[:3] < 0.005).all() and (mean_err[3:] < 0.002).all(), (kind, mean_err)


def test_dead_zone_and_the_layer_dead_zone_are_exclusive() -> None:
    cfg = SYSTEM.controller.rafsmc
    assert cfg is not None
    with pytest.raises(ConfigValueError, match="dead_zone"):
        dataclasses.replace(cfg, adapt_in_boundary_layer=True)


def test_paper_cases_keep_the_paper_s_laws() -> None:
    from hil_sim.paper import PAPER_CASES, load_paper_case

    for name in PAPER_CASES:
        c = load_paper_case(name).controller
        law_cfg = getattr(c, c.kind.value)
        for field in ("dead_zone", "leakage_f", "leakage_m", "disturbance_feedforward_hz"):
            if hasattr(law_cfg, field):
                assert not any(getattr(law_cfg, field)), (name, field)
        assert not getattr(law_cfg, "nominal_model", False), name


def test_pid_feed_forward_is_the_nominal_mass_times_the_reference_acceleration() -> None:
    cc = SYSTEM.controller
    law = make_control_law(dataclasses.replace(cc, kind=ControllerKind.PID), SYSTEM.vehicle)
    z = np.zeros(6)
    acc = np.array([0.1, -0.1, 0.2, 0.05, -0.05, 0.1])
    tau = law.step(0.0, 0.0, z, z, z, z, acc, ALL)
    np.testing.assert_allclose(tau, M * acc, rtol=1e-12)
