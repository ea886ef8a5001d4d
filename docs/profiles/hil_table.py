"""docs/hil.md's results table: every shipped scenario in the lockstep HIL, one row each.

    python docs/profiles/hil_table.py       # about 3 minutes on 2 cores

Each row is what ``rov-hil demo --lockstep --scenario NAME`` puts in ``summary.json``: RMS /
max of truth − reference after the settle time while the DOF is in closed loop, the largest
per-thruster commanded-force std at hold, and the failsafes that were raised.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import tempfile
from pathlib import Path
from typing import Any


def run(name: str) -> tuple[str, dict[str, Any]]:
    from hil_sim.demo import HilRun
    from hil_sim.scenario import load_scenario

    with tempfile.TemporaryDirectory() as d:
        s = HilRun(load_scenario(name), Path(d), lockstep=True, progress=False, can_log=False,
                   mavlink=False).run()  # fmt: skip
    return name, s


def failsafes(s: dict[str, Any]) -> str:
    raised: dict[str, bool] = {}
    for e in s["failsafe_events"]:
        raised[e["failsafe"]] = e["active"]  # the last event of each: still active or not
    if not raised:
        return "none"
    return ", ".join(f"{k} ({'active' if a else 'cleared'})" for k, a in sorted(raised.items()))


def main() -> None:
    from hil_sim.scenario import SCENARIO_DIR

    names = sorted(p.stem for p in Path(SCENARIO_DIR).glob("*.toml"))
    with mp.get_context("spawn").Pool(2) as pool:
        rows = dict(pool.imap(run, names))
    print("| scenario | x (m) | y (m) | z (m) | roll (°) | pitch (°) | yaw (°) | hold std (N) "
          "| failsafes |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        s = rows[name]
        d = s["dof"]
        cells = [f"{d[n]['rms_error']:.3f} / {d[n]['max_abs_error']:.3f}" for n in "xyz"]
        cells += [f"{math.degrees(d[n]['rms_error']):.3f} / "
                  f"{math.degrees(d[n]['max_abs_error']):.2f}"
                  for n in ("roll", "pitch", "yaw")]  # fmt: skip
        std = s["commands"]["hold_command_std_N"]
        cells.append(f"{max(std):.2f}" if std else "(no hold)")
        cells.append(failsafes(s))
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
