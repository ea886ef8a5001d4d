"""Where a harness cycle goes: per-call timers around each part of ControlService.cycle().

    python docs/profiles/cycle_parts.py [cycles]

The harness of ``rov-bench --only cycle`` (hil_sim/harness.py: a scripted board on a real
pty, the emulated drivers on the socket pair, the service on a stepped clock at 200 Hz,
armed in TRACK). Each part is wrapped in a ``time.perf_counter_ns`` timer (≈ 0.3 µs a
call added, so the parts' sum exceeds the bare cycle); printed per part: the median of
its calls and its mean per cycle (a part that runs on some cycles only, e.g. the board's
frames at 100 Hz, has a median of the cycles it ran in). Nested parts (``send_payloads``
inside ``_send``) count in both rows. Used in docs/benchmarks.md instead of cProfile,
which inflates every Python call 3-4 times and so misplaces the shares.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hil_sim.harness import Harness


def main(cycles: int = 4000) -> None:
    h = Harness(sniff=False, bus="socketpair")
    try:
        h.settle(1.0)
        h.arm("track")
        svc = h.service
        h.step(400)
        acc: dict[str, list[int]] = {}
        clock = time.perf_counter_ns

        def wrap(obj: Any, name: str, key: str) -> None:
            f: Callable[..., Any] = getattr(obj, name)
            acc[key] = []
            calls = acc[key]

            def timed(*a: Any, **k: Any) -> Any:
                t0 = clock()
                r = f(*a, **k)
                calls.append(clock() - t0)
                return r

            setattr(obj, name, timed)

        for name in ("_poll_board", "_update_drivers", "_evaluate_failsafes", "_update_mode",
                     "_send", "_receive_can", "_record", "_drain_events", "_run_commands"):
            wrap(svc, name, name)
        wrap(svc.board_input, "on_arrays", "  board_input.on_arrays (in _poll_board)")
        wrap(svc.board, "_read", "  serial _read (in _poll_board)")
        wrap(svc.can.encoder, "encode_masked", "  encode_masked (in _send)")
        wrap(svc.can, "_send_pair", "  _send_pair (in _send)")
        wrap(svc.drivers, "after_send", "  drivers.after_send (in _send)")
        wrap(svc.can, "poll", "  can.poll (in _receive_can)")
        wrap(svc.drivers, "on_status", "  drivers.on_status (in _receive_can)")
        wrap(svc.estimator, "estimate", "estimator.estimate")
        wrap(svc.estimator, "on_command", "estimator.on_command")
        wrap(svc.pipeline, "compute", "pipeline.compute")
        wrap(svc.reference, "sample", "reference.sample")
        wrap(svc, "cycle", "CYCLE (with the timers)")
        h.step(cycles)
        assert svc.modes.armed, "the service disarmed during the profile"
    finally:
        h.close()
    n = len(acc["CYCLE (with the timers)"])
    print(f"# {n} harness cycles, socket-pair CAN, armed in TRACK "
          "(python docs/profiles/cycle_parts.py)")
    print(f"{'part':44s} {'calls':>6s} {'median µs':>10s} {'µs/cycle':>9s}")
    for key, ns in acc.items():
        v = np.array(ns, dtype=float) / 1e3
        if v.size:
            print(f"{key:44s} {v.size:6d} {np.median(v):10.1f} {v.sum() / n:9.1f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4000)
