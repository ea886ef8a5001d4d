"""HilSimulator.advance (lockstep's control period of physics steps) against the same number
of HilSimulator.step calls: the closed loop's every recorded value, to the bit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hil_sim.demo import HilRun
from hil_sim.disturbances import CurrentSettings
from hil_sim.scenario import ScenarioConfig, load_scenario
from hil_sim.simulator import HilSimulator


def _sine_current(sc: ScenarioConfig) -> ScenarioConfig:
    """The default manoeuvre in a current with a step at 6 s and a 7-s sine on it."""
    cur = CurrentSettings(velocity_ned_mps=(0.05, -0.02, 0.0), step_time_s=6.0,
                          step_delta_ned_mps=(0.0, 0.1, 0.01),
                          sine_amplitude_ned_mps=(0.04, 0.0, 0.02),
                          sine_period_s=7.0)  # fmt: skip
    return dataclasses.replace(sc, current=cur)


def _run(sc: ScenarioConfig, out: Path, duration_s: float, monkeypatch: pytest.MonkeyPatch,
         per_step: bool) -> tuple[HilRun, int]:  # fmt: skip
    quiet = [0]
    step_quiet = HilSimulator._step_quiet

    def counted(self: HilSimulator, dt: float, k: int, ahead: tuple) -> int:
        taken = step_quiet(self, dt, k, ahead)
        quiet[0] += taken
        return taken

    with monkeypatch.context() as m:
        m.setattr(HilSimulator, "_step_quiet", counted)
        if per_step:
            def advance(self: HilSimulator, dt: float, n_steps: int) -> None:
                for _ in range(n_steps):
                    self.step(dt)

            m.setattr(HilSimulator, "advance", advance)
        run = HilRun(sc, out, lockstep=True, duration_s=duration_s, progress=False,
                     can_log=False)  # fmt: skip
        run.run()
    return run, quiet[0]


@pytest.mark.parametrize(
    ("name", "duration_s"),
    [("default+current", 12.0), ("driver_reboot", 12.0), ("foreign_commander", 10.0),
     ("board_reset", 12.0), ("sensor_loss", 34.0)],
)  # fmt: skip
def test_advance_takes_the_steps_that_step_takes(
    name: str, duration_s: float, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sc = (_sine_current(load_scenario("default")) if name == "default+current"
          else load_scenario(name))  # fmt: skip
    fast, quiet = _run(sc, tmp_path / "advance", duration_s, monkeypatch, per_step=False)
    slow, none = _run(sc, tmp_path / "step", duration_s, monkeypatch, per_step=True)
    assert none == 0
    n_steps = round(duration_s / 0.001)
    # the compiled steps carried much of the run (one step a period reads the bus; the
    # faults' steps are Python ones): a dead fast path would pass the comparison below. The
    # fault-free run: four steps of five, the held ones on the launch frame and the board's
    # samples' periods included (half of them before either was compiled)
    assert quiet > (0.75 if name == "default+current" else 0.3) * n_steps, (quiet, n_steps)
    for trace in ("truth", "svc_trace"):
        a, b = getattr(fast, trace), getattr(slow, trace)
        assert a.n == b.n > 0.9 * duration_s * 200
        np.testing.assert_array_equal(a.times, b.times)
        for key in a.cols:
            np.testing.assert_array_equal(a.view(key), b.view(key), err_msg=f"{trace}.{key}")
    assert fast.sim.t == slow.sim.t
    np.testing.assert_array_equal(fast.sim.x, slow.sim.x)
    np.testing.assert_array_equal(fast.sim.disturbance_accel, slow.sim.disturbance_accel)
    np.testing.assert_array_equal(fast.sim.drivers.speed_rps, slow.sim.drivers.speed_rps)
