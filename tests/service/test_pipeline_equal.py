"""ControlPipeline.compute, one compiled call, against the pipeline of Python calls it
replaced (``tests/reference/pipeline.py``): every mode, the pilot, the failsafes'
overrides, the command filter, a lost thruster, NaN and a singular attitude.

Jᵀτ̄ and B f were numpy dot products (BLAS) and are loops now, the filter's gain was
numpy's exp and is libm's: those differ in the last bits, so the speeds and wrenches are
compared to 1e-12 (relative) and everything the laws compute bit for bit.

The prioritised allocation is not continuous everywhere: a thruster that a higher level
left exactly at its limit, and a level direction on it of rounding size (1e-15 N), stop
or pass the whole level depending on that last bit. So the forces and speeds are checked
against the previous allocator fed with this pipeline's own τ (the allocation stage equal
on equal input), and end to end on all but a few such steps.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.config import ControllerKind, load_system_config
from controller.service.pipeline import ControlPipeline, CycleStatus
from controller.supervision.modes import VehicleMode
from tests.reference.pipeline import ControlPipeline as RefPipeline

MODES = list(VehicleMode)


@pytest.mark.parametrize("kind", [k.value for k in ControllerKind])
@pytest.mark.parametrize("filter_hz", [0.0, 2.0])
def test_compiled_pipeline_equals_the_previous_one(kind: str, filter_hz: float) -> None:
    base = load_system_config()
    ctrl = dataclasses.replace(base.controller, kind=ControllerKind(kind),
                               command_filter_hz=(filter_hz, 0.0, filter_hz, 0.0, 0.0, 1.0))
    cfg = dataclasses.replace(base, controller=ctrl)
    new, ref = ControlPipeline(cfg), RefPipeline(cfg)
    rng = np.random.default_rng(11)
    eta = np.zeros(6)
    rate = np.zeros(6)
    seen: set[CycleStatus] = set()
    knife_edge = 0
    mode = VehicleMode.TRACK
    for k in range(3000):
        if k % 150 == 0:
            mode = MODES[rng.integers(len(MODES))] if k else VehicleMode.TRACK
        if k % 700 == 350:
            avail = np.ones(8, dtype=bool)
            avail[rng.integers(8)] = False
            new.set_available(avail)
            ref.set_available(avail)
        if k == 1200:
            new.reset()
            ref.reset()
        rate = 0.98 * rate + 0.02 * rng.normal(scale=[0.3, 0.3, 0.3, 0.05, 0.05, 0.3])
        eta = eta + 0.005 * rate
        e = eta.copy()
        if k % 311 == 17:
            e[4] = np.pi / 2  # singular
        if k % 257 == 21:
            e[0] = np.nan
        eta_d = eta + rng.normal(scale=0.05, size=6)
        valid = rng.random(6) > 0.05
        neutral = ~valid
        pilot = rng.uniform(-1.3, 1.3, size=6)
        if k % 263 == 40:
            pilot[k % 6] = np.nan
        args = (0.005 * k, 0.0 if k % 89 == 0 else 0.005, mode, e, rate, valid, eta_d,
                rng.normal(scale=0.05, size=6), rng.normal(scale=0.01, size=6), pilot,
                bool(k % 3), neutral, k % 401 == 400, k % 500 > 430)  # fmt: skip
        s_new = new.compute(*args, np.zeros(6))  # no d̂: the previous pipeline had none
        s_ref = ref.compute(*args)
        assert s_new.value == s_ref.value, f"step {k}"
        seen.add(s_new)
        np.testing.assert_array_equal(new.closed, ref.closed)
        np.testing.assert_array_equal(new.law.tau, ref.law.tau)
        for a, b in ((new.tau_bar, ref.tau_bar), (new.tau_body, ref.tau_body)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
        if s_new is CycleStatus.OK:
            ref.alloc.allocate(new.tau_body.copy())
            np.testing.assert_array_equal(new.alloc.forces, ref.alloc.forces, f"step {k}")
            np.testing.assert_array_equal(new.speeds, ref.alloc.forces_to_speeds(), f"step {k}")
            np.testing.assert_allclose(new.wrench, ref.alloc.achieved, rtol=1e-12, atol=1e-12)
            ref.alloc.allocate(ref.tau_body)
        if not np.allclose(new.speeds, ref.speeds, rtol=1e-12, atol=1e-12):
            knife_edge += 1
    assert seen == set(CycleStatus)
    assert knife_edge <= 10, f"{knife_edge} of 3000 cycles differ end to end"
