"""The same small piece of Python + numpy work, back to back and paced at 200 Hz.

    python docs/profiles/paced_work.py

Prints the work's p50/p99 (µs) three ways: back to back; once every 5 ms, sleeping in
between (as the real-time loop does); once every 5 ms, spinning in between (the CPU never
idles). Nothing of the project runs: it shows what the machine does to code that runs
once every 5 ms (docs/benchmarks.md, eleventh session).
"""

from __future__ import annotations

import time

import numpy as np

PERIOD_S = 0.005
N = 4000
A = np.random.default_rng(0).random(20000)  # 160 KB: more than L1, less than L2


def work() -> None:
    A.sum()
    [j for j in range(300)]  # interpreter work, as the cycle's Python


def measure(pace: str) -> np.ndarray:
    out = np.empty(N)
    clock = time.perf_counter_ns
    t = time.monotonic()
    for i in range(N):
        if pace != "back to back":
            t += PERIOD_S
            if pace == "sleeping":
                d = t - time.monotonic()
                if d > 0:
                    time.sleep(d)
            while time.monotonic() < t:
                pass
        s = clock()
        work()
        out[i] = (clock() - s) / 1e3
    return out


def main() -> None:
    for _ in range(1000):
        work()
    for pace in ("back to back", "sleeping", "spinning"):
        p50, p99 = np.percentile(measure(pace), [50, 99])
        print(f"{pace:>13}: work p50 {p50:6.1f} µs, p99 {p99:6.1f} µs")


if __name__ == "__main__":
    main()
