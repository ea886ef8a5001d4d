"""Each deadline the loaded real-time run skipped, with its cycle's figures and whether the
stall probes say the machine took it.

    python docs/profiles/loaded_misses.py

The bench's ``realtime_loaded`` group by hand (two CPU burners, one stall probe pinned to
each CPU above the loop, the 200 Hz loop for 60 s), keeping what the bench boils down to
``loop_missed_in_stops_200hz_loaded``: for each skipped deadline, the CPU the loop slept
on, how late it woke and on which CPU, when and where the cycle ended, and the probes'
stops within 20 ms of it (ms from the cycle's deadline). Used in docs/benchmarks.md
(2026-12-24) to find why a rule left misses to the loop.
"""

from __future__ import annotations

import subprocess
import sys
import time

from hil_sim import bench


def main() -> None:
    burners = [subprocess.Popen([sys.executable, "-c", bench._BURNER]) for _ in range(2)]
    try:
        time.sleep(0.5)
        res, stall, _steal = bench._probed(lambda: bench.realtime_loop((200,), 60.0),
                                           pinned=True)  # fmt: skip
    finally:
        for p in burners:
            p.kill()
    at = res["missed_at_200hz"]
    stops = {int(k): v for k, v in stall["stops"].items()}
    print(f"missed {res['loop_missed_cycles_200hz']:.0f}, listed {len(at)}, probes trusted "
          f"{stall.get('trusted')}, the machine's {bench.missed_in_stops(at, stops)}")
    for miss in at:
        skipped, d, start, end, woke_on, ended_on, slept_on = miss
        print(f"skipped {skipped:.4f}: slept on CPU {slept_on}, woke +{(start - d) * 1e3:.2f} ms "
              f"on CPU {woke_on}, ended +{(end - d) * 1e3:.2f} ms on CPU {ended_on}; the "
              f"machine's: {bench.missed_in_stops([miss], stops)}")
        for cpu, spans in sorted(stops.items()):
            near = [(round((a - d) * 1e3, 2), round((b - d) * 1e3, 2)) for a, b in spans
                    if b > d - 0.02 and a < end + 0.02]  # fmt: skip
            print(f"    CPU {cpu}'s probe, stops near it (ms): {near}")


if __name__ == "__main__":
    main()
