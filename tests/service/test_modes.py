"""ModeManager: arming refusals with reasons, transitions, controlled DOF, degradations."""

from __future__ import annotations

import numpy as np
import pytest

from controller.supervision.modes import (
    EventKind,
    ModeManager,
    PreArmChecks,
    ResultCode,
    Severity,
    VehicleMode,
    controlled_dofs,
    pilot_dofs,
)

ALL = (True,) * 6
NO_XY = (False, False, True, True, True, True)
GOOD = PreArmChecks(ALL, drivers_answering=True)
GOOD_NO_XY = PreArmChecks(NO_XY, drivers_answering=True)

M = VehicleMode


def armed(mode: VehicleMode = M.MANUAL, checks: PreArmChecks = GOOD) -> ModeManager:
    mm = ModeManager()
    assert mm.request_arm(0.0, checks, mode).accepted
    mm.drain_events()
    return mm


@pytest.mark.parametrize(
    ("checks", "mode", "code", "words"),
    [
        (PreArmChecks(ALL, False), M.MANUAL, ResultCode.DENIED_DRIVERS, "drivers"),
        (
            PreArmChecks(ALL, True, True, "pilot link lost"),
            M.MANUAL,
            ResultCode.DENIED_FAILSAFE,
            "pilot link lost",
        ),
        (
            PreArmChecks((False, False, False, True, True, True), True),
            M.DEPTH_HOLD,
            ResultCode.DENIED_ESTIMATE,
            "no valid z",
        ),
        (
            PreArmChecks((True, True, True, False, True, True), True),
            M.DEPTH_HOLD,
            ResultCode.DENIED_ESTIMATE,
            "no valid roll",
        ),
        (PreArmChecks((False,) * 6, True), M.TRACK, ResultCode.DENIED_ESTIMATE, "no DOF"),
        (GOOD, M.DISARMED, ResultCode.DENIED_BAD_REQUEST, "DISARMED"),
    ],
)
def test_arming_refused_with_reasons(
    checks: PreArmChecks, mode: VehicleMode, code: ResultCode, words: str
) -> None:
    mm = ModeManager()
    r = mm.request_arm(1.0, checks, mode)
    assert not r.accepted
    assert r.code is code
    assert words in r.reason
    assert mm.mode is M.DISARMED and not mm.armed
    (ev,) = mm.drain_events()
    assert ev.kind is EventKind.REFUSED and ev.severity is Severity.WARNING
    assert ev.t == 1.0 and words in ev.text


def test_arm_mode_changes_and_disarm() -> None:
    mm = ModeManager()
    r = mm.request_arm(0.0, GOOD)
    assert r.accepted and r.code is ResultCode.ACCEPTED and mm.mode is M.MANUAL
    assert mm.request_arm(0.1, GOOD).code is ResultCode.UNCHANGED
    r = mm.request_mode(1.0, M.DEPTH_HOLD, GOOD_NO_XY)
    assert r.accepted and mm.mode is M.DEPTH_HOLD
    assert mm.request_mode(1.5, M.DEPTH_HOLD, GOOD_NO_XY).code is ResultCode.UNCHANGED
    r = mm.request_mode(2.0, M.TRACK, GOOD_NO_XY)
    assert r.accepted and mm.mode is M.TRACK
    assert "uncontrolled: x, y" in r.reason  # TRACK is not refused for missing x/y
    r = mm.request_mode(3.0, M.MANUAL, GOOD)
    assert r.accepted and mm.mode is M.MANUAL
    r = mm.request_disarm(4.0)
    assert r.accepted and r.code is ResultCode.ACCEPTED and mm.mode is M.DISARMED
    assert mm.request_disarm(5.0).code is ResultCode.UNCHANGED
    kinds = [(e.kind, e.mode_from, e.mode_to) for e in mm.drain_events()]
    assert kinds == [
        (EventKind.ARMED, M.DISARMED, M.MANUAL),
        (EventKind.MODE_CHANGED, M.MANUAL, M.DEPTH_HOLD),
        (EventKind.MODE_CHANGED, M.DEPTH_HOLD, M.TRACK),
        (EventKind.MODE_CHANGED, M.TRACK, M.MANUAL),
        (EventKind.DISARMED, M.MANUAL, M.DISARMED),
    ]
    assert mm.drain_events() == []


def test_mode_change_refusals() -> None:
    mm = ModeManager()
    r = mm.request_mode(0.0, M.TRACK, GOOD)
    assert not r.accepted and r.code is ResultCode.DENIED_NOT_ARMED and "arm first" in r.reason
    mm = armed()
    r = mm.request_mode(1.0, M.DEPTH_HOLD, PreArmChecks((True,) * 2 + (False,) * 4, True))
    assert not r.accepted and r.code is ResultCode.DENIED_ESTIMATE and mm.mode is M.MANUAL
    r = mm.request_mode(1.0, M.TRACK, PreArmChecks(ALL, True, True, "leak"))
    assert not r.accepted and r.code is ResultCode.DENIED_FAILSAFE and "leak" in r.reason
    assert mm.request_mode(2.0, M.DISARMED, GOOD).accepted  # DISARMED request = disarm
    assert mm.mode is M.DISARMED


def test_disarm_always_accepted_even_in_failsafe() -> None:
    mm = armed(M.DEPTH_HOLD)
    assert mm.request_disarm(1.0).accepted
    assert not mm.armed


def test_controlled_dofs_per_mode() -> None:
    valid = np.ones(6, dtype=bool)
    assert not controlled_dofs(M.DISARMED, valid).any()
    assert not controlled_dofs(M.MANUAL, valid).any()
    assert list(controlled_dofs(M.DEPTH_HOLD, valid)) == [0, 0, 1, 1, 1, 0]
    assert list(controlled_dofs(M.TRACK, valid)) == [1] * 6
    no_xy = np.array(NO_XY)
    assert list(controlled_dofs(M.TRACK, no_xy)) == list(NO_XY)
    assert list(controlled_dofs(M.DEPTH_HOLD, np.array([1, 1, 0, 1, 1, 1]))) == [0, 0, 0, 1, 1, 0]
    out = controlled_dofs(M.TRACK, no_xy)
    out[:] = False  # a copy, not a view of the input
    assert list(no_xy) == list(NO_XY)
    assert list(pilot_dofs(M.MANUAL)) == [1] * 6
    assert list(pilot_dofs(M.DEPTH_HOLD)) == [1, 1, 0, 0, 0, 1]
    assert not pilot_dofs(M.TRACK).any() and not pilot_dofs(M.DISARMED).any()
    # DEPTH_HOLD's closed-loop and pilot DOF never overlap
    assert not (controlled_dofs(M.DEPTH_HOLD, valid) & pilot_dofs(M.DEPTH_HOLD)).any()
    with pytest.raises(ValueError):
        controlled_dofs(M.TRACK, [True] * 5)


def test_update_degrades_depth_hold_and_track() -> None:
    mm = armed(M.DEPTH_HOLD)
    assert mm.update(1.0, GOOD) == []
    (ev,) = mm.update(2.0, PreArmChecks((True, True, False, True, True, True), True))
    assert ev.kind is EventKind.DEGRADED and "z invalid" in ev.text
    assert mm.mode is M.MANUAL
    mm = armed(M.TRACK)
    assert mm.update(1.0, GOOD) == []
    (ev,) = mm.update(2.0, GOOD_NO_XY)
    assert ev.kind is EventKind.UNCONTROLLED and "x, y" in ev.text and mm.mode is M.TRACK
    assert mm.update(2.1, GOOD_NO_XY) == []  # reported once
    (ev,) = mm.update(3.0, GOOD)
    assert ev.text == "TRACK: all DOF"
    (ev,) = mm.update(4.0, PreArmChecks((False,) * 6, True))
    assert ev.kind is EventKind.DEGRADED and mm.mode is M.MANUAL


def test_update_disarms_on_failsafe_or_silent_drivers() -> None:
    for checks, words in (
        (PreArmChecks(ALL, True, True, "leak"), "leak"),
        (PreArmChecks(ALL, False), "drivers"),
    ):
        mm = armed(M.TRACK)
        (ev,) = mm.update(1.0, checks)
        assert mm.mode is M.DISARMED
        assert ev.severity is Severity.CRITICAL and words in ev.text
    assert ModeManager().update(0.0, PreArmChecks(ALL, False)) == []  # disarmed: nothing


def test_deterministic_replay() -> None:
    def run() -> list[tuple[object, ...]]:
        mm = ModeManager()
        mm.request_arm(0.0, GOOD_NO_XY, M.TRACK)
        mm.update(0.5, GOOD)
        mm.request_mode(1.0, M.DEPTH_HOLD, PreArmChecks((False,) * 6, True))
        mm.update(2.0, PreArmChecks(ALL, True, True, "x"))
        return [(e.t, e.kind, e.mode_from, e.mode_to, e.text) for e in mm.events]

    assert run() == run()
    assert len(run()) == 4


def test_prearm_checks_validation() -> None:
    with pytest.raises(ValueError, match="6 entries"):
        PreArmChecks((True,) * 5, True)
    c = PreArmChecks.from_mask(np.array(NO_XY), True)
    assert c.valid == NO_XY


def test_event_buffer_is_bounded() -> None:
    mm = ModeManager(max_events=3)
    for k in range(10):
        mm.request_mode(float(k), M.TRACK, GOOD)  # refused: not armed
    ev = mm.events
    assert len(ev) == 3 and ev[-1].t == 9.0
