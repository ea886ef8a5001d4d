"""Does this machine stop? A process that only sleeps 1 ms at a time, and the hypervisor's
steal time (docs/benchmarks.md, "The loaded stalls").

    chrt -f 40 python docs/profiles/stall_probe.py SECONDS

Run it alone, then beside two CPU burners, for example
``for i in 1 2; do timeout 62 sh -c 'while :; do :; done' & done``. It prints the longest
wake-up gap, the gaps over 20 ms and the steal time (jiffies of /proc/stat) over the run.
"""

from __future__ import annotations

import sys
import time


def steal() -> int:
    with open("/proc/stat") as f:
        return int(f.readline().split()[8])


def main() -> None:
    dur = float(sys.argv[1]) if len(sys.argv) > 1 else 15.0
    t_end = time.monotonic() + dur
    s0 = steal()
    gaps: list[float] = []
    last = time.monotonic()
    worst = 0.0
    while last < t_end:
        time.sleep(0.001)
        now = time.monotonic()
        g = now - last
        last = now
        if g > 0.02:
            gaps.append(round(g * 1000, 1))
        worst = max(worst, g)
    print(f"worst gap {worst * 1000:.1f} ms, gaps > 20 ms: {len(gaps)} {gaps[:12]}, "
          f"steal {steal() - s0:+d} jiffies")  # fmt: skip


if __name__ == "__main__":
    main()
