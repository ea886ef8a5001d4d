"""How much of each DOF's error is the estimate's own: docs/robustness.md, "Why the misses".

    python docs/profiles/estimate_floor.py light_vehicle 20       # 20 seeds, RAFSMC and PID
    python docs/profiles/estimate_floor.py current_step 10        # standing offsets by seed
    python docs/profiles/estimate_floor.py default 10 60          # a 60-s run, by seed

Per lockstep HIL episode (seeds 1…N): the law's RMS of truth − reference after the settle
time (``summary.json``), the estimate's RMS of truth − estimate over the same cycles, and
that error averaged over 5 s (the part a loop follows); for a step scenario, the standing
offsets and the hold std. About 10 s of wall time an episode on these 2 cores.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

DOFS = ("x", "y", "z", "roll", "pitch", "yaw")


def episode(job: tuple[str, str, int, float | None]) -> dict[str, Any]:
    from controller.config import ControllerKind, load_system_config
    from hil_sim.demo import HilRun
    from hil_sim.scenario import load_scenario

    name, kind, seed, duration = job
    base = load_system_config()
    system = dataclasses.replace(base, controller=dataclasses.replace(
        base.controller, kind=ControllerKind(kind)))  # fmt: skip
    sc = dataclasses.replace(load_scenario(name), seed=seed)
    with tempfile.TemporaryDirectory() as d:
        run = HilRun(sc, Path(d), lockstep=True, duration_s=duration, system=system,
                     progress=False, can_log=False, mavlink=False)  # fmt: skip
        s = run.run()
        t_true, t_est = run.truth.times, run.svc_trace.times
        eta_true, eta_est = run.truth.view("eta"), run.svc_trace.view("eta")
    out: dict[str, Any] = {"kind": kind, "seed": seed}
    after = t_est > (s["armed_at_s"] or 0.0) + sc.expect.settle_s
    window = 1000  # 5 s of 200-Hz cycles
    for i, n in enumerate(DOFS):
        err = eta_est[after, i] - np.interp(t_est[after], t_true, eta_true[:, i])
        slow = np.convolve(err, np.ones(window) / window, mode="valid")
        out[f"law_{n}"] = s["dof"][n]["rms_error"]
        out[f"est_{n}"] = float(np.sqrt(np.mean(err**2)))
        out[f"slow_{n}"] = float(np.sqrt(np.mean(slow**2)))
    std = s["commands"]["hold_command_std_N"]
    out["hold_std_N"] = max(std) if std else math.nan
    out["offset"] = s["steps"][0]["standing_offset"] if s["steps"] else None
    return out


def scale(n: str) -> tuple[float, str]:
    return (100.0, "cm") if n in ("x", "y", "z") else (math.degrees(1.0), "°")


def main() -> None:
    name, seeds = sys.argv[1], int(sys.argv[2])
    duration = float(sys.argv[3]) if len(sys.argv) > 3 else None
    kinds = ("rafsmc", "pid") if name.endswith("_vehicle") else ("rafsmc",)
    jobs = [(name, k, s, duration) for s in range(1, seeds + 1) for k in kinds]
    with mp.get_context("spawn").Pool(2) as pool:
        eps = pool.map(episode, jobs)
    raf = [e for e in eps if e["kind"] == "rafsmc"]
    pid = [e for e in eps if e["kind"] == "pid"]

    def pct(rows: list[dict[str, Any]], key: str, q: float) -> float:
        return float(np.percentile([r[key] for r in rows], q))

    print(f"{name}, seeds 1-{seeds}" + (f", {duration:g} s" if duration else ""))
    print("| DOF | RAFSMC's error, p95 | half the PID's p95 | the estimate's error, p50 / p95 "
          "| its 5-s mean, p50 / p95 |")
    print("|---|---|---|---|---|")
    for n in DOFS:
        f, u = scale(n)
        half = f"{0.5 * pct(pid, f'law_{n}', 95) * f:.3g} {u}" if pid else "—"
        print(f"| {n} | {pct(raf, f'law_{n}', 95) * f:.3g} {u} | {half} "
              f"| {pct(raf, f'est_{n}', 50) * f:.3g} / {pct(raf, f'est_{n}', 95) * f:.3g} {u} "
              f"| {pct(raf, f'slow_{n}', 50) * f:.3g} / {pct(raf, f'slow_{n}', 95) * f:.3g} {u} |")
    raf.sort(key=lambda r: r["seed"])
    print("by seed (RAFSMC): " + "; ".join(
        f"{r['seed']}: x {r['law_x'] * 100:.2f} y {r['law_y'] * 100:.2f} cm"
        + (f", hold {r['hold_std_N']:.2f} N" if math.isfinite(r["hold_std_N"]) else "")
        + ("" if r["offset"] is None else ", offset x {:+.2f} y {:+.2f} z {:+.3f} cm".format(
            *(100 * r["offset"][k] for k in ("x", "y", "z"))))
        for r in raf))  # fmt: skip
    if raf[0]["offset"] is not None:
        ok = sum(all(abs(r["offset"][k]) <= 0.01 for k in ("x", "y", "z")) for r in raf)
        print(f"seeds with every standing offset <= 1 cm: {ok} of {len(raf)}")
    else:
        ok = sum(r["law_x"] <= 0.03 and r["law_y"] <= 0.03 for r in raf)
        print(f"seeds with x and y <= 3 cm RMS: {ok} of {len(raf)}")


if __name__ == "__main__":
    main()
