"""campaign_episodes_per_min with one and two workers, and the hypervisor's steal time over
each run (docs/benchmarks.md, "The loaded stalls").

    python docs/profiles/rate_steal.py
"""

from __future__ import annotations

import time

from hil_sim.batch.bench import campaign_episodes_per_min
from hil_sim.bench import steal_ms

if __name__ == "__main__":
    for w in (1, 2, 2, 1):
        s0 = steal_ms()
        t0 = time.time()
        r = campaign_episodes_per_min(6, workers=w)
        print(f"{w} workers: {r['campaign_episodes_per_min']:.0f} /min, "
              f"{r['campaign_episode_wall_s']:.3f} s/episode, steal {steal_ms() - s0:.0f} ms "
              f"over {time.time() - t0:.1f} s", flush=True)  # fmt: skip
