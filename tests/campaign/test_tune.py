"""rov-hil tune: trials on Ray, a gains file that rov-controller takes, a report; the gains
file checked as the vehicle file is."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rov_config import shipped

from hil_sim.campaign.tune import FAILED_COST, objective

SMOKE = shipped("campaigns", "smoke.toml")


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
