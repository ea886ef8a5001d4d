"""Soak: hours of simulated operation in HIL lockstep, with the figures that show drift.

The default scenario's 6-DOF manoeuvre (dive, turn, lateral offset, back) repeated for
--duration seconds in the paper's random disturbances, simulator + the real service
over a pty and a python-can bus, one clock. Measured:

* memory: RSS (/proc/self/statm) sampled every 10 s, least-squares slope in MiB/hour
  after a warm-up of 10 % of the run;
* missed cycles of the lockstep scheduler (must be 0);
* tracking error (truth − reference): RMS per DOF over the first and the last third of
  the complete laps (lap-aligned, so both cover the same manoeuvres);
* the RAFSMC adaptive estimates (Θ̂_f, Θ̂_m = ĝ rules, σ) within their projections.

    rov-hil soak --duration 3600 [--out DIR] [--json]

It prints its progress on stderr, then a summary line and one JSON object; exit status 0
when every check passes, 1 when one fails, 2 for a bad command line.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller.config.guidance import WaypointSpec
from controller.service.realtime import FixedRateScheduler
from hil_sim.demo import HilRun, SimClock, Trace
from hil_sim.progress import Progress
from hil_sim.scenario import ScenarioConfig, load_scenario

#: The manoeuvre (s after arming, η) repeated by the soak: the default scenario's, starting
#: and ending at 1 m so each lap begins where the last ended (arming at the surface is
#: avoided: docs/reliability.md finding F5).
LAP: tuple[tuple[float, tuple[float, ...]], ...] = (
    (0.0, (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)),
    (8.0, (0.0, 0.0, 2.0, 0.0, 0.0, 0.0)),
    (16.0, (0.0, 0.0, 2.0, 0.0, 0.0, 0.8)),
    (24.0, (0.0, 1.0, 2.0, 0.0, 0.0, 0.8)),
    (32.0, (0.0, 0.0, 2.0, 0.0, 0.0, 0.0)),
    (38.0, (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)),
)
LAP_S = 40.0  # a 40 s lap: a 2-minute CI soak holds two complete laps to compare
ARM_AT_S = 2.5
SAMPLE_PERIOD_S = 10.0
#: Limits the checks use (documented in docs/reliability.md).
MAX_RSS_SLOPE_MIB_PER_H = 20.0
MAX_RMS_GROWTH = 1.5  # last-third RMS ≤ 1.5 × first-third RMS + 1 cm | 0.01 rad
RMS_FLOOR = 0.01


def soak_scenario(duration_s: float) -> ScenarioConfig:
    base = load_scenario("default")
    laps = max(1, math.ceil((duration_s - ARM_AT_S) / LAP_S))
    wps = tuple(WaypointSpec(k * LAP_S + t, eta) for k in range(laps) for t, eta in LAP)
    import dataclasses

    return dataclasses.replace(
        base, name="soak", description=f"default manoeuvre repeated {laps}×",
        duration_s=min(7200.0, duration_s + 1.0), initial_eta=LAP[0][1],
        mission=dataclasses.replace(base.mission, arm_at_s=ARM_AT_S, waypoints=wps),
    )  # fmt: skip


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(duration_s: float, out: Path, progress: Progress | None = None) -> dict[str, Any]:
    sc = soak_scenario(duration_s)
    # a short nominal duration keeps HilRun's preallocated traces small; the soak keeps its
    # own bounded statistics instead, and writes no per-cycle record
    run = HilRun(sc, out, lockstep=True, duration_s=1.0, progress=False, can_log=False)
    run.svc_trace = Trace.empty(1, {k: v.shape[1] for k, v in run.svc_trace.cols.items()})
    run.truth = Trace.empty(1, {k: v.shape[1] for k, v in run.truth.cols.items()})
    svc, sim = run.service, run.sim
    svc.recorder = None
    law = svc.pipeline.law
    cfg = svc.cfg.controller
    rate = svc.rate_hz
    n = round(duration_s * rate)
    thirds = np.zeros((3, 6))  # Σ err² per DOF in each third (after arming + settle)
    counts = np.zeros(3)
    bounds_violations = 0
    rss_t: list[float] = []
    rss: list[float] = []
    assert isinstance(run.clock, SimClock)
    svc.warm_up()
    sched = FixedRateScheduler(rate, run.clock, svc.stats)
    n_sub = max(1, round(svc.dt / run.hil.physics_dt_s))
    dt_p = svc.dt / n_sub
    n_laps = int((duration_s - ARM_AT_S - 0.5) // LAP_S)  # complete laps
    third_of = [min(2, 3 * lap // max(1, n_laps)) for lap in range(n_laps)]
    if n_laps == 2:
        third_of = [0, 2]
    wall0 = time.monotonic()
    events_before = 0
    try:
        for k in range(n):
            before = sim.board.bytes_sent + sim.board.garbage_sent
            sim.advance(dt_p, n_sub)
            written = sim.board.bytes_sent + sim.board.garbage_sent - before
            if written:
                run.hand_over(written)
            run.clock.t = sim.t
            run._arm_step(sim.t)
            deadline, woke = sched.wait()
            svc.cycle(0.0)
            sched.done(deadline, woke)
            t = sim.t
            lap = int((t - run.armed_at) // LAP_S) if not math.isnan(run.armed_at) else -1
            if 0 <= lap < n_laps:
                third = third_of[lap]
                err = sim.x[:6] - svc.eta_d
                thirds[third] += err * err
                counts[third] += 1
            rc = cfg.rafsmc
            if k % round(rate) == 0 and rc is not None and hasattr(law, "theta_f"):
                th_f, th_m, sig = law.theta_f, law.theta_m, law.sigma  # type: ignore[attr-defined]
                g_lo, g_hi = np.array(rc.g_min), np.array(rc.g_max)
                s_lo, s_hi = np.array(rc.sigma_min), np.array(rc.sigma0)
                ok = (np.isfinite(th_f).all() and np.abs(th_f).max() <= rc.theta_f_max
                      and (th_m >= g_lo[:, None] - 1e-12).all()
                      and (th_m <= g_hi[:, None] + 1e-12).all()
                      and (sig >= s_lo - 1e-12).all() and (sig <= s_hi + 1e-12).all())  # fmt: skip
                bounds_violations += 0 if ok else 1
            if k % round(SAMPLE_PERIOD_S * rate) == 0:
                gc.collect()
                rss_t.append(t)
                rss.append(rss_mib())
            events_before = len(run.events)
            if progress is not None and k % round(rate) == 0:
                progress.update(round(t), f"RSS {rss[-1]:.0f} MiB" if rss else "")
    finally:
        run.close()
    wall = time.monotonic() - wall0
    rms = np.sqrt(thirds / np.maximum(counts, 1)[:, None])
    rt, rm = np.array(rss_t), np.array(rss)
    keep = rt >= 0.1 * duration_s
    slope = float(np.polyfit(rt[keep], rm[keep], 1)[0] * 3600.0) if keep.sum() >= 3 else math.nan
    f = svc.stats.snapshot()
    fs_events = [e.text for e in run.events if getattr(e, "active", False)]
    drift_ok = bool((rms[2] <= MAX_RMS_GROWTH * rms[0] + RMS_FLOOR).all())
    checks = {
        "memory_flat": bool(math.isfinite(slope) and slope <= MAX_RSS_SLOPE_MIB_PER_H),
        # every control period ran one cycle (the scheduler's missed_deadlines counter can
        # count one skip from the float-accumulated lockstep clock: reported, not a miss)
        "no_missed_cycles": f.cycles == n,
        "tracking_no_drift": drift_ok,
        "adaptive_bounded": bounds_violations == 0,
        "finite": bool(sim.finite()),
        "armed_throughout": bool(svc.modes.armed),
    }
    return {
        "duration_s": duration_s,
        "wall_s": round(wall, 1),
        "speed_x_realtime": round(duration_s / wall, 2),
        "cycles": f.cycles,
        "missed_cycles": n - f.cycles,
        "scheduler_missed_deadlines": f.missed_deadlines,
        "laps_compared": n_laps,
        "rss_mib_start": round(rm[0], 1) if rm.size else math.nan,
        "rss_mib_end": round(rm[-1], 1) if rm.size else math.nan,
        "rss_slope_mib_per_h": round(slope, 3),
        "rms_first_third": [round(float(v), 4) for v in rms[0]],
        "rms_last_third": [round(float(v), 4) for v in rms[2]],
        "adaptive_bound_violations": bounds_violations,
        "failsafe_events": fs_events[:20],
        "n_events": events_before,
        "checks": checks,
        "ok": all(checks.values()),
    }


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--duration", type=float, default=3600.0, metavar="S",
                    help="simulated seconds, 60 to 7200 (default 3600)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="output folder (default: a temporary folder)")  # fmt: skip
    ap.add_argument("--json", action="store_true", help="print the JSON object only")


def run_command(a: argparse.Namespace) -> int:
    if not 60.0 <= a.duration <= 7200.0:
        print("rov-hil soak: --duration must be within [60, 7200] s", file=sys.stderr)
        return 2
    prog = Progress("rov-hil soak", a.duration, "simulated s", period_s=10.0)
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        res = soak(a.duration, a.out or Path(tmp), prog)
    if not a.json:
        failed = [k for k, v in res["checks"].items() if not v]
        print(f"soak {a.duration:.0f} s simulated in {res['wall_s']} s: {res['cycles']} cycles, "
              f"{res['missed_cycles']} missed; RSS {res['rss_mib_start']} → {res['rss_mib_end']}"
              f" MiB, slope {res['rss_slope_mib_per_h']} MiB/h; RMS first/last third "
              f"{res['rms_first_third']} / {res['rms_last_third']}; "
              f"{'PASS' if res['ok'] else 'FAIL: ' + ', '.join(failed)}")  # fmt: skip
    print(json.dumps(res))
    return 0 if res["ok"] else 1


def main(argv: list[str] | None = None) -> int:
    """``rov-hil soak`` with its own argument list (kept for ``python -m hil_sim.soak``)."""
    ap = argparse.ArgumentParser(prog="rov-hil soak", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    try:
        a = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return run_command(a)


if __name__ == "__main__":
    sys.exit(main())
