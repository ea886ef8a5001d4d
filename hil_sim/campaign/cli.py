"""``rov-hil campaign`` and ``rov-hil tune``, and the replay of an episode in the HIL."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from controller.config import ConfigError

__all__ = ["add_campaign_arguments", "cmd_campaign", "replay_episode"]

DEFAULT_RUNNER = "batch"


def add_campaign_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="NAME", help="the base scenario (default: the "
                   "campaign file's, else default)")  # fmt: skip
    p.add_argument("--runs", type=int, metavar="N", help="episodes per controller")
    p.add_argument("--controllers", default="rafsmc", metavar="LIST",
                   help="comma-separated: rafsmc, afsmc2, smc, pid (default: rafsmc)")  # fmt: skip
    p.add_argument("--perturb", metavar="FILE", help="the campaign file (distributions; "
                   "default: none, each episode only another seed)")  # fmt: skip
    p.add_argument("--seed", type=int, default=1, metavar="S", help="the campaign's seed")
    p.add_argument("--duration", type=float, metavar="S", help="each episode's simulated "
                   "seconds (default: the campaign file's, else the scenario's)")  # fmt: skip
    p.add_argument("--out", metavar="DIR", help="a new folder (default: "
                   "runs/campaign-<UTC time>/)")  # fmt: skip
    p.add_argument("--resume", metavar="DIR", help="finish an interrupted campaign")
    p.add_argument("--address", metavar="ADDR", help="a Ray cluster: auto, ray://HOST:10001 or "
                   "HOST:6379 (default: a local Ray on this machine's cores)")  # fmt: skip
    p.add_argument("--runner", default=DEFAULT_RUNNER, choices=["batch", "hil"],
                   help="the simulator: batch (default; no serial or CAN encoding, "
                   "docs/campaigns.md) or hil (the full lockstep HIL, serial and CAN "
                   "included)")  # fmt: skip
    p.add_argument("--chunk", type=int, default=4, metavar="N", help="episodes per Ray task")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--crash-once", metavar="FILE", help=argparse.SUPPRESS)  # fault injection


def _spec_from(tables: dict[str, Any], source: str) -> Any:
    from hil_sim.campaign.spec import parse_campaign

    return parse_campaign(tables, source)


def cmd_campaign(args: argparse.Namespace) -> int:
    from hil_sim.campaign.engine import ClusterError, connect, default_out_dir
    from hil_sim.campaign.episodes import build_episode, draw_episodes
    from hil_sim.campaign.spec import load_campaign, parse_campaign
    from hil_sim.campaign.store import CampaignStore

    if args.resume:
        out = Path(args.resume)
        store = CampaignStore(out)
        try:
            meta = store.meta()
        except FileNotFoundError as exc:
            print(f"rov-hil campaign: {exc}", file=sys.stderr)
            return 2
        spec = parse_campaign(meta["tables"], meta["source"])
        controllers = tuple(meta["controllers"])
        runs, seed = meta["runs"], meta["seed"]
        runner, scenario = meta["runner"], meta["scenario"]
    else:
        if args.runs is None or args.runs < 1:
            print("rov-hil campaign: --runs N (≥ 1) is required", file=sys.stderr)
            return 2
        if args.chunk < 1:
            print("rov-hil campaign: --chunk must be ≥ 1", file=sys.stderr)
            return 2
        spec = load_campaign(args.perturb) if args.perturb else parse_campaign({}, "(none)")
        if args.duration is not None:
            import dataclasses

            if not 0.0 < args.duration <= 7200.0:
                print("rov-hil campaign: --duration must be in (0, 7200] s", file=sys.stderr)
                return 2
            spec = dataclasses.replace(spec, duration_s=args.duration)
            spec = dataclasses.replace(spec, raw={**spec.raw, "campaign": {
                **spec.raw.get("campaign", {}), "duration_s": args.duration}})  # fmt: skip
        controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        runs, seed, runner, scenario = args.runs, args.seed, args.runner, args.scenario
        out = Path(args.out) if args.out else default_out_dir()
        store = CampaignStore(out)
    episodes = draw_episodes(spec, runs, controllers, seed, scenario=scenario)
    build_episode(episodes[0], spec)  # a file the draws make invalid fails before anything runs
    try:
        started = connect(args.address)  # an unreachable cluster fails before a folder is made
    except ClusterError as exc:
        print(f"rov-hil campaign: {exc}", file=sys.stderr)
        return 1
    try:
        return _run(args, out, store, spec, episodes, meta_args=(runs, controllers, seed, runner,
                                                                  scenario))  # fmt: skip
    finally:
        if started:
            import ray

            ray.shutdown()


def _run(args: argparse.Namespace, out: Path, store: Any, spec: Any, episodes: list[Any],
         meta_args: tuple[Any, ...]) -> int:  # fmt: skip
    from hil_sim.campaign.engine import campaign_meta, run_episodes
    from hil_sim.campaign.report import summarise, write_plots, write_summary
    from hil_sim.progress import Progress

    runs, controllers, seed, runner, scenario = meta_args
    if not args.resume:
        try:
            store.create(campaign_meta(spec, runs, controllers, seed, runner, scenario))
        except FileExistsError as exc:
            print(f"rov-hil campaign: {exc}", file=sys.stderr)
            return 2
    done0 = len(store.done_ids())
    print(f"rov-hil campaign: {len(episodes)} episodes ({runs} × {', '.join(controllers)}), "
          f"scenario {scenario or spec.scenario}, runner {runner}, "
          f"{done0} already done -> {out}", file=sys.stderr, flush=True)  # fmt: skip
    prog = Progress("rov-hil campaign", len(episodes), "episodes", period_s=5.0)

    def on_progress(done: int, total: int, errors: int) -> None:
        prog.update(done, f"{errors} errors" if errors else "")

    t0 = time.monotonic()
    res = run_episodes(episodes, spec, store, runner=runner, chunk_size=args.chunk,
                       on_progress=on_progress, crash_marker=args.crash_once)  # fmt: skip
    rows = store.rows()
    summary = summarise(rows, store.meta(), time.monotonic() - t0, res.episodes_per_min)
    write_summary(out, summary)
    plots = [] if args.no_plots else write_plots(out, rows)
    prog.finish(f"{res.episodes_per_min:.0f} episodes/min" if res.ran else "")
    if res.interrupted:
        print(f"rov-hil campaign: interrupted with {len(rows)} of {len(episodes)} episodes "
              f"written; rov-hil campaign --resume {out} runs the rest",
              file=sys.stderr)  # fmt: skip
        return 130
    _print_summary(summary)
    print(f"\nwritten: {out}/episodes.parquet, summary.json"
          + ("".join(f", {p.name}" for p in plots)))  # fmt: skip
    return 0 if len(rows) == len(episodes) else 1


def _print_summary(s: dict[str, Any]) -> None:
    print(f"{s['episodes']} episodes, {s['failures']} not ok, "
          f"{s['episodes_per_min']} episodes/min")  # fmt: skip
    print(f"{'controller':<10} {'DOF':<6} {'RMS p50':>10} {'p95':>10} {'max':>10} "
          f"{'|offset| p95':>13}")  # fmt: skip
    for c, v in s["controllers"].items():
        for d, fig in v["dof"].items():
            r = fig["rms"]
            print(f"{c:<10} {d:<6} {r['p50']:>10.4f} {r['p95']:>10.4f} {r['max']:>10.4f} "
                  f"{fig['abs_offset']['p95']:>13.4f}")  # fmt: skip


def replay_episode(ref: str, out: Path, plots: bool) -> dict[str, Any]:
    """``DIR:EPISODE_ID``: that episode again in the full lockstep HIL, into ``out``."""
    from hil_sim.campaign.episodes import draw_episodes
    from hil_sim.campaign.runners import hil_episode, hil_row
    from hil_sim.campaign.store import CampaignStore

    folder, sep, ep_id = ref.rpartition(":")
    if not sep or not folder or not ep_id:
        raise ConfigError("command line --replay", "", f"expected DIR:EPISODE_ID, got {ref!r}")
    store = CampaignStore(Path(folder))
    try:
        meta = store.meta()
    except FileNotFoundError as exc:
        raise ConfigError("command line --replay", "", str(exc)) from None
    spec = _spec_from(meta["tables"], meta["source"])
    eps = draw_episodes(spec, meta["runs"], tuple(meta["controllers"]), meta["seed"],
                        scenario=meta["scenario"])  # fmt: skip
    match = [e for e in eps if e.episode_id == ep_id]
    if not match:
        raise ConfigError("command line --replay", "", f"{folder} has no episode {ep_id!r} "
                          f"(e.g. {eps[0].episode_id})")  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    run = hil_episode(match[0], spec, out)
    if plots:
        from hil_sim.demo_plots import write_demo_plots

        write_demo_plots(run, out)
    return {"episode_id": ep_id, "seed": match[0].seed, **dict(match[0].params), **hil_row(run)}
