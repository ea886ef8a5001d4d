"""``campaign_episodes_per_min``: how many 60-s RAFSMC episodes (6 DOF, 200 Hz control,
1 kHz physics, the board's noise and the service's estimator) the batch simulator steps per
minute of wall time on this machine's cores, one worker process per core as a local Ray
campaign runs them. ``rov-bench`` reports it next to ``lockstep_realtime_factor``."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from typing import Any

__all__ = ["BATCH_GROUP", "BATCH_KEY", "campaign_episodes_per_min"]

EPISODE_S = 60.0  # simulated s per episode


def _worker(args: tuple[int, int, float]) -> float:
    """Run ``n`` episodes from index ``first``; returns the wall time (s) after a warm-up."""
    from hil_sim.campaign.episodes import draw_episodes
    from hil_sim.campaign.runners import RUNNERS
    from hil_sim.campaign.spec import parse_campaign

    first, n, duration = args
    warm = parse_campaign({"campaign": {"duration_s": 10.0}}, "(bench)")
    RUNNERS["batch"](draw_episodes(warm, 1, ("rafsmc",), 99, scenario="default")[0], warm)
    spec = parse_campaign({"campaign": {"duration_s": duration}}, "(bench)")
    eps = draw_episodes(spec, first + n, ("rafsmc",), 1, scenario="default")[first:]
    t0 = time.perf_counter()
    for ep in eps:
        row = RUNNERS["batch"](ep, spec)
        if row["status"] != "ok":
            raise RuntimeError(f"bench episode {ep.episode_id}: {row['status']}")
    return time.perf_counter() - t0


def campaign_episodes_per_min(per_worker: int, workers: int | None = None,
                              duration_s: float = EPISODE_S) -> dict[str, Any]:  # fmt: skip
    """Episodes per wall minute over ``workers`` processes (default: the cores)."""
    w = workers or len(os.sched_getaffinity(0))
    with mp.get_context("spawn").Pool(w) as pool:
        walls = pool.map(_worker, [(i * per_worker, per_worker, duration_s) for i in range(w)])
    return {"campaign_episodes_per_min": w * per_worker / max(walls) * 60.0,
            "campaign_episode_wall_s": max(walls) / per_worker}  # fmt: skip


#: rov-bench's key: (name, what, unit, target)
BATCH_KEY = ("campaign_episodes_per_min", "batch simulator, 60-s RAFSMC episodes, all cores",
             "/min", "≥ 1000")  # fmt: skip
#: rov-bench's group: (name, counts → figures, counts → repetitions text, keys)
BATCH_GROUP = (
    "campaign",
    lambda c: campaign_episodes_per_min(1 if c["lockstep_s"] < 10.0 else 3),
    lambda c: f"{1 if c['lockstep_s'] < 10.0 else 3} × 60-s episode(s) per core",
    ("campaign_episodes_per_min", "campaign_episode_wall_s"),
)
