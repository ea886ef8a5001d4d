"""RAFSMC's disturbance feed-forward (``[controller.rafsmc] disturbance_feedforward_hz``):
f̂ = f_nom + low-pass(d̂) + Ω(s)ᵀΘ̂_f, d̂ the estimator's acceleration the nominal model does
not explain. Exact on the kernel's filter, off where the cut-off is 0, restarted out of
closed loop, and in closed loop it takes a step disturbance out faster than Θ̂_f alone."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from controller.config import ControllerKind, load_system_config
from controller.control import kernels as kn
from controller.control.laws import make_control_law
from controller.estimation import StateEstimator
from controller.estimation.estimator import NominalModel
from controller.service.pipeline import ControlPipeline
from controller.supervision.modes import VehicleMode

SYSTEM = load_system_config()
M = np.array(SYSTEM.vehicle.mass_diag)
ALL = np.ones(6, dtype=bool)
Z = np.zeros(6)
DT = 0.005


def rafsmc(hz: tuple[float, ...]) -> Any:
    cc = SYSTEM.controller
    assert cc.rafsmc is not None
    cc = dataclasses.replace(cc, kind=ControllerKind.RAFSMC,
                             rafsmc=dataclasses.replace(cc.rafsmc,
                                                        disturbance_feedforward_hz=hz))  # fmt: skip
    return make_control_law(cc, SYSTEM.vehicle)


def test_the_vehicle_file_feeds_depth_and_the_angles_forward_not_x_y() -> None:
    hz = SYSTEM.controller.rafsmc.disturbance_feedforward_hz  # type: ignore[union-attr]
    assert hz[0] == hz[1] == 0.0
    assert all(h > 0.0 for h in hz[2:])


def test_the_filter_is_first_order_and_enters_f_hat_and_tau() -> None:
    law, plain = rafsmc((0.0, 0.0, 1.0, 0.0, 0.0, 0.0)), rafsmc((0.0,) * 6)
    d = np.array([0.3, -0.2, 0.05, 0.1, 0.0, 0.0])
    law.vectors[kn.V_DHAT] = d
    plain.vectors[kn.V_DHAT] = d
    alpha = 1.0 - math.exp(-2.0 * math.pi * 1.0 * DT)
    law.step(0.0, DT, Z, Z, Z, Z, Z, ALL)
    assert law.vectors[kn.V_DHAT_F, 2] == alpha * 0.05
    assert (law.vectors[kn.V_DHAT_F, [0, 1, 3, 4, 5]] == 0.0).all()  # cut-off 0: off
    for k in range(1, 600):  # 3 s: 19 time constants of a 1-Hz filter
        tau = law.step(k * DT, DT, Z, Z, Z, Z, Z, ALL)
        tau_plain = plain.step(k * DT, DT, Z, Z, Z, Z, Z, ALL)
    assert abs(law.vectors[kn.V_DHAT_F, 2] - 0.05) < 1e-9
    assert abs(law.f_hat[2] - (law.f_prior[2] + 0.05)) < 1e-9  # Θ̂_f at 0: s = 0 throughout
    # s = 0: no robust term; τ̄ = ĝ u/(ε0 + ĝ²) with u = −f̂: d̂ costs −d̂/ĝ of τ̄
    g = law.g_hat[2]
    expect = -0.05 * g / (SYSTEM.controller.rafsmc.eps0 + g * g)  # type: ignore[union-attr]
    assert abs((tau[2] - tau_plain[2]) - expect) < 1e-6 * abs(expect)
    assert (tau[[0, 1, 3, 4, 5]] == tau_plain[[0, 1, 3, 4, 5]]).all()


def test_a_dof_out_of_closed_loop_restarts_its_filter() -> None:
    law = rafsmc((0.0, 0.0, 1.0, 1.0, 1.0, 1.0))
    law.vectors[kn.V_DHAT] = 0.1
    for k in range(100):
        law.step(k * DT, DT, Z, Z, Z, Z, Z, ALL)
    assert law.vectors[kn.V_DHAT_F, 2] > 0.09
    off = ALL.copy()
    off[2] = False
    law.step(1.0, DT, Z, Z, Z, Z, Z, off)
    assert law.vectors[kn.V_DHAT_F, 2] == 0.0
    assert law.vectors[kn.V_DHAT_F, 3] > 0.09
    held = law.vectors[kn.V_DHAT_F, 3]
    law.vectors[kn.V_DHAT, 3] = math.nan  # never from the estimator; never into τ̄: held
    tau = law.step(1.005, DT, Z, Z, Z, Z, Z, ALL)
    assert law.vectors[kn.V_DHAT_F, 3] == held and np.isfinite(tau).all()
    law.reset()  # a new arming: nothing of the last dive is fed forward
    assert (law.vectors[kn.V_DHAT_F] == 0.0).all()


def test_the_feed_forward_is_bounded_like_the_rules() -> None:
    law = rafsmc((0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    law.vectors[kn.V_DHAT, 2] = 50.0  # an accelerometer glitch through the filter's d
    for k in range(2000):
        law.step(k * DT, DT, Z, Z, Z, Z, Z, ALL)
    limit = SYSTEM.controller.rafsmc.theta_f_max  # type: ignore[union-attr]
    assert abs(law.vectors[kn.V_DHAT_F, 2] - limit) < 1e-9


def test_disarmed_or_with_nothing_closed_the_pipeline_restarts_the_feed_forward() -> None:
    eta = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    d = np.array([0.0, 0.0, -0.4, 0.2, 0.0, 0.0])
    none = np.zeros(6, dtype=bool)
    for mode in (VehicleMode.DISARMED, VehicleMode.MANUAL):
        p = ControlPipeline(SYSTEM)
        for k in range(400):
            p.compute(k * DT, DT, VehicleMode.TRACK, eta, Z, ALL, eta, Z, Z, Z, False, none,
                      False, False, d)  # fmt: skip
        assert p.law.vectors[kn.V_DHAT_F, 2] < -0.3
        p.compute(2.0, DT, mode, eta, Z, ALL, eta, Z, Z, Z, False, none, False, False, Z)
        assert (p.law.vectors[kn.V_DHAT_F] == 0.0).all(), mode
        p.compute(2.005, DT, VehicleMode.TRACK, eta, Z, ALL, eta, Z, Z, Z, False, none, False,
                  False, Z)  # fmt: skip
        assert np.abs(p.tau_bar).max() < 1e-9, (mode, p.tau_bar)  # no kick on re-arming


def hold_step(hz: float, mass_scale: float) -> tuple[float, float]:
    """Hold depth against a 0.08 m/s² step (≈ 13 N) at 2 s on η̈ = a + τ̄/(scale·M) with the
    observer's d̂ = η̈ − τ̄/M of the last cycle; returns the largest |z error| (m) and the
    mean error over the last 5 s."""
    law = rafsmc((0.0, 0.0, hz, 0.0, 0.0, 0.0))
    m_true = mass_scale * M
    eta, eta_dot, acc, tau = np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)
    errs = []
    n = int(20.0 / DT)
    for k in range(n):
        law.vectors[kn.V_DHAT] = acc - tau / M
        tau = law.step(k * DT, DT, eta.copy(), eta_dot.copy(), Z, Z, Z, ALL).copy()
        a_dist = 0.08 if k * DT >= 2.0 else 0.0
        acc = np.zeros(6)
        acc[2] = a_dist + tau[2] / m_true[2]
        eta_dot = eta_dot + acc * DT
        eta = eta + eta_dot * DT
        errs.append(eta[2])
    e = np.array(errs)
    return float(np.abs(e).max()), float(e[-int(5.0 / DT):].mean())


def test_in_closed_loop_it_takes_a_step_out_faster_on_a_heavy_and_a_light_vehicle() -> None:
    for scale in (1.4, 0.6):
        peak_off, mean_off = hold_step(0.0, scale)
        peak_on, mean_on = hold_step(1.0, scale)
        assert peak_on < 0.5 * peak_off, (scale, peak_on, peak_off)
        # Θ̂_f alone still carries ≈ 1 mm after 18 s (dead zone, leakage); d̂ takes it out
        assert abs(mean_on) < 1e-3 and abs(mean_on) < abs(mean_off), (scale, mean_on, mean_off)


def test_the_pipeline_hands_the_estimators_disturbance_to_the_law() -> None:
    cfg = SYSTEM
    p = ControlPipeline(cfg)
    d = np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
    eta = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    args = (DT, VehicleMode.TRACK, eta, Z, ALL, eta, Z, Z, Z, False,
            np.zeros(6, dtype=bool), False, False)  # fmt: skip
    p.compute(0.0, *args, Z)
    without = p.tau_bar.copy()
    p.compute(DT, *args, d)
    assert (p.law.vectors[kn.V_DHAT] == d).all()
    assert p.tau_bar[2] < without[2]  # f̂ up: less downward force


def test_the_estimator_reports_its_filters_d_on_valid_dofs_only() -> None:
    est = StateEstimator(SYSTEM.estimator, NominalModel.from_vehicle(SYSTEM.vehicle))
    rng = np.random.default_rng(3)
    push = np.array([0.0, 0.0, 8.0, 0.0, 0.0, 0.0])  # N down, commanded; the vehicle stays put
    for k in range(300):
        t = k * 0.01
        est.on_command(t, push)
        est.on_attitude(t, rng.normal(0.0, 0.003), rng.normal(0.0, 0.003))
        est.on_heading(t, 0.2 + rng.normal(0.0, 0.005))  # (noisy: a constant stream is frozen)
        est.on_pressure(t, 101_325.0 + 2.0 * 1025.0 * 9.80665 + rng.normal(0.0, 20.0), 12.0)
        ax, ay, az = rng.normal(0.0, 0.01, 3)
        est.on_accel(t, ax, ay, -9.80665 + az)
    out = est.estimate(3.0)
    X = est.state[6]
    assert out.valid[2] and not out.valid[0]  # no position fix yet: x, y invalid
    assert (out.disturbance[out.valid] == X[out.valid, 2]).all()
    assert (out.disturbance[~out.valid] == 0.0).all()
    # the push the model expects (8 N / M_z ≈ 0.05 m/s² down) is not seen: something holds it
    assert abs(out.disturbance[2] + 8.0 / M[2]) < 0.01, out.disturbance[2]


def test_the_estimators_command_model_is_needed_only_when_rafsmc_flies() -> None:
    from controller.config.loader import ConfigValueError

    kinematic = dataclasses.replace(SYSTEM.estimator, command_model=False)
    pid = dataclasses.replace(SYSTEM.controller, kind=ControllerKind.PID)
    dataclasses.replace(SYSTEM, controller=pid, estimator=kinematic)  # the table unused: fine
    try:
        dataclasses.replace(SYSTEM, estimator=kinematic)
    except ConfigValueError as e:
        assert "disturbance_feedforward_hz" in str(e) and "command_model" in str(e)
    else:
        raise AssertionError("RAFSMC's feed-forward on a kinematic estimator was accepted")
