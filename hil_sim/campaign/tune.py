"""``rov-hil tune``: a controller's gains searched with optuna against a campaign.

Each trial is a small campaign on Ray (the same draws for every trial: the episodes differ
only in the gains) and scores

    J = Σ_DOF p95(RMS_DOF) / scale_DOF  +  w · p50(thrust total variation) / 100 N/s

over the DOF the scenario controls, with ``scale`` 1 cm for x, y, z and 0.3° for the
angles (the targets of docs/robustness.md), and ``w`` (``--tv-weight``, default 0.1) the
price of a restless thruster. The search space is every tunable gain of the law
(``ControlLaw.TUNABLE``: K, Λ, Φ of the sliding-mode laws, Kp, Ki, Kd of the PID) in each
chosen DOF, log-uniform within [configured / f, configured × f] (``--range``, default 4).
An episode that diverges or fails costs ``FAILED_COST``.

``--tv-limit R`` makes the thrust's variation a constraint instead of a price: a trial whose
median total variation exceeds R times the configured gains' (trial 0, measured on the same
draws) is infeasible (optuna's constrained TPE), and the best trial is the best feasible
one. With ``--tv-weight 0 --tv-limit 1`` the search asks for gains that track better
without a larger summed thrust variation than today's. ``--hold-std-limit R`` does the
same for the hold noise (the median over the episodes that hold station of the largest
per-thruster command standard deviation at hold, ``hold_force_std_N``), and
``--tracking-limit R`` for J itself. ``--objective hold`` minimises the hold noise instead
of J (a failed episode still costs ``FAILED_COST``): with ``--tracking-limit 1`` it asks for
smoother commands at hold that track no worse than today's. Several ``--campaign`` files
score a trial on all their episodes together.

Written: ``gains.toml`` (the best trial's gains, which ``rov-controller run --gains FILE``
and ``check-config --gains FILE`` take as an override of ``[controller.<law>]``),
``tune.json`` (every trial), ``objective.png`` and each trial's episode table under
``trials/``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ConfigError, load_system_config
from controller.dof import DOF_NAMES

__all__ = ["FAILED_COST", "add_tune_arguments", "best_trial", "cmd_tune", "hold_objective",
           "median_hold_std", "median_tv", "objective"]

FAILED_COST = 1000.0  # per diverged or failed episode
SCALE = (0.01, 0.01, 0.01, math.radians(0.3), math.radians(0.3), math.radians(0.3))
TV_SCALE_N_PER_S = 100.0
_TUNABLE = {
    "rafsmc": ("k", "lam", "phi"),
    "afsmc2": ("k", "lam", "phi"),
    "smc": ("k", "lam", "phi"),
    "pid": ("kp", "ki", "kd"),
}


def median_hold_std(rows: list[dict[str, Any]]) -> float:
    """The median of ``hold_force_std_N`` over a trial's finished episodes that held (N;
    NaN: none held)."""
    v = np.array([r.get("hold_force_std_N", math.nan) for r in rows if r["status"] == "ok"],
                 dtype=float)  # fmt: skip
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else math.nan


def hold_objective(rows: list[dict[str, Any]]) -> float:
    """The ``--objective hold`` J: the median hold noise (N, :func:`median_hold_std`) plus
    ``FAILED_COST`` per failed episode (``FAILED_COST`` more when nothing held)."""
    bad = sum(1 for r in rows if r["status"] != "ok")
    h = median_hold_std(rows)
    return FAILED_COST * bad + (h if math.isfinite(h) else FAILED_COST)


def best_trial(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """The trial with the lowest J among the feasible ones (among all when none is)."""
    return min(trials, key=lambda t: (not t["feasible"], t["objective"]))


def median_tv(rows: list[dict[str, Any]]) -> float:
    """The median thrust total variation (N/s) of a trial's finished episodes (inf: none)."""
    tv = np.array([r["thrust_tv_N_per_s"] for r in rows if r["status"] == "ok"], dtype=float)
    tv = tv[np.isfinite(tv)]
    return float(np.median(tv)) if tv.size else math.inf


def objective(rows: list[dict[str, Any]], tv_weight: float) -> float:
    """J of one trial's episodes (see the module docstring); lower is better."""
    if not rows:
        return math.inf
    bad = sum(1 for r in rows if r["status"] != "ok")
    ok = [r for r in rows if r["status"] == "ok"]
    j = FAILED_COST * bad
    if ok:
        for i, d in enumerate(DOF_NAMES):
            if not any(r.get(f"controlled_{d}") == 1.0 for r in ok):
                continue
            v = np.array([r[f"rms_{d}"] for r in ok], dtype=float)
            v = v[np.isfinite(v)]
            j += float(np.percentile(v, 95)) / SCALE[i] if v.size else FAILED_COST
        j += tv_weight * median_tv(ok) / TV_SCALE_N_PER_S
    return j


def add_tune_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", required=True, choices=sorted(_TUNABLE), help="the law")
    p.add_argument("--campaign", required=True, metavar="FILE", action="append",
                   help="a campaign file each trial runs (docs/campaigns.md); give it more "
                   "than once to score a trial on all of them")  # fmt: skip
    p.add_argument("--trials", type=int, required=True, metavar="T", help="optuna trials")
    p.add_argument("--runs", type=int, default=8, metavar="N",
                   help="episodes per campaign file per trial (8)")  # fmt: skip
    p.add_argument("--dofs", default="", metavar="LIST", help="tune only these DOF "
                   "(default: every DOF the scenario controls), e.g. z,yaw")  # fmt: skip
    p.add_argument("--range", type=float, default=4.0, dest="range_factor", metavar="F",
                   help="search within [configured/F, configured×F] (4)")  # fmt: skip
    p.add_argument("--tv-weight", type=float, default=0.1, metavar="W",
                   help="weight of the thrust's total variation in J (0.1)")  # fmt: skip
    p.add_argument("--tv-limit", type=float, default=None, metavar="R",
                   help="a constraint: no trial may have a median thrust total variation "
                   "above R × the configured gains' (default: none)")  # fmt: skip
    p.add_argument("--hold-std-limit", type=float, default=None, metavar="R",
                   help="a constraint: no trial may have a median hold-noise (the largest "
                   "per-thruster command std at hold) above R × the configured gains' "
                   "(default: none; needs a campaign whose scenario holds)")  # fmt: skip
    p.add_argument("--tracking-limit", type=float, default=None, metavar="R",
                   help="a constraint: no trial may have a tracking J (with --tv-weight) above "
                   "R × the configured gains' (default: none)")  # fmt: skip
    p.add_argument("--objective", choices=["tracking", "hold"], default="tracking",
                   help="what the search minimises: the tracking J (default) or the hold "
                   "noise (N)")  # fmt: skip
    p.add_argument("--seed", type=int, default=1, metavar="S")
    p.add_argument("--address", metavar="ADDR", help="a Ray cluster (default: local)")
    p.add_argument("--out", metavar="DIR", help="a new folder (default: runs/tune-<UTC time>/)")
    p.add_argument("--chunk", type=int, default=2, metavar="N", help="episodes per Ray task")
    p.add_argument("--runner", default="batch", choices=["batch", "hil"],
                   help="the simulator of each trial's episodes (default: batch)")


def _gains_toml(law: str, gains: dict[str, list[float]], header: str) -> str:
    lines = [f"# {line}" for line in header.splitlines()]
    lines += ["", f"[controller.{law}]"]
    for k, v in gains.items():
        lines.append(f"{k} = [{', '.join(f'{x:.6g}' for x in v)}]")
    return "\n".join(lines) + "\n"


def cmd_tune(args: argparse.Namespace) -> int:
    import optuna

    from hil_sim.campaign.engine import ClusterError, connect, run_episodes
    from hil_sim.campaign.episodes import build_episode, draw_episodes
    from hil_sim.campaign.spec import load_campaign
    from hil_sim.campaign.store import CampaignStore

    if args.trials < 1 or args.runs < 1 or not args.range_factor > 1.0:
        print("rov-hil tune: --trials and --runs must be ≥ 1, --range > 1", file=sys.stderr)
        return 2
    for name, v in (("--tv-limit", args.tv_limit), ("--hold-std-limit", args.hold_std_limit),
                    ("--tracking-limit", args.tracking_limit)):  # fmt: skip
        if v is not None and not (math.isfinite(v) and v > 0):
            print(f"rov-hil tune: {name} must be a positive ratio", file=sys.stderr)
            return 2
    specs = [load_campaign(f) for f in args.campaign]
    law = args.controller
    base = load_system_config()
    cfg = getattr(base.controller, law)
    if cfg is None:
        raise ConfigError("config/ariana-i.toml", f"controller.{law}", "no gains configured")
    for spec in specs:  # fails before Ray starts
        build_episode(draw_episodes(spec, 1, (law,), args.seed)[0], spec)
    dofs = [d.strip() for d in args.dofs.split(",") if d.strip()] or list(DOF_NAMES)
    for d in dofs:
        if d not in DOF_NAMES:
            print(f"rov-hil tune: unknown DOF {d!r} ({', '.join(DOF_NAMES)})", file=sys.stderr)
            return 2
    out = Path(args.out) if args.out else Path("runs") / time.strftime(
        "tune-%Y%m%dT%H%M%SZ", time.gmtime())  # fmt: skip
    if (out / "tune.json").exists():
        print(f"rov-hil tune: {out} already holds a search; give another --out", file=sys.stderr)
        return 2
    (out / "trials").mkdir(parents=True, exist_ok=True)
    configured = {k: list(getattr(cfg, k)) for k in _TUNABLE[law]}
    try:
        started = connect(args.address)
    except ClusterError as exc:
        print(f"rov-hil tune: {exc}", file=sys.stderr)
        return 1
    trials: list[dict[str, Any]] = []
    # the configured gains' median thrust TV (N/s), hold std (N) and tracking J
    ref = [math.inf, math.inf, math.inf]
    t0 = time.monotonic()

    def trial_fn(trial: optuna.Trial) -> float:
        gains = {k: list(v) for k, v in configured.items()}
        for k in gains:
            for i, d in enumerate(DOF_NAMES):
                if d in dofs and gains[k][i] > 0.0:
                    lo, hi = gains[k][i] / args.range_factor, gains[k][i] * args.range_factor
                    gains[k][i] = trial.suggest_float(f"{k}_{d}", lo, hi, log=True)
        rows: list[dict[str, Any]] = []
        for c, spec in enumerate(specs):
            eps = draw_episodes(spec, args.runs, (law,), args.seed,
                                gains={law: {k: tuple(v) for k, v in gains.items()}})  # fmt: skip
            trial_dir = out / "trials" / f"trial-{trial.number:04d}"
            store = CampaignStore(trial_dir if len(specs) == 1 else trial_dir / f"campaign-{c}")
            store.create({"trial": trial.number, "gains": gains, "runner": args.runner,
                          "campaign": str(args.campaign[c])})  # fmt: skip
            run_episodes(eps, spec, store, runner=args.runner, chunk_size=args.chunk)
            rows += store.rows()
        tracking = objective(rows, args.tv_weight)
        tv, hold = median_tv(rows), median_hold_std(rows)
        if trial.number == 0:  # the configured gains': the constraints' references
            ref[0], ref[1], ref[2] = tv, hold, tracking
            if ((args.hold_std_limit is not None or args.objective == "hold")
                    and not math.isfinite(hold)):  # fmt: skip
                raise SystemExit("rov-hil tune: the hold noise: no episode of the "
                                 "campaigns holds station (docs/campaigns.md, Tuning)")  # fmt: skip
            for name, limit, v in (("--tv-limit", args.tv_limit, tv),
                                   ("--hold-std-limit", args.hold_std_limit, hold),
                                   ("--tracking-limit", args.tracking_limit, tracking)):
                if limit is not None and not (math.isfinite(v) and v > 0.0):
                    raise SystemExit(f"rov-hil tune: {name}: the configured gains' figure is "
                                     f"{v!r} on these draws (their episodes failed?); a "
                                     "ratio to it means nothing")  # fmt: skip
        j = tracking if args.objective == "tracking" else hold_objective(rows)
        raw = (tv / ref[0] - args.tv_limit if args.tv_limit is not None else -1.0,
               hold / ref[1] - args.hold_std_limit if args.hold_std_limit is not None
               else -1.0,
               tracking / ref[2] - args.tracking_limit if args.tracking_limit is not None
               else -1.0)  # fmt: skip
        excess = tuple(e if math.isfinite(e) else math.inf for e in raw)
        feasible = all(e <= 0.0 for e in excess)
        trial.set_user_attr("excess", excess)
        trials.append({"number": trial.number, "objective": j, "gains": gains,
                       "tracking_j": tracking, "thrust_tv_p50_N_per_s": tv,
                       "hold_force_std_p50_N": hold, "feasible": feasible})  # fmt: skip
        ok = [t["objective"] for t in trials if t["feasible"]]
        why = f"tracking J {tracking:.3f}, thrust TV {tv:.0f} N/s, hold std {hold:.2f} N"
        print(f"rov-hil tune: trial {trial.number + 1}/{args.trials}: J = {j:.3f}"
              f"{'' if feasible else f' (infeasible: {why})'} "
              f"(best {min(ok) if ok else math.inf:.3f}), "
              f"{time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)  # fmt: skip
        return j

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    constraints = None
    if any(v is not None for v in (args.tv_limit, args.hold_std_limit, args.tracking_limit)):

        def constraints(t: optuna.trial.FrozenTrial) -> tuple[float, ...]:
            return tuple(t.user_attrs.get("excess", (math.inf,) * 3))  # ≤ 0: feasible

    sampler = optuna.samplers.TPESampler(seed=args.seed, constraints_func=constraints)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    try:
        study.enqueue_trial({f"{k}_{d}": configured[k][i] for k in configured
                             for i, d in enumerate(DOF_NAMES)
                             if d in dofs and configured[k][i] > 0.0})  # the configured gains
        study.optimize(trial_fn, n_trials=args.trials)
    except KeyboardInterrupt:
        print("rov-hil tune: interrupted; writing what the finished trials found",
              file=sys.stderr)  # fmt: skip
    finally:
        if started:
            import ray

            ray.shutdown()
    if not trials:
        return 1
    best = best_trial(trials)
    baseline = trials[0]["objective"]
    campaigns = " ".join(f"--campaign {c}" for c in args.campaign)
    header = (f"rov-hil tune --controller {law} {campaigns} --trials "
              f"{args.trials} --runs {args.runs} --seed {args.seed} --tv-weight {args.tv_weight}"
              f"{'' if args.tv_limit is None else f' --tv-limit {args.tv_limit}'}"
              f"{'' if args.hold_std_limit is None else f' --hold-std-limit {args.hold_std_limit}'}"
              f"{'' if args.tracking_limit is None else f' --tracking-limit {args.tracking_limit}'}"
              f"{'' if args.objective == 'tracking' else ' --objective hold'}\n"
              f"best: trial {best['number']}, J = {best['objective']:.4g} (configured gains: "
              f"J = {baseline:.4g}); use: rov-controller run --gains FILE")  # fmt: skip
    (out / "gains.toml").write_text(_gains_toml(law, best["gains"], header))
    report = {"controller": law, "campaign": [str(c) for c in args.campaign],
              "runs_per_trial": args.runs, "hold_std_limit": args.hold_std_limit,
              "configured_hold_force_std_p50_N": ref[1], "objective": args.objective,
              "tracking_limit": args.tracking_limit, "configured_tracking_j": ref[2],
              "dofs": dofs, "tv_weight": args.tv_weight, "tv_limit": args.tv_limit,
              "configured_thrust_tv_p50_N_per_s": ref[0],
              "range_factor": args.range_factor,
              "seed": args.seed, "configured": configured, "configured_objective": baseline,
              "best": best, "trials": trials,
              "top": sorted(trials, key=lambda t: (not t["feasible"], t["objective"]))[:5]
              }  # fmt: skip
    (out / "tune.json").write_text(json.dumps(_finite(report), indent=2) + "\n")
    _plot(out, trials)
    print(f"best trial {best['number']}: J = {best['objective']:.4g} (configured gains "
          f"{baseline:.4g})\nwritten: {out}/gains.toml, tune.json, objective.png")  # fmt: skip
    return 0


def _finite(v: Any) -> Any:
    """``v`` with every non-finite float as None (JSON has no NaN or infinity)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def _plot(out: Path, trials: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    j = np.array([t["objective"] for t in trials])
    fig, ax = plt.subplots(figsize=(6.0, 3.2))
    ax.plot(np.arange(j.size), j, "o", ms=3, label="trial")
    feasible = np.array([t.get("feasible", True) for t in trials], dtype=bool)
    if not feasible.all():
        ax.plot(np.flatnonzero(~feasible), j[~feasible], "x", ms=4, label="infeasible")
    best = np.minimum.accumulate(np.where(feasible, j, np.inf))
    ax.plot(np.arange(j.size), best, "-", label="best feasible so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("J")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "objective.png", dpi=90)
    plt.close(fig)
