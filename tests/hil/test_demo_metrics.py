"""hil_sim.demo_metrics.hold_mask on a synthetic trace: what counts as a hold."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from hil_sim.demo_metrics import HOLD_AFTER_STILL_S, HOLD_MIN_SEGMENT_S, hold_mask

DT = 0.005  # s, the service's 200 Hz


class _Trace:
    def __init__(self, t: np.ndarray, moving_until: float, moving_from: float) -> None:
        self.times = t
        still = (t < moving_until) | (t >= moving_from)
        self._v = {
            "eta_d_dot": np.where(still[:, None], 0.0, 0.1) * np.ones((t.size, 6)),
            "eta_d_ddot": np.zeros((t.size, 6)),
            "armed": np.ones((t.size, 1)),
        }

    def view(self, key: str) -> np.ndarray:
        return self._v[key]


def _run(duration_s: float, moving_until: float, moving_from: float) -> SimpleNamespace:
    t = np.arange(0.0, duration_s, DT)
    sc = SimpleNamespace(faults=(), current=SimpleNamespace(step_time_s=math.inf))
    return SimpleNamespace(svc_trace=_Trace(t, moving_until, moving_from), sc=sc)


def test_a_long_stillness_is_a_hold_and_a_few_cycles_at_the_end_are_not() -> None:
    # disarmed for 1 s, still until 10 s, moving 10-20 s, still again from
    # 20 s to the end at 20 s + HOLD_AFTER_STILL_S + 2 cycles: that last stretch is too short
    end = 20.0 + HOLD_AFTER_STILL_S + 2 * DT
    run = _run(end, moving_until=-1.0, moving_from=20.0)
    run.svc_trace._v["eta_d_dot"][:] = 0.0
    t = run.svc_trace.times
    run.svc_trace._v["eta_d_dot"][(t >= 10.0) & (t < 20.0)] = 0.1
    run.svc_trace._v["armed"][t < 1.0] = 0.0  # disarmed counts as moving
    hold = hold_mask(run)
    assert hold[(t >= 1.0 + HOLD_AFTER_STILL_S) & (t < 10.0)].all()
    assert not hold[t < 0.99 + HOLD_AFTER_STILL_S].any()
    assert not hold[t >= 10.0].any(), "a stillness shorter than HOLD_MIN_SEGMENT_S is no hold"


def test_a_stretch_just_over_the_minimum_is_kept() -> None:
    end = HOLD_AFTER_STILL_S + HOLD_MIN_SEGMENT_S + 0.1
    run = _run(end, moving_until=end + 1.0, moving_from=end + 1.0)
    t = run.svc_trace.times
    hold = hold_mask(run)
    assert hold[t >= HOLD_AFTER_STILL_S].all()


def test_failsafe_events_from_a_record_bit_field() -> None:
    from hil_sim.demo_metrics import record_failsafe_events

    t = np.array([10.0, 10.005, 10.010, 10.015, 10.020])
    # depth (bit 1) raised at the 2nd row; loop_stall (bit 11) with it at the 3rd; depth
    # cleared at the 4th, loop_stall at the 5th
    bits = np.array([0, 2, 2 | 1 << 11, 1 << 11, 0], dtype=float)
    ev = record_failsafe_events(t, bits)
    assert [(e["t"], e["failsafe"], e["active"]) for e in ev] == [
        (0.005, "depth", True),
        (0.01, "loop_stall", True),
        (0.015, "depth", False),
        (0.02, "loop_stall", False),
    ]
    assert record_failsafe_events(t, np.zeros(5)) == []
