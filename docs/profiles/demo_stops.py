"""The busy demo with a stall probe pinned to each CPU above the loop, and, for each gap in
its run record, the probes' stops that overlap it.

    python docs/profiles/demo_stops.py OUT [BIN] [SECONDS]

Runs ``busy -- BIN/rov-hil demo --duration SECONDS --no-plots --out OUT`` (BIN: the
folder of an installed wheel's scripts, default the one on PATH; SECONDS 60) beside two
bench stall probes (:data:`hil_sim.bench._STALL_PROBE`, SCHED_FIFO 30, one pinned to each
CPU: above the demo's loop at 20). Then prints summary.json's missed deadlines and, for
each gap over 1.5 periods between two cycles' starts in ``OUT/run.csv``, the lateness
either side (a skipped deadline after an on-time cycle is an overrun) and each probe
stop that overlaps the gap: (CPU, its start in ms after the cycle's, its length in ms).
Used in docs/benchmarks.md (2026-12-25). The probes add work at 1 kHz on each CPU above
the loop, so the run is not the plain demo's.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from hil_sim.bench import _STALL_PROBE

BUSY = "/work/shared/tools/busy"


def main(out: str, bin_dir: str | None, seconds: str) -> None:
    rov_hil = str(Path(bin_dir) / "rov-hil") if bin_dir else (shutil.which("rov-hil") or "rov-hil")
    probes = [subprocess.Popen([sys.executable, "-c", _STALL_PROBE],
                               env={**os.environ, "PRIO": "30", "CPU": str(cpu)},
                               stdout=subprocess.PIPE, text=True) for cpu in (0, 1)]
    try:
        with open(out + ".log", "w") as log:
            subprocess.run([BUSY, "--", rov_hil, "demo", "--duration", seconds, "--no-plots",
                            "--out", out], stdout=subprocess.DEVNULL, stderr=log, check=False)
    finally:
        for p in probes:
            p.send_signal(signal.SIGUSR1)
    reps = [json.loads(p.communicate(timeout=30)[0]) for p in probes]
    stops = [(int(c), a, b) for r in reps for c, spans in r["stops"].items() for a, b in spans]
    summary = json.load(open(Path(out) / "summary.json"))
    rows = [ln for ln in open(Path(out) / "run.csv") if not ln.startswith("#")]
    hdr = rows[0].strip().split(",")
    t, lat = np.genfromtxt(rows[1:], delimiter=",",
                           usecols=(hdr.index("t"), hdr.index("lateness_us"))).T
    period = 1.0 / float(summary["rate_hz"])
    print(f"{out}: missed {summary['loop_missed_cycles']}, failsafes "
          f"{len(summary['failsafe_events'])}, first cycle {lat[0]:.0f} µs late; probes: "
          f"SCHED_FIFO {[r['fifo'] for r in reps]}, longest gap "
          f"{[round(r['worst_ms'], 1) for r in reps]} ms, gaps > 2 ms {[r['gaps_2ms'] for r in reps]}")
    gaps = np.diff(t)
    for i in np.flatnonzero(gaps > 1.5 * period):
        a, b = t[i], t[i + 1]
        over = [(c, round((s - a) * 1e3, 2), round((e - s) * 1e3, 2))
                for c, s, e in stops if s < b and e > a]
        print(f"  at {a - t[0]:7.3f} s: {gaps[i] * 1e3:5.1f} ms to the next cycle, lateness "
              f"{lat[i]:.0f} -> {lat[i + 1]:.0f} µs; stops (CPU, start ms, length ms): {over}")


if __name__ == "__main__":
    if not 2 <= len(sys.argv) <= 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None,
         sys.argv[3] if len(sys.argv) > 3 else "60")
