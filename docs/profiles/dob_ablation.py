"""docs/tuning.md's rows for RAFSMC's disturbance feed-forward (``disturbance_feedforward_hz``).

Each variant is the vehicle default with that one key changed, flown in the lockstep HIL on
``default`` (120 s: RMS of truth − reference) and on ``buoyancy_step`` (largest
per-thruster commanded-force std at hold, the depth's standing offset 20–40 s after the
step, the share of the step f̂_z takes up), as the rest of the table.

    python docs/profiles/dob_ablation.py            # about 2 minutes on 2 cores
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import tempfile
from pathlib import Path
from typing import Any

VARIANTS: dict[str, tuple[float, ...]] = {
    "vehicle default (z and angles at 1 Hz)": (0.0, 0.0, 1.0, 1.0, 1.0, 1.0),
    "no disturbance feed-forward": (0.0,) * 6,
    "feed-forward in x, y too (1 Hz)": (1.0,) * 6,
    "z and angles at 3 Hz": (0.0, 0.0, 3.0, 3.0, 3.0, 3.0),
}
SCENARIOS = ("default", "buoyancy_step")


def run(job: tuple[str, str]) -> tuple[str, str, dict[str, Any]]:
    from controller.config import load_system_config
    from hil_sim.demo import HilRun
    from hil_sim.scenario import load_scenario

    variant, scenario = job
    base = load_system_config()
    assert base.controller.rafsmc is not None
    rafsmc = dataclasses.replace(base.controller.rafsmc,
                                 disturbance_feedforward_hz=VARIANTS[variant])  # fmt: skip
    system = dataclasses.replace(base, controller=dataclasses.replace(base.controller,
                                                                      rafsmc=rafsmc))  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        s = HilRun(load_scenario(scenario), Path(d), lockstep=True, system=system,
                   progress=False, can_log=False, mavlink=False).run()  # fmt: skip
    return variant, scenario, s


def main() -> None:
    jobs = [(v, s) for v in VARIANTS for s in SCENARIOS]
    with mp.get_context("spawn").Pool(2) as pool:
        res = {(v, s): out for v, s, out in pool.imap(run, jobs)}
    print("| variant | x (cm) | y (cm) | z (cm) | roll (°) | pitch (°) | yaw (°) "
          "| hold std (N) | z offset (cm) | f̂_z / truth |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for v in VARIANTS:
        d = res[(v, "default")]["dof"]
        b = res[(v, "buoyancy_step")]
        step = b["steps"][0]
        cells = [f"{d[n]['rms_error'] * 100:.2f}" for n in ("x", "y", "z")]
        cells += [f"{math.degrees(d[n]['rms_error']):.3f}" for n in ("roll", "pitch", "yaw")]
        cells.append(f"{max(b['commands']['hold_command_std_N']):.2f}")
        cells.append(f"{step['standing_offset']['z'] * 100:+.2f}")
        cells.append(f"{step['fhat_explained']['z']:.2f}")
        print(f"| {v} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
