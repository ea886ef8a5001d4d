"""The modes pilots use every dive (ArduSub's): STABILIZE, POSHOLD, SURFACE, as rows of
the mode table, run by the real service against the scripted board."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from controller.guidance.references import Hold, SetpointFollower
from controller.supervision.modes import (
    MODES,
    ModeManager,
    ModeReference,
    PreArmChecks,
    ResultCode,
    VehicleMode,
    controlled_dofs,
    pilot_dofs,
)
from hil_sim.harness import Harness

M = VehicleMode
ALL = (True,) * 6
NO_XY = (False, False, True, True, True, True)


@pytest.fixture
def h() -> Iterator[Harness]:
    harness = Harness()
    harness.truth.depth_m = 2.0
    harness.truth.x, harness.truth.y = 1.0, -2.0
    harness.settle(1.0)
    yield harness
    harness.close()


def test_each_ardusub_mode_is_one_row() -> None:
    assert {s.ardusub_mode for s in MODES.values()} == {None, 0, 2, 4, 9, 16, 19}
    st, ph, su = MODES[M.STABILIZE], MODES[M.POSHOLD], MODES[M.SURFACE]
    assert st.closed_loop == (False, False, False, True, True, False)
    assert st.pilot == (True, True, True, False, False, True)  # the pilot's thrust
    assert ph.closed_loop == ALL and not any(ph.pilot)
    assert su.reference is ModeReference.SURFACE and not su.allows_arming  # as ArduSub
    np.testing.assert_array_equal(controlled_dofs(M.STABILIZE, ALL), st.closed_loop)
    np.testing.assert_array_equal(pilot_dofs(M.SURFACE), su.pilot)


def test_poshold_needs_a_position_and_stabilize_only_attitude() -> None:
    mm = ModeManager()
    r = mm.request_arm(0.0, PreArmChecks(NO_XY, True), M.POSHOLD)
    assert not r.accepted and r.code is ResultCode.DENIED_ESTIMATE and "x, y" in r.reason
    no_depth = (False, False, False, True, True, False)
    assert mm.request_arm(0.0, PreArmChecks(no_depth, True), M.STABILIZE).accepted
    r = mm.request_mode(1.0, M.SURFACE, PreArmChecks(no_depth, True))
    assert not r.accepted and "no valid z" in r.reason
    r = ModeManager().request_arm(0.0, PreArmChecks(ALL, True), M.SURFACE)
    assert not r.accepted and r.code is ResultCode.DENIED_BAD_REQUEST


def test_stabilize_holds_level_and_gives_the_pilot_heave(h: Harness) -> None:
    h.arm("stabilize")
    svc = h.service
    assert isinstance(svc.reference, Hold)
    h.truth.roll = 0.1  # rolled to starboard: the law rights it (roll moment)
    fut = svc.set_pilot((0.0, 0.0, -1.0, 0.0, 0.0, 0.0))  # full up
    h.settle(0.5)
    assert fut.result(timeout=1.0).accepted
    assert svc.pipeline.closed.tolist() == [False, False, False, True, True, False]
    assert svc.pipeline.tau_body[3] < -1.0  # a negative roll moment
    speeds, armed = h.last_speeds()
    assert armed and speeds[4:].mean() < -1.0  # the vertical thrusters push up


def test_poshold_holds_where_it_was_entered(h: Harness) -> None:
    h.arm("manual")
    fut = h.service.request_mode(M.POSHOLD)
    h.step(2)
    assert fut.result(timeout=1.0).accepted
    svc = h.service
    assert svc.modes.mode is M.POSHOLD and isinstance(svc.reference, Hold)
    np.testing.assert_allclose(svc.eta_d[:3], (1.0, -2.0, 2.0), atol=0.05)
    assert svc.eta_d[3] == 0.0 and svc.eta_d[4] == 0.0
    h.truth.x = 0.5  # pushed 0.5 m aft: the law pushes forward (surge thrusters)
    h.settle(1.5)
    assert svc.pipeline.closed.all()
    speeds, _ = h.last_speeds()
    assert speeds[0] > 0.5 and speeds[1] > 0.5, speeds


def test_surface_ascends_at_the_setpoint_speed_and_keeps_level(h: Harness) -> None:
    h.arm("depth_hold")
    fut = h.service.request_mode(M.SURFACE)
    h.step(2)
    assert fut.result(timeout=1.0).accepted
    svc = h.service
    ref = svc.reference
    assert isinstance(ref, SetpointFollower) and ref.target[2] == 0.0
    z0 = float(svc.eta_d[2])
    h.settle(2.0)
    dz = z0 - float(svc.eta_d[2])
    v_max = svc.cfg.setpoint.max_speed[2]
    assert 0.05 < dz <= v_max * 2.0 + 1e-6  # rising, never faster than the setpoint speed
    speeds, armed = h.last_speeds()
    assert armed and speeds[4:].mean() < 0.0  # the vertical thrusters push up
