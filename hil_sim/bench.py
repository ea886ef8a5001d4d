"""``rov-bench``: the project's performance figures, as a table or one JSON object.

    rov-bench [--json] [--quick]

Each timing is the median of many single repetitions (time.perf_counter_ns) after a
warm-up that also pays for numba's JIT compilation; the repetition counts are printed
with the table and stored in the JSON under ``"repetitions"``. ``--quick`` cuts the
counts for a smoke test (a few seconds); the figures then are rough.
Figures are measurements of this machine, never asserted by tests.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from controller.allocation import ThrustAllocator
from controller.config import load_system_config
from controller.kinematics import jacobian_transpose_into
from controller.laws import make_control_law


def controller_step_us_median(n: int = 20000, warmup: int = 2000) -> float:
    """Median µs of one control step: RAFSMC on 6 DOF, τ = Jᵀτ̄, allocation, force→speed."""
    c = load_system_config()
    law = make_control_law(c.controller, c.vehicle)
    alloc = ThrustAllocator.from_config(c.vehicle, c.allocation)
    rng = np.random.default_rng(7)
    etas = rng.normal(scale=[1.0, 1.0, 1.0, 0.1, 0.1, 1.0], size=(256, 6))
    rates = rng.normal(scale=0.1, size=(256, 6))
    eta_d = np.array([0.5, -0.3, 2.0, 0.0, 0.0, 0.7])
    zero = np.zeros(6)
    active = np.ones(6, dtype=bool)
    JT = np.zeros((6, 6))
    tau_body = np.zeros(6)
    dt = 0.0025

    def one(i: int) -> None:
        eta = etas[i & 255]
        tau_bar = law.step(i * dt, dt, eta, rates[i & 255], eta_d, zero, zero, active)
        jacobian_transpose_into(eta, JT)
        np.dot(JT, tau_bar, out=tau_body)
        alloc.allocate(tau_body)
        alloc.forces_to_speeds()

    return _median_us(one, n, warmup)


def _median_us(fn: Callable[[int], None], n: int, warmup: int) -> float:
    for i in range(warmup):
        fn(i)
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        samples[i] = clock() - t0
    return float(np.median(samples) / 1e3)


def _plant(n: int) -> float:
    from hil_sim.plant import plant_step_us_median

    return plant_step_us_median(n)


def _serial(seconds: float) -> float:
    from firmware_iface.bench import serial_decode_mbps

    return serial_decode_mbps(seconds)


#: (key, what, unit, target text, function of quick flag)
FIGURES: list[tuple[str, str, str, str, Callable[[bool], float], Callable[[bool], str]]] = [
    ("plant_step_us_median", "one RK4 step of the 6-DOF plant", "µs", "≤ 15",
     lambda q: _plant(2000 if q else 50000), lambda q: f"{2000 if q else 50000} steps"),
    ("controller_step_us_median", "RAFSMC 6 DOF + Jᵀ + allocation + force→speed", "µs",
     "≤ 100 (aim 50)", lambda q: controller_step_us_median(2000 if q else 50000, 500 if q else
                                                           5000),
     lambda q: f"{2000 if q else 50000} steps"),
    ("serial_decode_MBps", "sans-I/O serial decoder throughput", "MB/s", "≥ 10",
     lambda q: _serial(0.2 if q else 2.0), lambda q: f"{0.2 if q else 2.0} s of frames"),
]  # fmt: skip


def run(quick: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    reps: dict[str, str] = {}
    for key, _what, _unit, _target, fn, rep in FIGURES:
        try:
            out[key] = round(float(fn(quick)), 3)
        except ImportError as exc:  # a component not built yet
            out[key] = math.nan
            reps[key] = f"unavailable: {exc}"
            continue
        reps[key] = rep(quick)
    out["repetitions"] = reps
    out["machine"] = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": _cpu_count(),
        "numpy": np.__version__,
    }
    out["quick"] = quick
    return out


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 0


def format_table(res: dict[str, Any]) -> str:
    lines = [f"{'figure':<28} {'value':>10} {'unit':<5} {'target':<15} what (repetitions)"]
    lines.append("-" * 100)
    for key, what, unit, target, _fn, _rep in FIGURES:
        v = res.get(key, math.nan)
        lines.append(
            f"{key:<28} {v:>10.3f} {unit:<5} {target:<15} {what} ({res['repetitions'][key]})"
        )
    m = res["machine"]
    lines.append(f"\nmachine: {m['platform']}, {m['cpu_count']} CPUs, Python {m['python']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rov-bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--quick", action="store_true", help="few repetitions (smoke test)")
    args = parser.parse_args(argv)
    res = run(args.quick)
    if args.json:
        print(json.dumps(res, allow_nan=True))
    else:
        print(format_table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
