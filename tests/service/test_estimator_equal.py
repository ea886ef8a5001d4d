"""The compiled estimator (controller.estimation.kernels) equals the Python one it replaced
(tests/reference/estimator_py.py), sample for sample, on streams with every kind of bad
input: NaN, out of range, out of order, frozen, gaps that make a source stale, heading
wraps, depth jumps, singular pitch, commands with NaN."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest

from controller.config import EstimatorConfig
from controller.estimation import NominalModel, StateEstimator
from tests.reference import estimator_py as ref

_MODEL = NominalModel([60.0, 70.0, 80.0, 4.0, 6.0, 5.0], [20.0, 30.0, 40.0, 3.0, 4.0, 2.0],
                      [40.0, 50.0, 60.0, 2.0, 2.0, 1.0], 0.12)  # fmt: skip


def _pair(rates: bool, model: bool) -> tuple[StateEstimator, ref.StateEstimator]:
    cfg = EstimatorConfig(frozen_after_s=0.05)
    m = _MODEL if model else None
    return StateEstimator(cfg, m), ref.StateEstimator(cfg, m)


def _value(rng: np.random.Generator, good: float, spread: float) -> float:
    u = rng.random()
    if u < 0.02:
        return math.nan
    if u < 0.03:
        return math.inf
    if u < 0.05:
        return good + 1e6  # out of range
    return good + spread * rng.standard_normal()


def _run(seed: int, rates: bool, model: bool, steps: int = 3000) -> int:
    """Feed both the same random streams; compare after every call. Returns the number of
    samples the two accepted (so a test can see the streams were not all rejected)."""
    rng = np.random.default_rng(seed)
    new, old = _pair(rates, model)
    t = 0.0
    accepted = 0
    frozen_p, frozen_until = 0.0, -1
    tau = np.zeros(6)
    for k in range(steps):
        t += 0.005 if rng.random() > 0.01 else rng.uniform(0.1, 0.6)  # gaps: stale sources
        ts = t - (rng.uniform(0.0, 0.05) if rng.random() < 0.1 else 0.0)  # some late stamps
        if rng.random() < 0.005:
            ts = t - 1.0  # out of order
        z = 2.0 + math.sin(0.01 * k) + (5.0 if rng.random() < 0.003 else 0.0)  # depth jumps
        p = 101325.0 + 1025.0 * 9.80665 * z
        if frozen_until < k and rng.random() < 0.005:  # a stuck sensor for 150 steps
            frozen_p, frozen_until = p, k + 150
        if frozen_until >= k:
            p = frozen_p
        kind = int(rng.integers(0, 7))
        if kind == 0:
            args = (ts, p if frozen_until >= k else _value(rng, p, 20.0), 12.0)
            a, b = new.on_pressure(*args), old.on_pressure(*args)
        elif kind == 1:
            pitch = 1.5707 if rng.random() < 0.002 else 0.1 * math.sin(0.003 * k)
            args2 = (ts, _value(rng, 0.05 * math.cos(0.002 * k), 0.003), pitch)
            a, b = new.on_attitude(*args2), old.on_attitude(*args2)
        elif kind == 2:
            h = math.remainder(3.1 + 0.004 * k + 0.01 * rng.standard_normal(), 2 * math.pi)
            if rng.random() < 0.01:
                h = 4.0  # outside (−π, π]
            a, b = new.on_heading(ts, h), old.on_heading(ts, h)
        elif kind == 3:
            args3 = (ts, _value(rng, 0.1, 0.05), _value(rng, -0.1, 0.05),
                     _value(rng, -9.8, 0.05))  # fmt: skip
            a, b = new.on_accel(*args3), old.on_accel(*args3)
        elif kind == 4 and rates:
            args3 = (ts, _value(rng, 0.0, 0.01), _value(rng, 0.0, 0.01), _value(rng, 0.2, 0.01))
            a, b = new.on_angular_rate(*args3), old.on_angular_rate(*args3)
        elif kind == 5:
            args2 = (ts, _value(rng, 0.01 * k, 0.05), _value(rng, -0.02 * k, 0.05))
            a, b = new.on_position(*args2), old.on_position(*args2)
        else:
            tau[:] = rng.normal(0.0, 20.0, 6)
            if rng.random() < 0.05:
                tau[int(rng.integers(0, 6))] = math.nan
            a, b = new.on_command(t, tau), old.on_command(t, tau)
        assert a == b, (k, kind)
        accepted += int(a)
        if rng.random() < 0.5 or k == steps - 1:
            if rng.random() < 0.01:
                for e in (new, old):
                    with contextlib.suppress(ValueError):
                        e.capture_surface_pressure(t, 0.5)
            o1, o2 = new.estimate(t), old.estimate(t)
            np.testing.assert_array_equal(o1.eta, o2.eta, err_msg=f"step {k}")
            np.testing.assert_array_equal(o1.eta_dot, o2.eta_dot, err_msg=f"step {k}")
            np.testing.assert_array_equal(o1.valid, o2.valid)
            assert o1.status == o2.status
            assert (o1.accel_fused, o1.rates_from_board) == (o2.accel_fused, o2.rates_from_board)
            np.testing.assert_array_equal(o1.counters, o2.counters)
            np.testing.assert_array_equal(o1.raw, o2.raw)
            np.testing.assert_array_equal(o1.accel_ned, o2.accel_ned)
            assert o1.surface_pressure_Pa == o2.surface_pressure_Pa
            assert new.depth_resets == old.depth_resets
            assert new.commands == old.commands
            assert new.invalid_reason(t) == old.invalid_reason(t)
    c = new.output.counters
    assert c[:, 5].sum() > 0 and c[:, 4].sum() > 0 and c[:, 2].sum() > 0  # frozen, order, range
    assert new.depth_resets > 0
    return accepted


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("rates", "model"), [(True, True), (False, True), (True, False)])
def test_compiled_estimator_equals_the_python_one(seed: int, rates: bool, model: bool) -> None:
    assert _run(seed, rates, model) > 1000
