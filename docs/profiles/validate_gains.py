"""Held-out check of tuned gains (docs/campaigns.md, Tuning).

The same N episodes of a campaign file (seed S) with the configured gains and with a gains
file, on the batch runner in two processes; prints per DOF the p50 and p95 of the RMS, the
median thrust total variation, the hold noise (when the scenario holds) and the tuner's J
(w = 0.1).

    python docs/profiles/validate_gains.py CAMPAIGN GAINS.toml N SEED [LAW]
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import tomllib
from typing import Any

import numpy as np


def _run(args: tuple[Any, Any]) -> dict[str, Any]:
    from hil_sim.campaign.runners import RUNNERS

    ep, spec = args
    return RUNNERS["batch"](ep, spec)


def main() -> None:
    from controller.dof import DOF_NAMES
    from hil_sim.campaign.episodes import draw_episodes
    from hil_sim.campaign.spec import load_campaign
    from hil_sim.campaign.tune import objective

    camp, gfile, n, seed = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    law = sys.argv[5] if len(sys.argv) > 5 else "rafsmc"
    spec = load_campaign(camp)
    with open(gfile, "rb") as f:
        tuned = tomllib.load(f)["controller"][law]
    cases = (("configured", None), ("tuned", {law: {k: tuple(v) for k, v in tuned.items()}}))
    with mp.get_context("spawn").Pool(2) as pool:
        for name, gains in cases:
            kw = {"gains": gains} if gains else {}
            eps = draw_episodes(spec, n, (law,), seed, **kw)
            rows = pool.map(_run, [(e, spec) for e in eps])
            ok = [r for r in rows if r["status"] == "ok"]
            line = [f"{name:10s} ok {len(ok)}/{len(rows)} J={objective(rows, 0.1):.3f}"]
            for d in DOF_NAMES:
                v = np.array([r[f"rms_{d}"] for r in ok])
                v = v[np.isfinite(v)]
                if v.size:
                    sc = 100.0 if d in ("x", "y", "z") else 57.29578  # cm | deg
                    p50, p95 = np.median(v) * sc, np.percentile(v, 95) * sc
                    line.append(f"{d} p50 {p50:.2f} p95 {p95:.2f}")
            tv = np.median([r["thrust_tv_N_per_s"] for r in ok])
            line.append(f"tv p50 {tv:.0f} N/s")
            hold = np.array([r.get("hold_force_std_N", np.nan) for r in ok])
            if np.isfinite(hold).any():
                h = hold[np.isfinite(hold)]
                line.append(f"hold std p50 {np.median(h):.2f} p95 {np.percentile(h, 95):.2f} N")
            print(" | ".join(line), flush=True)


if __name__ == "__main__":
    main()
