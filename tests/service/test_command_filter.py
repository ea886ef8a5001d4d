"""The pipeline's command filter ([controller] command_filter_hz): a first-order low-pass
of τ̄ on the DOF it names, nothing on the others, restarted when a DOF leaves closed loop;
and the commanded wrench the pipeline hands the estimator."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np

from controller.config import ConfigError, load_system_config
from controller.service.pipeline import ControlPipeline, CycleStatus
from controller.supervision.modes import VehicleMode

BASE = load_system_config()
Z = np.zeros(6)
VALID = np.ones(6, dtype=bool)
NONE = np.zeros(6, dtype=bool)


def pipeline(hz: tuple[float, ...]) -> ControlPipeline:
    cc = dataclasses.replace(BASE.controller, command_filter_hz=hz)
    return ControlPipeline(dataclasses.replace(BASE, controller=cc))


def step(p: ControlPipeline, t: float, dt: float, neutral: np.ndarray = NONE) -> CycleStatus:
    ref = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])  # a 0.5 m depth error: a constant demand
    return p.compute(t, dt, VehicleMode.TRACK, Z, Z, VALID, ref, Z, Z, Z, False, neutral,
                     False, False, Z)  # fmt: skip


def test_filtered_dof_follows_a_first_order_lag_and_others_pass() -> None:
    hz = 1.0
    p, raw = pipeline((0.0, 0.0, hz, 0.0, 0.0, 0.0)), pipeline((0.0,) * 6)
    dt = 0.005
    out, ref = [], []
    for k in range(200):
        assert step(p, k * dt, dt) is CycleStatus.OK
        step(raw, k * dt, dt)
        out.append(p.tau_bar[2])
        ref.append(raw.tau_bar[2])
    out_a, ref_a = np.array(out), np.array(ref)
    # the same law (same state): replay the lag on the unfiltered output
    a = 1.0 - math.exp(-2.0 * math.pi * hz * dt)
    y, exp = 0.0, []
    for u in ref_a:
        y = y + a * (u - y)
        exp.append(y)
    np.testing.assert_allclose(out_a, exp, rtol=1e-9, atol=1e-9)
    assert out_a[-1] < ref_a[-1]  # it lags
    np.testing.assert_array_equal(p.tau_bar[[0, 1, 3, 4, 5]], raw.tau_bar[[0, 1, 3, 4, 5]])


def test_a_dof_out_of_closed_loop_restarts_its_filter() -> None:
    p = pipeline((0.0, 0.0, 2.0, 0.0, 0.0, 0.0))
    for k in range(100):
        step(p, k * 0.005, 0.005)
    assert p.tau_bar[2] != 0.0
    heave_off = np.zeros(6, dtype=bool)
    heave_off[2] = True
    step(p, 0.5, 0.005, heave_off)
    assert p.tau_bar[2] == 0.0
    step(p, 0.505, 0.005)
    a = 1.0 - math.exp(-2.0 * math.pi * 2.0 * 0.005)
    assert p.tau_bar[2] == a * p.law.tau[2]  # restarted from zero


def test_the_wrench_for_the_estimator_is_what_the_speeds_command() -> None:
    p = pipeline((0.0,) * 6)
    step(p, 0.0, 0.0)
    np.testing.assert_allclose(p.wrench, p.alloc.B @ p.alloc.forces)
    p.compute(0.01, 0.005, VehicleMode.DISARMED, Z, Z, VALID, Z, Z, Z, Z, False, NONE, False,
              False, Z)  # fmt: skip
    assert not p.wrench.any()


def test_config_error_survives_a_process_boundary() -> None:
    e = ConfigError("x.toml", "plant_error.added_mass_scale[2]", "must be > 0 (got 0.0)")
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) and back.key == e.key
