"""The simulators a campaign runs its episodes on; one chunk of episodes per call.

``hil``
    The full lockstep HIL, one episode after the other: the simulator and the real control
    service over a pseudo-terminal and a virtual CAN bus, exactly what ``rov-hil demo
    --lockstep`` runs. Slow (a few times real time) and exact: the reference the batch
    simulator is checked against, and what ``rov-hil demo --replay`` shows.

``batch``
    The batch simulator (:mod:`hil_sim.batch`): the same plant, sea, sensor models, rotor
    kernel, estimator, reference and compiled control pipeline in one process, without the
    serial line, the CAN bus and the service's supervision around them. The default: its
    mean per-DOF RMS agrees with ``hil``'s within 10 % (tests/campaign/test_batch.py).

Every runner returns one row per episode, never raises for an episode: an episode whose
files do not parse, or whose simulation raises, is a row with status ``error`` and the
message, and the chunk goes on.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ConfigError, ControllerKind, SystemConfig, load_system_config
from hil_sim.campaign.episodes import EpisodeSpec, build_episode
from hil_sim.campaign.metrics import empty_metrics, episode_metrics, hold_metrics, summary_row
from hil_sim.campaign.spec import CampaignSpec, parse_campaign

__all__ = ["RUNNERS", "episode_system", "run_chunk"]


def episode_system(ep: EpisodeSpec, base: SystemConfig | None = None) -> SystemConfig:
    """The service's config for an episode: the vehicle file with the episode's controller
    and gain overrides (checked by the same rules as the file)."""
    system = base or load_system_config()
    ctrl = dataclasses.replace(system.controller, kind=ControllerKind(ep.controller))
    for law, key, vec in ep.gains:
        gains = getattr(ctrl, law)
        if gains is None:
            raise ConfigError("gains", f"controller.{law}", "no such law configured")
        try:
            gains = dataclasses.replace(gains, **{key: tuple(vec)})
        except (TypeError, ValueError) as exc:
            raise ConfigError("gains", f"controller.{law}.{key}", str(exc)) from None
        ctrl = dataclasses.replace(ctrl, **{law: gains})
    return dataclasses.replace(system, controller=ctrl)


def _forces(speeds: np.ndarray, system: SystemConfig) -> np.ndarray:
    th = system.vehicle.thrusters
    fwd = np.array([t.ct_forward_N_per_rps2 for t in th])
    rev = np.array([t.ct_reverse_N_per_rps2 for t in th])
    ct = np.where(speeds >= 0.0, fwd, rev)
    return ct * speeds * np.abs(speeds)


def hil_episode(ep: EpisodeSpec, spec: CampaignSpec, out_dir: Path) -> Any:
    """Run one episode in the full lockstep HIL into ``out_dir``; returns the HilRun (its
    summary.json written, as ``rov-hil demo`` writes it)."""
    from hil_sim.demo import HilRun

    sc, hil = build_episode(ep, spec)
    system = episode_system(ep)
    run = HilRun(sc, out_dir, lockstep=True, system=system, hil=hil, progress=False,
                 can_log=True, mavlink=False)  # fmt: skip
    run.run()
    return run


def run_hil_episode(ep: EpisodeSpec, spec: CampaignSpec) -> dict[str, Any]:
    """One episode in the full lockstep HIL (the serial and CAN path included)."""
    from hil_sim.demo import HilRun

    sc, hil = build_episode(ep, spec)
    system = episode_system(ep)
    with tempfile.TemporaryDirectory(prefix="rov-episode-") as tmp:
        run = HilRun(sc, Path(tmp), lockstep=True, system=system, hil=hil, progress=False,
                     can_log=False, mavlink=False)  # fmt: skip
        run.run()
    return hil_row(run)


def hil_row(run: Any) -> dict[str, Any]:
    """An episode's row fields from a finished HilRun."""
    from hil_sim.demo_metrics import hold_mask, tracking_errors

    t, err, closed = tracking_errors(run)
    st = run.svc_trace
    armed = st.view("armed")[:, 0] > 0.5
    speeds = st.view("speed")[armed]
    th = run.system.vehicle.thrusters
    law = run.service.pipeline.law
    adaptive: dict[str, Any] = {}
    if law.kind in (ControllerKind.RAFSMC, ControllerKind.AFSMC2):
        adaptive["g_hat"] = st.view("g_hat")[armed]
        adaptive["f_hat"] = np.asarray(getattr(law, "theta_f", np.zeros(0)))
    if law.kind is ControllerKind.RAFSMC:
        adaptive["sigma"] = st.view("sigma")[armed]
    metrics, status = episode_metrics(
        t, err, closed, _forces(speeds, run.system),
        np.array([x.force_min_N for x in th]), np.array([x.force_max_N for x in th]), adaptive,
    )  # fmt: skip
    metrics.update(hold_metrics(st.times, st.view("force"), hold_mask(run)))
    if not run.sim.finite():
        status = "diverged"
    return {"status": status, "message": "", **metrics}


def run_batch_episode(ep: EpisodeSpec, spec: CampaignSpec) -> dict[str, Any]:
    """One episode on the batch simulator (no serial or CAN encoding)."""
    from hil_sim.batch.episode import batch_row

    sc, hil = build_episode(ep, spec)
    return batch_row(episode_system(ep, _shipped_system()), hil, sc)


@functools.lru_cache(maxsize=1)
def _shipped_system() -> SystemConfig:
    """The shipped vehicle config, parsed once per process (it is frozen; the batch runner
    reads it for every episode)."""
    return load_system_config()


#: runner name → function (episode, spec) → row fields
RUNNERS: dict[str, Callable[[EpisodeSpec, CampaignSpec], dict[str, Any]]] = {
    "hil": run_hil_episode,
    "batch": run_batch_episode,
}


def _base_row(ep: EpisodeSpec) -> dict[str, Any]:
    return {"episode_id": ep.episode_id, "index": ep.index, "controller": ep.controller,
            "seed": ep.seed, **dict(ep.params)}  # fmt: skip


def run_chunk(payload: dict[str, Any]) -> list[dict[str, Any]]:
    """Run a chunk: ``{"spec": (raw tables, source), "episodes": [...], "runner": name}``.

    Also the Ray task's body (a plain function of plain data, so that it pickles to a
    cluster). ``"crash_marker"``, when given, is a file path: the first call that finds it
    missing creates it and kills its own process (the fault injection of the worker-death
    test, docs/campaigns.md).
    """
    marker = payload.get("crash_marker")
    if marker:
        m = Path(marker)
        if not m.exists():
            m.write_text("crashed once\n")
            import os

            os._exit(17)  # a worker that dies mid-chunk: Ray retries the chunk
    raw, source = payload["spec"]
    spec = parse_campaign(raw, source)
    run_one = RUNNERS[payload.get("runner", "hil")]
    rows: list[dict[str, Any]] = []
    for ep in payload["episodes"]:
        row = _base_row(ep)
        t0 = time.perf_counter()
        try:
            row.update(run_one(ep, spec))
        except Exception as exc:  # an episode that raises is a row, and the chunk goes on
            row.update(empty_metrics())
            last = traceback.extract_tb(exc.__traceback__)[-1:]
            where = f" at {Path(last[0].filename).name}:{last[0].lineno}" if last else ""
            row.update(status="error", message=f"{type(exc).__name__}: {exc}{where}")
        row["wall_s"] = time.perf_counter() - t0
        row.update({k: row.get(k, math.nan) for k in summary_row({})})
        rows.append(row)
    return rows


def chunks(episodes: Sequence[EpisodeSpec], size: int) -> list[list[EpisodeSpec]]:
    return [list(episodes[i:i + size]) for i in range(0, len(episodes), size)]
