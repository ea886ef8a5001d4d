"""The batch simulator against the lockstep HIL it leaves the wire out of: over the same 20
seeds of a scenario, its mean per-DOF RMS within 10 % of the HIL's (the table is in
docs/campaigns.md); a scenario with a fault on the wire is refused by name; the runner is
the campaign's default."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rov_config import shipped

from controller.dof import DOF_NAMES
from hil_sim.batch.episode import BatchEpisode, BatchUnsupportedError
from hil_sim.campaign.cli import DEFAULT_RUNNER, replay_episode
from hil_sim.campaign.engine import campaign_meta
from hil_sim.campaign.episodes import build_episode, draw_episodes
from hil_sim.campaign.runners import RUNNERS, episode_system
from hil_sim.campaign.spec import load_campaign, parse_campaign
from hil_sim.campaign.store import CampaignStore
from hil_sim.scenario import load_hil_config, load_scenario

SEEDS = 20
DURATION_S = 15.0  # armed at 3 s, errors counted from 8 s: the dive and the first turn


def _mean_rms(runner: str) -> dict[str, float]:
    spec = parse_campaign({"campaign": {"duration_s": DURATION_S}}, "(test)")
    eps = draw_episodes(spec, SEEDS, ("rafsmc",), 3, scenario="default")
    assert len({e.seed for e in eps}) == SEEDS
    rows = [RUNNERS[runner](e, spec) for e in eps]
    assert [r["status"] for r in rows] == ["ok"] * SEEDS, [r["message"] for r in rows]
    return {d: float(np.mean([r[f"rms_{d}"] for r in rows])) for d in DOF_NAMES}


def test_batch_agrees_with_the_lockstep_hil_within_10_percent() -> None:
    batch, hil = _mean_rms("batch"), _mean_rms("hil")
    for d in DOF_NAMES:
        assert math.isfinite(batch[d]) and hil[d] > 0.0
        assert abs(batch[d] - hil[d]) <= 0.10 * hil[d], (d, batch[d], hil[d])


def test_the_hold_noise_of_a_batch_episode_is_the_hil_summary_s() -> None:
    """``hold_s`` and ``hold_force_std_N`` by the HIL summary's rules (hold_mask_of,
    hold_std): two current_step episodes under the ±40 % model error, both runners."""
    spec = load_campaign(shipped("campaigns", "hold_40.toml"))
    for ep in draw_episodes(spec, 2, ("rafsmc",), 5):
        b, h = RUNNERS["batch"](ep, spec), RUNNERS["hil"](ep, spec)
        assert b["status"] == h["status"] == "ok"
        assert 40.0 <= b["hold_s"] <= 45.0 and abs(b["hold_s"] - h["hold_s"]) <= 0.05
        assert b["hold_force_std_N"] > 0.5
        assert abs(b["hold_force_std_N"] - h["hold_force_std_N"]) <= 0.1 * h["hold_force_std_N"]


def test_a_fault_on_the_wire_is_refused_by_name() -> None:
    sc = load_scenario("sensor_loss")
    system = episode_system(draw_episodes(parse_campaign({}, "(t)"), 1, ("rafsmc",), 1)[0])
    with pytest.raises(BatchUnsupportedError, match="sensor_stop"):
        BatchEpisode(system, load_hil_config(), sc)


def test_a_dead_thruster_costs_tracking_on_the_batch_runner() -> None:
    base = {"campaign": {"duration_s": 15.0}}
    fail = {**base, "thruster_failure": {"probability": 1.0,
                                          "at_s": {"dist": "fixed", "value": 5.0}}}  # fmt: skip
    rows = []
    for tables in (base, fail):
        spec = parse_campaign(tables, "(test)")
        ep = draw_episodes(spec, 1, ("rafsmc",), 5, scenario="default")[0]
        build_episode(ep, spec)
        rows.append(RUNNERS["batch"](ep, spec))
    worse = sum(rows[1][f"rms_{d}"] > rows[0][f"rms_{d}"] for d in DOF_NAMES)
    assert worse >= 3, rows


def test_batch_is_the_default_runner() -> None:
    assert DEFAULT_RUNNER == "batch" and "batch" in RUNNERS and "hil" in RUNNERS


def test_compiled_physics_equals_the_step_by_step_loop() -> None:
    """physics_nb chunks (between the board's samples) against one Python call per step as
    HilSimulator.step makes them, with a dead thruster, a current and a buoyancy change."""
    spec = parse_campaign({"campaign": {"duration_s": 34.0},
                           "current": {"speed_mps": {"dist": "fixed", "value": 0.15}},
                           "thruster_failure": {"probability": 1.0,
                                                "at_s": {"dist": "fixed", "value": 20.0}}},
                          "(test)")  # fmt: skip
    ep = draw_episodes(spec, 1, ("rafsmc",), 2, scenario="buoyancy_step")[0]
    sc, hil = build_episode(ep, spec)
    assert {f.kind.value for f in sc.faults} >= {"thruster_fail", "buoyancy_change"}
    ref = BatchEpisode(episode_system(ep), hil, sc).run_python(compiled=False)
    new = BatchEpisode(episode_system(ep), hil, sc).run_python(compiled=True)
    assert ref.t.size == new.t.size == 34 * 200 and ref.finite and new.finite
    np.testing.assert_array_equal(ref.armed, new.armed)
    # B·thrust is a loop in the kernel and numpy's dot in the loop: the last bits differ
    np.testing.assert_allclose(new.error, ref.error, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(new.forces, ref.forces, rtol=0.0, atol=1e-6)
    assert np.abs(ref.error).max() > 1e-3  # the episode did something


@pytest.mark.parametrize("law", ["rafsmc", "pid", "smc", "afsmc2"])
def test_the_compiled_episode_equals_the_python_loop(law: str) -> None:
    """cycles_nb (board, clock mapping, estimator, reference, pipeline and physics in one
    compiled loop) against the Python loop over the service's objects it replaced, with a
    dead thruster, a current, a buoyancy change, the surface capture and the arming: the
    same cycles, the same numbers."""
    spec = parse_campaign({"campaign": {"duration_s": 26.0},
                           "current": {"speed_mps": {"dist": "fixed", "value": 0.15}},
                           "thruster_failure": {"probability": 1.0,
                                                "at_s": {"dist": "fixed", "value": 20.0}}},
                          "(test)")  # fmt: skip
    ep = draw_episodes(spec, 1, (law,), 7, scenario="buoyancy_step")[0]
    sc, hil = build_episode(ep, spec)
    ref = BatchEpisode(episode_system(ep), hil, sc).run_python(compiled=True)
    new = BatchEpisode(episode_system(ep), hil, sc).run_kernel()
    assert ref.t.size == new.t.size == 26 * 200 and ref.finite and new.finite
    assert new.armed_at == ref.armed_at and new.armed.any()
    np.testing.assert_array_equal(new.t, ref.t)
    np.testing.assert_array_equal(new.armed, ref.armed)
    np.testing.assert_array_equal(new.closed, ref.closed)
    np.testing.assert_allclose(new.error, ref.error, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(new.forces, ref.forces, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(new.g_hat, ref.g_hat, rtol=0.0, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(new.sigma, ref.sigma, rtol=0.0, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(new.f_hat, ref.f_hat, rtol=0.0, atol=1e-9)
    np.testing.assert_array_equal(new.moving, ref.moving)
    assert ref.moving.any() and not ref.moving.all()  # the step's buoyancy_step holds
    assert np.abs(ref.error).max() > 1e-3 and np.abs(ref.forces).max() > 1.0


def test_a_batch_campaign_episode_replays_in_the_lockstep_hil(tmp_path: Path) -> None:
    """``rov-hil demo --replay DIR:EPISODE_ID`` on a campaign the batch runner made: the same
    draws again, in the full HIL, with figures close to the batch row's."""
    src = shipped("campaigns", "smoke.toml")
    spec = load_campaign(src)
    store = CampaignStore(tmp_path / "c")
    store.create(campaign_meta(spec, 2, ("rafsmc",), 4, "batch", None))
    ep = draw_episodes(spec, 2, ("rafsmc",), 4)[1]
    row = RUNNERS["batch"](ep, spec)
    got = replay_episode(f"{tmp_path / 'c'}:{ep.episode_id}", tmp_path / "replay", plots=False)
    assert got["episode_id"] == ep.episode_id and got["seed"] == ep.seed
    assert got["status"] == row["status"] == "ok"
    assert (tmp_path / "replay" / "summary.json").exists()
    for d in ("x", "y", "z", "yaw"):
        assert abs(got[f"rms_{d}"] - row[f"rms_{d}"]) <= 0.2 * got[f"rms_{d}"], d
