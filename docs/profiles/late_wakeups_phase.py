"""The phase of a demo's late wake-ups on a 100-ms grid of the loop's clock.

    python docs/profiles/late_wakeups_phase.py RUN/run.csv [RUN2/run.csv ...]

For each run record (``rov-hil demo`` writes ``run.csv``; the two-process demo
``service/<time>/run.csv``): the cycles that woke more than 1 ms late, the start of each
modulo 100 ms (ms), and a straight line's slope through those phases (µs per second).
Used in docs/benchmarks.md (2026-12-24): a phase that holds across runs and processes is
the machine's, not a thread's of the service (a thread starts at a new phase each run).
"""

from __future__ import annotations

import sys

import numpy as np


def main(paths: list[str]) -> None:
    for path in paths:
        with open(path) as f:
            rows = [ln for ln in f if not ln.startswith("#")]
        hdr = rows[0].strip().split(",")
        cols = (hdr.index("t"), hdr.index("lateness_us"), hdr.index("armed"))
        t, lat, _armed = np.genfromtxt(rows[1:], delimiter=",", usecols=cols).T
        k = np.flatnonzero(lat > 1000.0)
        if len(k) < 2:
            print(f"{path}: {len(k)} late cycle(s)")
            continue
        wake = t[k]
        phase_ms = (wake % 0.1) * 1e3
        slope = np.polyfit(wake - wake[0], phase_ms, 1)[0] * 1e3 if len(k) > 2 else np.nan
        print(f"{path}: {len(k)} late cycles; phase mod 100 ms (ms): "
              f"{np.round(phase_ms, 2).tolist()}; drift {slope:.1f} µs/s")


if __name__ == "__main__":
    main(sys.argv[1:])
