"""``rov-hil sweep``: many lockstep HIL episodes over scenarios × controllers × seeds.

The unit of work is one episode, :func:`run_episode`: ``(scenario, plant_error, controller
kind, seed) -> metrics``, a flat JSON-able dict. It owns nothing beyond its own temporary
folder, so any scheduler can run it (this module's process pool, or a campaign engine).
:func:`sweep` runs the product of the given axes and writes ``episodes.jsonl`` (one line
per episode, in order) and ``summary.json`` (the 95th percentile of each DOF's RMS error
per scenario and controller, and the ratio of each controller to a reference one).

    rov-hil sweep --scenario heavy_vehicle --scenario light_vehicle \\
        --controller rafsmc --controller pid --seeds 20 --out runs/sweep

Every episode is deterministic for its seed (the lockstep clock; the seed drives the sea
and the sensor noise). Same scenario, seed and estimator for every controller.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ControllerKind, SystemConfig, load_system_config
from controller.dof import DOF_NAMES
from hil_sim.plant_error import PlantErrorConfig
from hil_sim.scenario import HilConfig, ScenarioConfig, load_hil_config, load_scenario

#: The percentile the summary reports (of the per-episode RMS error).
PERCENTILE = 95.0


def run_episode(
    scenario: ScenarioConfig,
    plant_error: PlantErrorConfig | None,
    kind: ControllerKind,
    seed: int,
    *,
    duration_s: float | None = None,
    system: SystemConfig | None = None,
    hil: HilConfig | None = None,
) -> dict[str, Any]:
    """One lockstep HIL episode; returns its metrics (a flat dict of numbers and names).

    Args:
        scenario: what is flown (its ``seed`` and ``plant_error`` are replaced).
        plant_error: the simulated vehicle's error; ``None``: the scenario's own, else
            ``hil``'s.
        kind: the control law (its gains from ``system``).
        seed: the sea's and the sensors' seed.
        duration_s: simulated seconds (default: the scenario's).
        system: the vehicle file (default: the shipped one).
        hil: the simulator's config (default: the shipped one).

    Returns:
        ``scenario``, ``controller``, ``seed``, ``rms_<dof>`` and ``max_<dof>`` (m, rad, truth
        − reference after the settle time), ``hold_std_max_N`` (the largest per-thruster
        commanded-force std at hold), ``time_at_limit_s``, ``peak_thrust_N``,
        ``adaptive_inside``, ``failsafes`` (count) and ``wall_s``.
    """
    from hil_sim.demo import HilRun

    sc = dataclasses.replace(
        scenario, seed=int(seed),
        plant_error=plant_error if plant_error is not None else scenario.plant_error,
    )  # fmt: skip
    base = system or load_system_config()
    cfg = dataclasses.replace(base, controller=dataclasses.replace(base.controller, kind=kind))
    with tempfile.TemporaryDirectory(prefix="rov-sweep-") as d:
        run = HilRun(sc, Path(d), lockstep=True, duration_s=duration_s, system=cfg,
                     hil=hil or load_hil_config(), progress=False, can_log=False,
                     mavlink=False)  # fmt: skip
        s = run.run()
    out: dict[str, Any] = {"scenario": sc.name, "controller": kind.value, "seed": int(seed)}
    for name in DOF_NAMES:
        out[f"rms_{name}"] = s["dof"][name]["rms_error"]
        out[f"max_{name}"] = s["dof"][name]["max_abs_error"]
    std = s["commands"]["hold_command_std_N"]
    out["hold_std_max_N"] = max(std) if std else math.nan
    out["time_at_limit_s"] = s["commands"]["time_at_thruster_limit_s"]
    out["peak_thrust_N"] = s["peak_thruster_force_N"]
    out["adaptive_inside"] = s["adaptive"]["inside_projections"]
    out["failsafes"] = sum(1 for e in s["failsafe_events"] if e["active"])
    out["wall_s"] = s["wall_s"]
    return out


def _episode_job(job: tuple[str, str, int, float | None, str | None]) -> dict[str, Any]:
    name, kind, seed, duration, vehicle = job
    system = load_system_config(vehicle) if vehicle else None
    return run_episode(load_scenario(name), None, ControllerKind(kind), seed,
                       duration_s=duration, system=system)  # fmt: skip


def summarise_episodes(
    episodes: Sequence[dict[str, Any]], reference: str | None = "pid"
) -> dict[str, Any]:
    """The :data:`PERCENTILE` of each DOF's RMS per scenario and controller, and each
    controller's p95 over the ``reference`` controller's (when it ran)."""
    table: dict[str, dict[str, dict[str, float]]] = {}
    for sc in sorted({e["scenario"] for e in episodes}):
        table[sc] = {}
        for kind in sorted({e["controller"] for e in episodes if e["scenario"] == sc}):
            sel = [e for e in episodes if e["scenario"] == sc and e["controller"] == kind]
            row = {f"p95_rms_{n}": float(np.percentile([e[f"rms_{n}"] for e in sel], PERCENTILE))
                   for n in DOF_NAMES}  # fmt: skip
            row["episodes"] = len(sel)
            holds = [e["hold_std_max_N"] for e in sel if math.isfinite(e["hold_std_max_N"])]
            row["hold_std_max_N"] = max(holds) if holds else math.nan
            row["time_at_limit_s_max"] = float(max(e["time_at_limit_s"] for e in sel))
            table[sc][kind] = row
    ratios: dict[str, dict[str, dict[str, float]]] = {}
    for sc, kinds in table.items():
        if reference not in kinds:
            continue
        ref = kinds[reference]
        ratios[sc] = {k: {n: row[f"p95_rms_{n}"] / ref[f"p95_rms_{n}"] for n in DOF_NAMES}
                      for k, row in kinds.items() if k != reference}  # fmt: skip
    return {"percentile": PERCENTILE, "reference": reference, "p95": table, "ratio": ratios}


def format_table(summary: dict[str, Any]) -> str:
    """A markdown table: p95 RMS per DOF (cm, deg) and the ratio to the reference."""
    lines = ["| scenario | controller | " + " | ".join(DOF_NAMES) + " | hold std max (N) |",
             "|---|---|" + "---|" * len(DOF_NAMES) + "---|"]  # fmt: skip
    for sc, kinds in summary["p95"].items():
        for kind, row in kinds.items():
            cells = []
            for n in DOF_NAMES:
                v = row[f"p95_rms_{n}"]
                txt = f"{100.0 * v:.2f} cm" if n in ("x", "y", "z") else f"{math.degrees(v):.3f}°"
                r = summary["ratio"].get(sc, {}).get(kind, {}).get(n)
                cells.append(txt + (f" ({r:.2f})" if r is not None else ""))
            hold = row["hold_std_max_N"]
            lines.append(f"| {sc} | {kind} | " + " | ".join(cells)
                         + (f" | {hold:.2f} |" if math.isfinite(hold) else " | no hold |"))
    return "\n".join(lines)


def sweep(
    scenarios: Iterable[str],
    kinds: Iterable[str],
    seeds: Iterable[int],
    out: Path,
    *,
    duration_s: float | None = None,
    workers: int = 1,
    progress: bool = True,
    vehicle: Path | None = None,
) -> dict[str, Any]:
    """Every (scenario, controller, seed) episode; writes ``episodes.jsonl`` and
    ``summary.json`` in ``out``; returns the summary. ``vehicle``: the vehicle file (gains)
    every episode reads (default: the shipped one)."""
    veh = str(vehicle) if vehicle is not None else None
    jobs = [(s, k, int(seed), duration_s, veh) for s in scenarios for k in kinds for seed in seeds]
    out.mkdir(parents=True, exist_ok=True)
    episodes: list[dict[str, Any]] = []
    t0 = time.monotonic()
    with (out / "episodes.jsonl").open("w") as f:
        if workers > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                results = pool.map(_episode_job, jobs)
                for i, ep in enumerate(results):
                    episodes.append(ep)
                    f.write(json.dumps(ep) + "\n")
                    f.flush()
                    if progress:
                        _report(i, len(jobs), ep, t0)
        else:
            for i, job in enumerate(jobs):
                ep = _episode_job(job)
                episodes.append(ep)
                f.write(json.dumps(ep) + "\n")
                f.flush()
                if progress:
                    _report(i, len(jobs), ep, t0)
    summary = summarise_episodes(episodes, "pid" if "pid" in kinds else None)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _report(i: int, n: int, ep: dict[str, Any], t0: float) -> None:
    print(f"  {i + 1}/{n}  {ep['scenario']} {ep['controller']} seed {ep['seed']}: "
          f"x {100 * ep['rms_x']:.1f} y {100 * ep['rms_y']:.1f} z {100 * ep['rms_z']:.2f} cm "
          f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", action="append", metavar="NAME", required=True,
                   help="a scenario (repeatable)")  # fmt: skip
    p.add_argument("--controller", action="append", metavar="KIND",
                   help="rafsmc, afsmc2, smc, pid (repeatable; default: rafsmc and pid)")
    p.add_argument("--seeds", type=int, default=20, metavar="N", help="seeds 1..N (default 20)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated s per episode")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="processes (default 1; the machine's cores are shared)")  # fmt: skip
    p.add_argument("--vehicle", metavar="FILE", help="the vehicle file with the gains (default: "
                   "the shipped config/ariana-i.toml)")  # fmt: skip
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


def run_command(args: argparse.Namespace) -> int:
    kinds = args.controller or ["rafsmc", "pid"]
    for k in kinds:
        if k not in {c.value for c in ControllerKind}:
            print(f"rov-hil sweep: unknown controller {k!r}", file=sys.stderr)
            return 2
    for s in args.scenario:
        load_scenario(s)  # a bad name is a clean error before anything runs
    if args.seeds < 1:
        print("rov-hil sweep: --seeds must be >= 1", file=sys.stderr)
        return 2
    vehicle = Path(args.vehicle) if args.vehicle else None
    if vehicle is not None:
        load_system_config(vehicle)  # a bad file is a clean error before anything runs
    summary = sweep(args.scenario, kinds, range(1, args.seeds + 1), Path(args.out),
                    duration_s=args.duration, workers=max(1, args.workers),
                    vehicle=vehicle)  # fmt: skip
    print(format_table(summary))
    print(f"\nwritten: {args.out}/episodes.jsonl, summary.json")
    return 0


__all__ = ["run_episode", "summarise_episodes", "sweep"]
