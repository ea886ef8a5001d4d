"""Episodes: one perturbed dive each, drawn from a campaign file, built into the simulator's
own configuration (scenario and ``hil.toml``), so that every draw passes the same checks a
hand-written file does.

An episode is identified by its index ``i`` and the controller: the draws and the seed
depend on the campaign seed and ``i`` only, so every controller flies the same vehicle in
the same sea (a paired comparison).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ConfigError, ControllerKind
from controller.config.loader import load_toml, parse_config
from hil_sim.campaign.spec import CampaignSpec
from hil_sim.scenario import (
    HIL_CONFIG,
    HilConfig,
    ScenarioConfig,
    scenario_path,
)

__all__ = ["EpisodeSpec", "build_episode", "draw_episodes"]

#: A thruster failure starts here (s) unless the file gives [thruster_failure] at_s.
DEFAULT_FAILURE_AT_S = 0.0


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: which, with what draws (column → value), and the base files."""

    index: int
    controller: str
    seed: int
    params: tuple[tuple[str, float], ...]
    scenario_file: str
    duration_s: float | None
    gains: tuple[tuple[str, str, tuple[float, ...]], ...] = ()  # (law, key, vector) overrides

    @property
    def episode_id(self) -> str:
        return f"{self.controller}-{self.index:05d}"

    def param(self, name: str) -> float:
        return dict(self.params)[name]


def _rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, index]))


def draw_episodes(spec: CampaignSpec, runs: int, controllers: tuple[str, ...], seed: int,
                  gains: Mapping[str, Mapping[str, tuple[float, ...]]] | None = None,
                  scenario: str | None = None) -> list[EpisodeSpec]:  # fmt: skip
    """``runs`` episodes per controller (the same draws for every controller)."""
    for c in controllers:
        if c not in {k.value for k in ControllerKind}:
            names = ", ".join(k.value for k in ControllerKind)
            raise ConfigError("command line --controllers", "",
                              f"unknown controller {c!r} (choose from {names})")  # fmt: skip
    sc_file = str(scenario_path(scenario or spec.scenario))
    g = tuple((law, k, tuple(v)) for law, t in (gains or {}).items() for k, v in t.items())
    out: list[EpisodeSpec] = []
    for i in range(runs):
        rng = _rng(seed, i)
        ep_seed = int(rng.integers(0, 2**31 - 1))
        params: list[tuple[str, float]] = []
        for p in spec.perturbations:
            n = p.length if p.per_element else 1
            vals = p.dist.sample(rng, n)
            params += list(zip(p.columns(), vals, strict=True))
        if spec.thruster_failure_probability > 0.0:
            fails = rng.random() < spec.thruster_failure_probability
            node = int(rng.integers(1, 9)) if fails else 0
            params.append(("thruster_failure.node", float(node)))
        for c in controllers:
            out.append(EpisodeSpec(i, c, ep_seed, tuple(params), sc_file, spec.duration_s, g))
    return out


def _set_vector(table: dict[str, Any], key: str, values: list[float], n: int) -> None:
    table[key] = values * n if len(values) == 1 and n > 1 else values


def _toml(path: Path) -> dict[str, Any]:
    """``load_toml(path)``, read once per version of the file (a campaign's worker reads the
    same two files for every episode; an edited file is read again)."""
    st = path.stat()
    return _toml_cached(path, st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=16)
def _toml_cached(path: Path, mtime_ns: int, size: int) -> dict[str, Any]:
    return load_toml(path)


def build_episode(ep: EpisodeSpec, spec: CampaignSpec) -> tuple[ScenarioConfig, HilConfig]:
    """The episode's scenario and simulator config, from the base files and the draws.

    Raises ConfigError (file, key, reason) when a draw makes a file invalid.
    """
    raw = copy.deepcopy(_toml(Path(ep.scenario_file)))
    hil_raw = copy.deepcopy(_toml(Path(HIL_CONFIG)))
    draws = dict(ep.params)
    src = f"{ep.scenario_file} (episode {ep.episode_id})"
    raw["seed"] = ep.seed
    for p in spec.perturbations:
        vals = [draws[c] for c in p.columns()]
        if p.table == "plant_error":
            if "plant_error" not in raw:  # a scenario's table replaces hil.toml's as a whole:
                raw["plant_error"] = copy.deepcopy(hil_raw.get("plant_error", {}))  # start there
            pe = raw["plant_error"]
            if p.length == 1:
                pe[p.key] = vals[0]
            else:
                _set_vector(pe, p.key, vals, p.length)
    level = draws.get("disturbance.level")
    if level is not None:
        rw = raw.get("random_wrench")
        if not rw:
            raise ConfigError(ep.scenario_file, "random_wrench", "disturbance.level needs a "
                              "scenario with a [random_wrench] table")  # fmt: skip
        for k in ("force_std_N", "moment_std_Nm", "force_bound_N", "moment_bound_Nm"):
            if k in rw:
                rw[k] = [level * float(v) for v in rw[k]]
    if "current.speed_mps" in draws or "current.direction_deg" in draws:
        s = draws.get("current.speed_mps", 0.0)
        d = math.radians(draws.get("current.direction_deg", 0.0))
        cur = raw.setdefault("current", {})
        base = cur.get("velocity_ned_mps", [0.0, 0.0, 0.0])
        cur["velocity_ned_mps"] = [base[0] + s * math.cos(d), base[1] + s * math.sin(d), base[2]]
    offs = [draws.get(f"start_offset.{k}", 0.0) for k in
            ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")]  # fmt: skip
    if any(offs):
        eta0 = list(raw.get("initial_eta", [0.0] * 6))
        raw["initial_eta"] = [a + b for a, b in zip(eta0, offs, strict=True)]
    node = int(draws.get("thruster_failure.node", 0))
    if node:
        at = draws.get("thruster_failure.at_s", DEFAULT_FAILURE_AT_S)
        raw.setdefault("faults", []).append(
            {"kind": "thruster_fail", "start_s": at, "node": node})
    scale = draws.get("sensor_noise.scale")
    hil = parse_config(HilConfig, hil_raw, str(HIL_CONFIG))
    if scale is not None:
        board = hil_raw.setdefault("board", {})
        for stream in ("pressure", "attitude", "heading", "accel", "rates", "position"):
            model = getattr(hil.board, stream)
            board.setdefault(stream, {})["noise_std"] = model.noise_std * scale
        hil = parse_config(HilConfig, hil_raw, f"{HIL_CONFIG} (episode {ep.episode_id})")
    sc = parse_config(ScenarioConfig, raw, src)
    if ep.duration_s is not None:
        sc = dataclasses.replace(sc, duration_s=ep.duration_s)
    first = sc.mission.arm_at_s + sc.expect.settle_s
    if first >= sc.duration_s:
        raise ConfigError(spec.source, "campaign.duration_s", f"{sc.duration_s:g} s ends before "
                          f"anything is evaluated (armed at {sc.mission.arm_at_s:g} s, errors "
                          f"count {sc.expect.settle_s:g} s later)")  # fmt: skip
    return sc, hil
