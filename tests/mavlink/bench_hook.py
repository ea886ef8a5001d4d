"""What the bridge costs the loop, and the telemetry rates a GCS sees.

    python -m tests.mavlink.bench_hook [SECONDS]

1. the cycle hook alone: the copy path (every call copies) and the skip path;
2. a real service (Harness: pty board, virtual CAN) stepped in real time at 200 Hz for
   SECONDS with a pymavlink GCS on loopback UDP, default rates: the hook's mean and max
   cost in situ, the service's cycle time with and without the bridge, and each message's
   rate measured at the GCS.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
from collections import Counter
from typing import Any

import numpy as np

from controller.config.gcs import MavlinkConfig
from controller.gcs.bridge import HOOK_WINDOW, MavlinkBridge
from controller.service.pipeline import CycleStatus
from hil_sim.harness import Harness
from tests.mavlink.gcs import GcsClient, Pacer


def isolated(n: int = 50_000) -> None:
    h = Harness()
    h.settle(0.5)
    b = MavlinkBridge(h.service, MavlinkConfig(enabled=True, separate_process=False))
    b.start()
    port = b.port
    assert port is not None
    hook = port.on_cycle
    for path, period in (("copy", 0.0), ("skip", 1e12)):
        port.copy_period_s = period
        for i in range(2000):
            hook(1e6 + i)
        t0 = time.perf_counter_ns()
        for i in range(n):
            hook(2e6 + i)
        print(f"hook alone, {path} path: {(time.perf_counter_ns() - t0) / n / 1e3:.2f} µs/call")
    b.close()
    h.close()


def timed_cycles(h: Harness) -> list[float]:
    cost: list[float] = []
    cycle = h.service.cycle

    def wrapped(lateness_us: float = 0.0) -> CycleStatus:
        t0 = time.perf_counter_ns()
        r = cycle(lateness_us)
        cost.append((time.perf_counter_ns() - t0) / 1e3)
        return r

    h.service.cycle = wrapped  # type: ignore[method-assign]
    return cost


def gcs_process(port_q: Any, result_q: Any, seconds: float) -> None:
    """A GCS in its own process (as on the real system): counts what it receives."""
    gcs = GcsClient()
    port_q.put(gcs.port)
    time.sleep(seconds)
    counts = Counter(m.get_type() for _, m in gcs.received)
    names = Counter(m.name for _, m in gcs.received if m.get_type() == "NAMED_VALUE_FLOAT")
    t = [t for t, _ in gcs.received]
    span = (max(t) - min(t)) if t else 1.0
    result_q.put(({k: v / span for k, v in counts.items()}, len(names)))
    gcs.close()


def in_situ(seconds: float) -> None:
    ctx = mp.get_context("spawn")
    for with_bridge in (False, True):
        h = Harness()
        h.truth.depth_m = 2.0
        h.settle(1.0)
        port_q, result_q = ctx.Queue(), ctx.Queue()
        proc = ctx.Process(target=gcs_process, args=(port_q, result_q, seconds + 3.0))
        proc.start()
        port = port_q.get(timeout=30)
        bridge = MavlinkBridge(
            h.service, MavlinkConfig(enabled=True, address=f"udpout:127.0.0.1:{port}")
        )
        if with_bridge:
            bridge.start()
        h.arm("manual")
        pacer = Pacer(h)
        pacer.run(1.0)  # warm-up
        cost = timed_cycles(h)
        pacer.run(seconds)
        c = np.array(cost)
        label = "with the bridge" if with_bridge else "without bridge "
        print(
            f"service.cycle {label}: p50 {np.percentile(c, 50):.0f} µs, "
            f"p99 {np.percentile(c, 99):.0f} µs, max {c.max():.0f} µs ({len(c)} cycles)"
        )
        if with_bridge:
            st = bridge.hook_stats
            print(
                f"hook in situ: mean {st.mean_us:.2f} µs, p50 {st.p50_us:.2f} µs, p99 "
                f"{st.p99_us:.2f} µs (last {HOOK_WINDOW}), max {st.max_us:.1f} µs over "
                f"{st.calls} cycles, {st.copies} copies, {st.skipped} skipped"
            )
            pacer.run(2.5)
        rates, n_names = result_q.get(timeout=30)
        proc.join(timeout=10)
        if with_bridge:
            print("rates at the GCS (its wall clock):")
            for typ, hz in sorted(rates.items()):
                per = f" ({hz / n_names:.2f} Hz per name)" if typ == "NAMED_VALUE_FLOAT" else ""
                print(f"  {typ:<26} {hz:6.2f} Hz{per}")
        bridge.close()
        h.close()


if __name__ == "__main__":
    isolated()
    in_situ(float(sys.argv[1]) if len(sys.argv) > 1 else 10.0)
