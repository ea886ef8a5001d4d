"""Failsafes and modes as data: the tables agree with the config, each failsafe's action is
chosen per failsafe and acts only in the modes that use its input."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from controller.config import (
    DEFAULT_VEHICLE_CONFIG,
    ConfigError,
    FailsafeAction,
    FailsafeActionsConfig,
    load_system_config,
)
from controller.config.service import FAILSAFE_ACTIONS_ALLOWED
from controller.supervision.failsafes import FAILSAFES, Failsafe, action_in
from controller.supervision.modes import MODES, VehicleMode
from hil_sim.harness import Harness

A = FailsafeAction
M = VehicleMode


def test_every_configurable_failsafe_has_an_action_key_and_nothing_else_does() -> None:
    configurable = {f.value for f, s in FAILSAFES.items() if s.configurable}
    assert configurable == set(FAILSAFE_ACTIONS_ALLOWED)
    assert configurable == {f.name for f in dataclasses.fields(FailsafeActionsConfig)}
    assert set(FAILSAFES) == set(Failsafe) and set(MODES) == set(VehicleMode)


def test_every_default_action_is_allowed() -> None:
    acts = FailsafeActionsConfig()
    for name, allowed in FAILSAFE_ACTIONS_ALLOWED.items():
        assert acts.action(name) in allowed


def test_an_action_a_failsafe_cannot_take_is_rejected_with_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "v.toml"
    good = DEFAULT_VEHICLE_CONFIG.read_text()
    bad.write_text(good.replace('depth = "neutral"', 'depth = "hold"'))
    with pytest.raises(ConfigError) as e:
        load_system_config(bad)
    assert str(e.value).startswith(f"{bad}: failsafe.actions.depth: 'hold' is not an action")


@pytest.mark.parametrize(
    ("fs", "mode", "expected"),
    [
        (Failsafe.DEPTH, M.DEPTH_HOLD, A.NEUTRAL),
        (Failsafe.DEPTH, M.TRACK, A.NEUTRAL),
        (Failsafe.DEPTH, M.MANUAL, A.WARN),  # the pilot flies without depth
        (Failsafe.BOARD_LINK, M.TRACK, A.NEUTRAL),
        (Failsafe.BOARD_LINK, M.MANUAL, A.WARN),
        (Failsafe.ATTITUDE, M.DEPTH_HOLD, A.NEUTRAL),
        (Failsafe.HEADING, M.TRACK, A.WARN),
        (Failsafe.MAX_DEPTH, M.MANUAL, A.ASCEND),  # in every mode
        (Failsafe.GCS_LINK, M.MANUAL, A.HOLD),
        (Failsafe.NON_FINITE, M.TRACK, A.WARN),  # a one-cycle event: no action of its own
        (Failsafe.GCS_LINK, M.DISARMED, A.WARN),
    ],
)
def test_default_action_per_mode(fs: Failsafe, mode: VehicleMode, expected: FailsafeAction) -> None:
    assert action_in(fs, mode, FailsafeActionsConfig()) is expected


def _harness(**actions: FailsafeAction) -> Harness:
    base = load_system_config()
    acts = dataclasses.replace(base.failsafe.actions, **actions)
    cfg = dataclasses.replace(base, failsafe=dataclasses.replace(base.failsafe, actions=acts))
    h = Harness(cfg)
    h.truth.depth_m = 2.0
    h.settle(1.0)
    return h


@pytest.fixture
def made() -> Iterator[list[Harness]]:
    hs: list[Harness] = []
    yield hs
    for h in hs:
        h.close()


def test_depth_loss_configured_to_disarm_disarms_in_depth_hold(made: list[Harness]) -> None:
    h = _harness(depth=A.DISARM)
    made.append(h)
    h.arm("depth_hold")
    h.truth.send["pressure"] = False
    h.settle(0.6)
    assert h.service.failsafes.is_active(Failsafe.DEPTH)
    assert not h.service.modes.armed
    speeds, armed = h.last_speeds()
    assert not armed and (speeds == 0.0).all()


def test_depth_loss_only_warns_in_manual(made: list[Harness]) -> None:
    h = _harness(depth=A.DISARM)
    made.append(h)
    h.arm("manual")
    h.service.set_pilot((0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
    h.truth.send["pressure"] = False
    for _ in range(120):
        h.service.set_pilot((0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
        h.step()
    assert h.service.failsafes.is_active(Failsafe.DEPTH)
    assert h.service.modes.mode is M.MANUAL
    speeds, armed = h.last_speeds()
    assert armed and np.abs(speeds[4:]).max() > 1.0  # the pilot's heave still flies


def test_heading_loss_configured_to_hold_enters_depth_hold(made: list[Harness]) -> None:
    h = _harness(heading=A.HOLD)
    made.append(h)
    h.arm("track")
    h.settle(0.5)
    h.truth.send["heading"] = False
    h.settle(0.6)
    assert h.service.failsafes.is_active(Failsafe.HEADING)
    assert h.service.modes.mode is M.DEPTH_HOLD  # not refused by the failsafe it answers
    assert h.service.eta_d[2] == pytest.approx(2.0, abs=0.05)  # held where it was


def test_a_refused_failsafe_mode_change_disarms(made: list[Harness]) -> None:
    """hold needs depth: a position loss asking for DEPTH_HOLD while depth is lost too."""
    h = _harness(position=A.HOLD, depth=A.WARN)
    made.append(h)
    h.arm("track")
    h.truth.send["pressure"] = False
    h.settle(0.5)
    assert h.service.modes.armed
    h.truth.send["position"] = False
    h.settle(1.5)
    assert h.service.failsafes.is_active(Failsafe.POSITION)
    assert not h.service.modes.armed
    assert any("failsafe mode refused" in e.text for e in h.service.event_log)


def test_docs_list_every_mode_and_failsafe() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "service.md").read_text()
    for m in VehicleMode:
        assert f"| {m.name} |" in doc, m
    for f in Failsafe:
        assert f"| `{f.value}` |" in doc, f


def test_failsafe_and_mode_texts_say_what_is_true(made: list[Harness]) -> None:
    """issue #12: "x, y, z uncontrolled" was reported while every thruster was at zero."""
    h = _harness()
    made.append(h)
    h.truth.send["position"] = False  # no position source: x, y never valid
    h.settle(1.2)
    h.arm("track")
    h.settle(0.2)
    h.truth.send["pressure"] = False
    h.settle(0.5)
    speeds, armed = h.last_speeds()
    assert armed and (speeds == 0.0).all()
    texts = [e.text for e in h.service.event_log]
    assert any(t.startswith("FAILSAFE depth: pressure stale → every thruster at zero, still armed")
               for t in texts), texts  # fmt: skip
    assert "TRACK uncontrolled: every DOF (a failsafe holds every thruster at zero)" in texts
    assert not any(t == "TRACK uncontrolled: x, y, z" for t in texts)
    h.truth.send["pressure"] = True
    h.settle(1.0)
    assert [e.text for e in h.service.event_log][-1].startswith("TRACK uncontrolled: x, y")
