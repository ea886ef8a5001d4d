"""Campaign files: every mistake named with the file, the key and the reason before any
episode runs; the draws deterministic and the same for every controller."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from rov_config import shipped

from controller.config import ConfigError
from hil_sim.campaign.episodes import build_episode, draw_episodes
from hil_sim.campaign.spec import load_campaign, parse_campaign

SMOKE = shipped("campaigns", "smoke.toml")


def test_the_shipped_campaign_parses() -> None:
    spec = load_campaign(SMOKE)
    assert spec.scenario == "default" and spec.duration_s == 10.0
    assert "current.speed_mps" in spec.columns() and "thruster_failure.node" in spec.columns()


@pytest.mark.parametrize(
    ("tables", "key", "why"),
    [
        ({"sea": {}}, "sea", "unknown table"),
        ({"campaign": {"scenario": "default", "runs": 3}}, "campaign.runs", "unknown key"),
        ({"current": {"spede_mps": 0.1}}, "current.spede_mps", "unknown key"),
        ({"current": {"speed_mps": {"dist": "gauss"}}}, "current.speed_mps.dist", "must be one of"),
        ({"current": {"speed_mps": {"dist": "uniform", "low": 0.2}}}, "current.speed_mps.high",
         "missing parameter"),
        ({"current": {"speed_mps": {"dist": "uniform", "low": 0.2, "high": 0.1}}},
         "current.speed_mps.low", "empty interval"),
        ({"current": {"speed_mps": {"dist": "normal", "mean": 0.1, "std": -1.0}}},
         "current.speed_mps.std", "must be ≥ 0"),
        ({"sensor_noise": {"scale": {"dist": "normal", "mean": 0.2, "std": 0.1}}},
         "sensor_noise.scale", "leave the key's bounds"),
        ({"sensor_noise": {"scale": {"dist": "choice", "values": []}}}, "sensor_noise.scale.values",
         "non-empty list"),
        ({"sensor_noise": {"scale": {"dist": "uniform", "low": 0.5, "high": 2.0, "mode": 1}}},
         "sensor_noise.scale.mode", "unknown parameter"),
        ({"sensor_noise": {"scale": {"dist": "fixed", "value": float("nan")}}},
         "sensor_noise.scale.value", "finite"),
        ({"thruster_failure": {"probability": 1.5}}, "thruster_failure.probability", "[0, 1]"),
        ({"thruster_failure": {"at_s": 3.0}}, "thruster_failure.probability", "missing"),
        ({"campaign": {"duration_s": -1.0}}, "campaign.duration_s", "(0, 7200]"),
    ],
)  # fmt: skip
def test_bad_campaign_files_are_refused_with_file_key_reason(
    tables: dict[str, Any], key: str, why: str
) -> None:
    with pytest.raises(ConfigError) as e:
        parse_campaign(tables, "c.toml")
    assert e.value.source == "c.toml" and e.value.key == key, str(e.value)
    assert why in e.value.why, str(e.value)


def test_a_file_that_is_not_toml_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[current\nspeed = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_campaign(p)


def test_draws_are_deterministic_and_paired_across_controllers() -> None:
    spec = load_campaign(SMOKE)
    a = draw_episodes(spec, 5, ("rafsmc", "pid"), seed=3)
    b = draw_episodes(spec, 5, ("rafsmc", "pid"), seed=3)
    assert a == b
    by_index: dict[int, list[Any]] = {}
    for ep in a:
        by_index.setdefault(ep.index, []).append(ep)
    for pair in by_index.values():
        assert {e.controller for e in pair} == {"rafsmc", "pid"}
        assert pair[0].params == pair[1].params and pair[0].seed == pair[1].seed
    assert len({e.params for e in a}) == 5  # each index draws anew
    assert draw_episodes(spec, 5, ("rafsmc",), seed=4)[0].params != a[0].params


def test_unknown_controller_is_refused() -> None:
    with pytest.raises(ConfigError, match="unknown controller 'lqr'"):
        draw_episodes(load_campaign(SMOKE), 1, ("lqr",), seed=1)


def test_an_episode_is_built_from_its_draws() -> None:
    spec = parse_campaign({
        "campaign": {"scenario": "default", "duration_s": 12.0},
        "current": {"speed_mps": 0.2, "direction_deg": 90.0},
        "sensor_noise": {"scale": 2.0},
        "start_offset": {"z_m": 0.5},
        "thruster_failure": {"probability": 1.0, "at_s": 5.0},
    }, "c.toml")  # fmt: skip
    (ep,) = draw_episodes(spec, 1, ("rafsmc",), seed=1)
    sc, hil = build_episode(ep, spec)
    assert sc.duration_s == 12.0 and sc.seed == ep.seed
    assert sc.current.velocity_ned_mps[1] == pytest.approx(0.2)
    assert sc.initial_eta[2] == pytest.approx(0.5)
    (fault,) = [f for f in sc.faults if f.kind.value == "thruster_fail"]
    assert fault.start_s == 5.0 and fault.node == int(ep.param("thruster_failure.node"))
    assert hil.board.pressure.noise_std == pytest.approx(2.0 * 20.0)


def test_a_duration_that_evaluates_nothing_is_refused() -> None:
    spec = parse_campaign({"campaign": {"duration_s": 6.0}}, "c.toml")
    (ep,) = draw_episodes(spec, 1, ("rafsmc",), seed=1)
    with pytest.raises(ConfigError, match="ends before anything is evaluated"):
        build_episode(ep, spec)
