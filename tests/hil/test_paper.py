"""The paper's Section V run: every case tracks, the run is deterministic, files are written."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil_sim.cli import main as rov_hil
from hil_sim.paper import OFFSET_KEY, PAPER_CASES, RUN_MODES, load_paper_case, run_case

REQUIRED = (
    "heave_rms_m",
    "heave_max_abs_m",
    "heave_rms_last_half_m",
    "control_total_variation_N",
    "peak_heave_force_N",
    "peak_thruster_force_N",
)


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("paper")
    assert rov_hil(["paper", "--out", str(out)]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_results_json_has_every_case_and_metric(paper_out: tuple[Path, dict[str, Any]]) -> None:
    _, res = paper_out
    assert set(res["cases"]) == set(PAPER_CASES)
    for name in PAPER_CASES:
        for mode in RUN_MODES:
            for block in (res["cases"][name], res["cases"][name][OFFSET_KEY]):
                m = block[mode]
                for key in REQUIRED:
                    assert key in m and math.isfinite(m[key]), (name, mode, key)


def test_every_case_heave_rms_under_5_cm(paper_out: tuple[Path, dict[str, Any]]) -> None:
    _, res = paper_out
    for name in PAPER_CASES:
        for mode in RUN_MODES:
            assert res["cases"][name][mode]["heave_rms_m"] < 0.05, (name, mode)
            # and even from a 0.3 m start offset, the last 30 s are tracked
            assert res["cases"][name][OFFSET_KEY][mode]["heave_rms_last_half_m"] < 0.05


def test_saturated_runs_respect_thruster_limits(paper_out: tuple[Path, dict[str, Any]]) -> None:
    _, res = paper_out
    for name in PAPER_CASES:
        for block in (res["cases"][name], res["cases"][name][OFFSET_KEY]):
            assert block["saturated"]["peak_thruster_force_N"] <= 49.0 + 1e-9
    # and the offset study does ask the ideal (unbounded) controllers for more than that
    assert res["cases"]["smc"][OFFSET_KEY]["ideal"]["peak_thruster_force_N"] > 49.0


def test_figures_are_written(paper_out: tuple[Path, dict[str, Any]]) -> None:
    out, _ = paper_out
    names = {p.name for p in out.glob("*.png")}
    for prefix in ("fig3a", "fig3b", "fig3c", "fig4a", "fig4b", "fig4c", "fig5", "fig6"):
        assert any(n.startswith(prefix) for n in names), prefix
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 10_000


def test_run_is_deterministic_for_a_seed() -> None:
    case = load_paper_case("rafsmc")
    a = run_case(case, "saturated")
    b = run_case(case, "saturated")
    np.testing.assert_array_equal(a.eta, b.eta)
    np.testing.assert_array_equal(a.tau_body, b.tau_body)


def test_another_seed_gives_another_disturbance() -> None:
    import dataclasses

    case = load_paper_case("rafsmc")
    other = dataclasses.replace(
        case, simulation=dataclasses.replace(case.simulation, seed=case.simulation.seed + 1)
    )
    a = run_case(case, "ideal")
    b = run_case(other, "ideal")
    assert not np.array_equal(a.eta[:, 2], b.eta[:, 2])


def test_unknown_case_is_a_clean_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert rov_hil(["paper", "--case", "lqr", "--out", "/tmp/never"]) == 2
    assert "unknown case 'lqr'" in capsys.readouterr().err
