"""rov-hil sweep: one episode is a pure function of (scenario, plant error, law, seed), the
summary's percentiles and ratios are what they say, bad arguments are clean errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.config import ControllerKind
from controller.dof import DOF_NAMES
from hil_sim.cli import main as rov_hil
from hil_sim.plant_error import PlantErrorConfig
from hil_sim.scenario import load_scenario
from hil_sim.sweep import run_episode, summarise_episodes


def test_an_episode_returns_its_metrics_and_repeats_for_its_seed() -> None:
    sc = load_scenario("heavy_vehicle")
    a = run_episode(sc, None, ControllerKind.PID, 3, duration_s=12.0)
    assert (a["scenario"], a["controller"], a["seed"]) == ("heavy_vehicle", "pid", 3)
    for n in DOF_NAMES:
        assert math.isfinite(a[f"rms_{n}"]) and a[f"max_{n}"] >= a[f"rms_{n}"]
    b = run_episode(sc, None, ControllerKind.PID, 3, duration_s=12.0)
    a.pop("wall_s")
    b.pop("wall_s")
    assert a == b
    # the plant error is an argument: the nominal vehicle flies differently
    c = run_episode(sc, PlantErrorConfig(), ControllerKind.PID, 3, duration_s=12.0)
    assert c["rms_x"] != a["rms_x"]


def test_summary_percentiles_and_ratios() -> None:
    eps = []
    for kind, scale in (("pid", 2.0), ("rafsmc", 1.0)):
        for seed in range(1, 21):
            ep = {"scenario": "s", "controller": kind, "seed": seed, "hold_std_max_N": 1.0,
                  "time_at_limit_s": 0.0}  # fmt: skip
            ep.update({f"rms_{n}": scale * seed for n in DOF_NAMES})
            eps.append(ep)
    s = summarise_episodes(eps)
    p95 = float(np.percentile(np.arange(1, 21), 95.0))
    assert s["p95"]["s"]["rafsmc"]["p95_rms_x"] == pytest.approx(p95)
    assert s["p95"]["s"]["pid"]["p95_rms_x"] == pytest.approx(2.0 * p95)
    assert s["ratio"]["s"]["rafsmc"]["yaw"] == pytest.approx(0.5)


def test_bad_arguments_are_clean_errors(capsys: pytest.CaptureFixture[str]) -> None:
    bad = ["sweep", "--scenario", "default", "--controller", "lqr", "--out", "/tmp/x"]
    assert rov_hil(bad) == 2
    assert "unknown controller 'lqr'" in capsys.readouterr().err
    assert rov_hil(["sweep", "--scenario", "nope", "--out", "/tmp/x"]) == 2
    assert rov_hil(["sweep", "--scenario", "default", "--seeds", "0", "--out", "/tmp/x"]) == 2
