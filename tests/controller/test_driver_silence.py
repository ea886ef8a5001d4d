"""DriverMonitor's silence, with its per-cycle fast path, is exactly its definition: a driver
is silent when no counted status came for longer than the timeout (t − last_seen > timeout),
on every cycle, including a status exactly one timeout old on an accumulated cycle clock."""

from __future__ import annotations

import random

import numpy as np
import pytest

from controller.supervision.drivers import DriverMonitor
from firmware_iface.thruster_protocol import DriverFault, DriverState, DriverStatus


def _status(node: int, counter: int) -> DriverStatus:
    return DriverStatus(node, 0.0, 0.0, 24.0, 25.0, DriverFault.NONE, DriverState.DISARMED,
                        counter % 16)  # fmt: skip


def test_silence_is_its_definition_every_cycle() -> None:
    nodes = tuple(range(1, 9))
    timeout = 0.1
    checked = silent_seen = 0
    for seed in range(20):
        rng = random.Random(seed)
        mon = DriverMonitor(nodes, timeout)
        counters = dict.fromkeys(nodes, 0)
        t, dt = 0.0, 0.002  # 500 Hz, the clock accumulated as the HIL harness does
        mon.start(t)
        for _ in range(3000):
            t += dt
            for n in nodes:
                # each driver sends with gaps, some of them beyond the timeout
                if rng.random() < (0.02 if n % 3 else 0.1):
                    counters[n] += 1
                    mon.on_status(t, _status(n, counters[n]))
            mon.update(t, False)
            for i, _n in enumerate(nodes):
                assert bool(mon.silent[i]) == (t - mon.last_seen[i] > timeout), (seed, t, i)
                checked += 1
                silent_seen += bool(mon.silent[i])
    assert silent_seen > 1000  # the stream really had silences
    assert checked == 20 * 3000 * 8


def test_the_speed_model_is_numpys_first_order_step() -> None:
    """after_send's compiled model (_speed_model_nb) takes the numpy steps it replaced, to the
    bit: the command ← what went out, then model += (command − model)·(1 − e^(−dt/τ)); a
    frame that did not go out keeps the last command."""
    nodes = tuple(range(1, 9))
    tau = (0.05, 0.04, 0.06, 0.05, 0.08, 0.05, 0.03, 0.05)
    mon = DriverMonitor(nodes, 0.1, time_constants_s=tau)
    rng = np.random.default_rng(3)
    cmd, model = np.zeros(8), np.zeros(8)
    t = 0.0
    for k in range(400):
        dt = (0.005, 0.0049, 0.0, 0.011)[k % 4]
        t += dt
        sent_rps = rng.uniform(-80.0, 80.0, 8)
        arm = rng.random(8) < 0.8
        sent_rps *= arm
        ok = k % 7 != 3
        mon.after_send(t, dt, sent_rps, arm, ok)
        if ok:
            cmd[:] = sent_rps
        if dt > 0.0:
            alpha = 1.0 - np.exp(-dt / np.array(tau))
            tmp = cmd - model
            tmp *= alpha
            model += tmp
        assert mon.model_rps.tobytes() == model.tobytes(), k
    assert np.abs(model).max() > 10.0  # the model did follow the commands


def test_the_speed_model_refuses_speeds_for_another_number_of_drivers() -> None:
    mon = DriverMonitor(tuple(range(1, 9)), 0.1)
    with pytest.raises(ValueError, match="3 speeds for 8 drivers"):
        mon.after_send(0.0, 0.005, np.ones(3), np.ones(8, dtype=bool), True)
    assert not mon.model_rps.any()
