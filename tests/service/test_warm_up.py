"""ControlService.warm_up compiles every numba kernel of the cycle before the loop runs.

A kernel compiled (or loaded from numba's cache) inside the loop holds the GIL for 0.1-1 s
on a cold cache: loop stalls and stale sensors on the first run after an install. The
check runs in a fresh interpreter: in the full suite's process other tests have compiled
the kernels already, and it passed there with the emulated drivers' gate kernels compiled
lazily, at their first frame (it failed when run alone; 2026-12-25).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from numba.core import dispatcher

from hil_sim.harness import Harness


def test_no_controller_kernel_is_compiled_in_the_cycles_after_warm_up() -> None:
    r = subprocess.run([sys.executable, __file__], capture_output=True, text=True, timeout=900,
                       cwd=Path(__file__).resolve().parents[2])  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "no kernel compiled in the cycles" in r.stdout


def _check() -> None:
    h = Harness()
    try:
        h.truth.depth_m = 2.0
        h.service.warm_up()
        seen: list[str] = []
        orig = dispatcher.Dispatcher.compile

        def compile(self: dispatcher.Dispatcher, sig: object) -> object:
            f = self.py_func
            seen.append(f"{f.__module__}.{f.__qualname__}")
            return orig(self, sig)

        dispatcher.Dispatcher.compile = compile  # type: ignore[method-assign]
        try:
            h.settle(1.0)
            h.arm("track")
            h.settle(2.0)
            h.service.request_disarm()
            h.settle(0.5)
            h.arm("depth_hold")
            h.settle(1.0)
        finally:
            dispatcher.Dispatcher.compile = orig  # type: ignore[method-assign]
        ours = [n for n in seen if n.startswith(("controller.", "firmware_iface."))]
        assert not ours, f"compiled inside the cycle, after warm_up: {ours}"
        assert h.service.modes.armed
    finally:
        h.close()
    print("no kernel compiled in the cycles after warm_up")


if __name__ == "__main__":
    _check()
