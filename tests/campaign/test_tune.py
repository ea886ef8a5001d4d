"""rov-hil tune: trials on Ray, a gains file that rov-controller takes, a report; the gains
file checked as the vehicle file is."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rov_config import shipped

from hil_sim.campaign.tune import (
    FAILED_COST,
    best_trial,
    hold_objective,
    median_hold_std,
    median_tv,
    objective,
)

SMOKE = shipped("campaigns", "smoke.toml")
HOLD = shipped("campaigns", "hold_40.toml")


def test_a_short_search_writes_gains_rov_controller_accepts(tmp_path: Path) -> None:
    out = tmp_path / "t"
    r = subprocess.run([sys.executable, "-m", "hil_sim.cli", "tune", "--controller", "rafsmc",
                        "--campaign", str(SMOKE), "--trials", "2", "--runs", "1", "--dofs", "z",
                        "--out", str(out)],
                       capture_output=True, text=True, timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "tune.json").read_text())
    assert len(rep["trials"]) == 2 and rep["best"]["objective"] <= rep["configured_objective"]
    assert rep["trials"][0]["gains"] == rep["configured"]  # trial 0: the configured gains
    assert (out / "objective.png").stat().st_size > 0
    c = subprocess.run([sys.executable, "-m", "controller.cli", "check-config", "--gains",
                        str(out / "gains.toml")],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert c.returncode == 0, c.stderr


def test_a_bad_gains_file_names_itself_and_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "gains.toml"
    bad.write_text("[controller.rafsmc]\nphi = [0.6, 0.6, 0.0, 0.2, 0.2, 0.2]\n")
    c = subprocess.run([sys.executable, "-m", "controller.cli", "check-config", "--gains",
                        str(bad)], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert c.returncode == 2
    assert f"{bad}: controller.rafsmc.phi[2]: must be > 0.0" in c.stderr
    bad.write_text("[service]\nrate_hz = 500.0\n")
    c = subprocess.run([sys.executable, "-m", "controller.cli", "check-config", "--gains",
                        str(bad)], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert c.returncode == 2 and "[controller.<law>] tables only" in c.stderr


def test_the_objective_prices_failures_and_restless_thrusters() -> None:
    row = {"status": "ok", "controlled_z": 1.0, "rms_z": 0.01, "thrust_tv_N_per_s": 100.0}
    assert objective([row], tv_weight=0.0) == 1.0  # 1 cm RMS = 1
    assert objective([row], tv_weight=0.5) == 1.5
    assert objective([row, {**row, "status": "diverged"}], 0.0) == 1.0 + FAILED_COST


def test_a_thrust_variation_limit_makes_rougher_trials_infeasible(tmp_path: Path) -> None:
    out = tmp_path / "t"
    r = subprocess.run([sys.executable, "-m", "hil_sim.cli", "tune", "--controller", "rafsmc",
                        "--campaign", str(SMOKE), "--campaign", str(HOLD), "--trials", "3",
                        "--runs", "1", "--dofs", "z", "--tv-weight", "0", "--tv-limit", "1.0",
                        "--hold-std-limit", "1.0", "--tracking-limit", "1.0", "--objective",
                        "hold", "--out", str(out)],
                       capture_output=True, text=True, timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "tune.json").read_text())
    ref = rep["configured_thrust_tv_p50_N_per_s"]
    hold = rep["configured_hold_force_std_p50_N"]
    assert rep["tv_limit"] == rep["hold_std_limit"] == 1.0 and 0.0 < ref < 1e6 and hold > 0.1
    assert rep["campaign"] == [str(SMOKE), str(HOLD)]
    assert rep["trials"][0]["feasible"]  # the configured gains meet their own figures
    track = rep["configured_tracking_j"]
    assert rep["objective"] == "hold" and rep["tracking_limit"] == 1.0 and track > 0.0
    for t in rep["trials"]:
        assert t["feasible"] == (t["thrust_tv_p50_N_per_s"] <= ref
                                 and t["hold_force_std_p50_N"] <= hold
                                 and t["tracking_j"] <= track)  # fmt: skip
        assert t["objective"] == t["hold_force_std_p50_N"]  # every episode finished
    assert (out / "trials" / "trial-0000" / "campaign-1" / "episodes.parquet").exists()
    assert rep["best"]["feasible"] and rep["best"]["objective"] <= rep["configured_objective"]
    assert "--tv-limit 1.0" in (out / "gains.toml").read_text()
    assert "--objective hold" in (out / "gains.toml").read_text()
    bad = subprocess.run([sys.executable, "-m", "hil_sim.cli", "tune", "--controller", "rafsmc",
                          "--campaign", str(SMOKE), "--trials", "1", "--tv-limit", "-1",
                          "--out", str(tmp_path / "u")],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "--tv-limit must be a positive ratio" in bad.stderr
    none = subprocess.run([sys.executable, "-m", "hil_sim.cli", "tune", "--controller", "rafsmc",
                           "--campaign", str(SMOKE), "--trials", "1", "--runs", "1",
                           "--hold-std-limit", "1", "--out", str(tmp_path / "v")],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert none.returncode == 1 and "no episode of the campaigns holds station" in none.stderr


def test_the_best_trial_is_the_best_feasible_one() -> None:
    trials = [{"number": 0, "objective": 5.0, "feasible": True},
              {"number": 1, "objective": 1.0, "feasible": False},
              {"number": 2, "objective": 4.0, "feasible": True}]  # fmt: skip
    assert best_trial(trials)["number"] == 2
    assert best_trial([{**t, "feasible": False} for t in trials])["number"] == 1
    rows = [{"status": "ok", "thrust_tv_N_per_s": v} for v in (100.0, 300.0, 200.0)]
    assert median_tv([*rows, {"status": "diverged", "thrust_tv_N_per_s": 9e9}]) == 200.0


def test_the_hold_objective_is_the_median_hold_noise_and_prices_failures() -> None:
    rows = [{"status": "ok", "hold_force_std_N": v} for v in (1.0, 3.0, 2.0)]
    rows.append({"status": "ok", "hold_force_std_N": float("nan")})  # never held
    assert median_hold_std(rows) == 2.0 and hold_objective(rows) == 2.0
    assert hold_objective([*rows, {"status": "error"}]) == 2.0 + FAILED_COST
    assert hold_objective(rows[3:]) == FAILED_COST  # nothing held
