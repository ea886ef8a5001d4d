"""Commands from the ground station: arming, modes, setpoints, pilot input, refusals."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from controller.supervision.modes import VehicleMode
from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
Z_ONLY = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)  # fmt: skip


def heartbeat_after(rig: Rig, since: float) -> Any:
    rig.until(lambda: rig.gcs.messages("HEARTBEAT", since), 5.0, "a heartbeat")
    return rig.gcs.messages("HEARTBEAT", since)[-1]


def test_arm_is_acknowledged_and_shown_in_the_heartbeat(rig: Rig) -> None:
    ack = rig.arm()
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert rig.svc.modes.mode is VehicleMode.MANUAL
    # the first heartbeat after the ACK may still be from the snapshot before it (copied
    # every 0.02 s of the loop's time): the first one that shows it armed
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED
    hb = rig.wait_for("HEARTBEAT", time.monotonic(), lambda m: m.base_mode & armed, timeout=5.0)
    assert hb.custom_mode == 19 and hb.system_status == M.MAV_STATE_ACTIVE
    rig.wait_text("armed: MANUAL")
    ack = rig.command(ARM, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED and not rig.svc.modes.armed


def test_mode_changes_by_command_and_by_set_mode(rig: Rig) -> None:
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    assert rig.set_mode(2).result == M.MAV_RESULT_ACCEPTED  # ALT_HOLD
    assert rig.svc.modes.mode is VehicleMode.DEPTH_HOLD
    # the first heartbeat that shows it (the one after the ACK may predate the snapshot)
    hb = rig.wait_for("HEARTBEAT", time.monotonic(), lambda m: m.custom_mode == 2, timeout=5.0)
    assert hb.custom_mode == 2
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    ack = rig.ack(M.MAVLINK_MSG_ID_SET_MODE, since)  # as ArduPilot: command = 11
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert rig.svc.modes.mode is VehicleMode.TRACK
    hb = rig.wait_for("HEARTBEAT", time.monotonic(), lambda m: m.custom_mode == 4, timeout=5.0)
    assert hb.custom_mode == 4 and hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED


def test_a_mode_set_while_disarmed_is_the_one_arming_enters(rig: Rig) -> None:
    assert rig.set_mode(2).result == M.MAV_RESULT_ACCEPTED
    assert not rig.svc.modes.armed
    hb = rig.wait_for("HEARTBEAT", time.monotonic(), lambda m: m.custom_mode == 2, timeout=5.0)
    assert hb.custom_mode == 2 and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    assert rig.svc.modes.mode is VehicleMode.DEPTH_HOLD


def test_unsupported_mode_and_command(rig: Rig) -> None:
    since = time.monotonic()
    assert rig.set_mode(1).result == M.MAV_RESULT_UNSUPPORTED  # ACRO
    assert "ACRO" in rig.wait_text("not supported", since)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 0, 19).result == M.MAV_RESULT_UNSUPPORTED
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_UNSUPPORTED
    assert rig.command(ARM, 7).result == M.MAV_RESULT_DENIED
    assert not rig.svc.modes.armed


@pytest.mark.parametrize(("custom", "words"), [(1, "ACRO"), (3, "AUTO"), (7, "CIRCLE"),
                                               (20, "MOTOR_DETECT"), (21, "SURFTRAK"),
                                               (5, "not an ArduSub mode")])  # fmt: skip
def test_every_other_mode_is_refused_with_its_reason(rig: Rig, custom: int, words: str) -> None:
    since = time.monotonic()
    assert rig.set_mode(custom).result == M.MAV_RESULT_UNSUPPORTED
    text = rig.wait_text(words, since)
    assert ":" in text  # the reason follows


def test_the_modes_pilots_use(rig: Rig) -> None:
    """STABILIZE (0), ALT_HOLD (2), POSHOLD (16), GUIDED (4), SURFACE (9, and NAV_LAND as
    ArduSub), MANUAL (19): each entered, each in the heartbeat."""
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    for custom, mode in ((0, VehicleMode.STABILIZE), (2, VehicleMode.DEPTH_HOLD),
                         (16, VehicleMode.POSHOLD), (4, VehicleMode.TRACK),
                         (9, VehicleMode.SURFACE), (19, VehicleMode.MANUAL)):  # fmt: skip
        assert rig.set_mode(custom).result == M.MAV_RESULT_ACCEPTED, mode
        assert rig.svc.modes.mode is mode
        rig.until(lambda c=custom: heartbeat_after(rig, time.monotonic()).custom_mode == c,
                  3.0, f"heartbeat custom_mode {custom}")  # fmt: skip
    assert rig.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    assert rig.svc.modes.mode is VehicleMode.SURFACE
    assert rig.command(M.MAV_CMD_NAV_LOITER_UNLIM).result == M.MAV_RESULT_ACCEPTED
    assert rig.svc.modes.mode is VehicleMode.POSHOLD


def test_surface_cannot_be_armed_into(rig: Rig) -> None:
    since = time.monotonic()
    assert rig.set_mode(9).result == M.MAV_RESULT_DENIED
    assert "SURFACE" in rig.wait_text("cannot be armed into", since)
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    assert rig.svc.modes.mode is VehicleMode.MANUAL  # the selection did not change


def test_arming_refused_is_denied_with_the_reason(rig: Rig) -> None:
    rig.h.drivers.faults.silent.add(3)
    # silent for driver_timeout_s of the service's time (not a fixed wall-time wait)
    rig.until(lambda: not rig.svc.drivers.all_answering(), 10.0, "driver silent")
    since = time.monotonic()
    ack = rig.arm()
    assert ack.result == M.MAV_RESULT_DENIED
    assert "driver" in rig.wait_text("arming refused", since)
    assert not rig.svc.modes.armed


def test_a_mode_refused_is_denied_with_the_reason(rig: Rig) -> None:
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    rig.h.truth.send["pressure"] = False
    rig.until(lambda: not rig.svc.estimator.output.valid[2], 5.0, "depth invalid")
    since = time.monotonic()
    assert rig.set_mode(2).result == M.MAV_RESULT_DENIED
    rig.wait_text("mode refused", since)
    assert rig.svc.modes.mode is VehicleMode.MANUAL


def test_a_setpoint_in_track_moves_the_target(rig: Rig) -> None:
    assert rig.set_mode(4).result == M.MAV_RESULT_ACCEPTED
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    assert rig.svc.modes.mode is VehicleMode.TRACK
    rig.run(0.3)
    z0 = rig.gcs.messages("POSITION_TARGET_LOCAL_NED")[-1].z
    assert z0 == pytest.approx(2.0, abs=0.05)
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, Z_ONLY, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    # until the target has moved 10 cm (≈ 2 s simulated; the pacer drops cycles when the
    # machine is slower than real time, so a fixed 2 s of wall time was not always enough)
    def zs() -> list[float]:
        return [m.z for m in rig.gcs.messages("POSITION_TARGET_LOCAL_NED", since)]

    rig.until(lambda: zs() and zs()[-1] > 2.1, timeout=15.0, what="the target past 2.1 m")
    rig.run(0.3)
    z = zs()
    assert z[-1] > 2.1 and all(b >= a - 1e-6 for a, b in itertools.pairwise(z))
    assert rig.svc.eta_d[2] == pytest.approx(z[-1], abs=0.05)
    pt = rig.gcs.messages("POSITION_TARGET_LOCAL_NED", since)[-1]
    assert pt.coordinate_frame == M.MAV_FRAME_LOCAL_NED
    assert pt.type_mask & M.POSITION_TARGET_TYPEMASK_AZ_IGNORE  # accelerations not given
    assert not pt.type_mask & M.POSITION_TARGET_TYPEMASK_Z_IGNORE
    # out of bounds (above the surface): refused with the reason, target unchanged
    target = rig.svc.reference.target.copy()
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, Z_ONLY, 0, 0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    assert "z" in rig.wait_text("target refused", since)
    np.testing.assert_array_equal(rig.svc.reference.target, target)


def test_a_setpoint_outside_track_is_refused(rig: Rig) -> None:
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, Z_ONLY, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    rig.wait_text("not in TRACK", since)
    rig.gcs.send(rig.gcs.mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_BODY_NED, Z_ONLY, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    rig.wait_text("LOCAL_NED", since)


def test_manual_control_moves_the_thrusters_then_times_out(rig: Rig) -> None:
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    mav = rig.gcs.mav

    def stream(x: int, z: int, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            rig.gcs.send(mav.manual_control_encode(1, x, 0, z, 0, 0))
            rig.run(0.05)

    stream(800, 500, 0.5)  # forward, heave neutral
    speeds, armed = rig.h.last_speeds()
    assert armed and speeds[0] > 1.0 and speeds[1] > 1.0  # T1, T2 surge forward
    assert np.allclose(speeds[4:], 0.0, atol=1e-6)
    stream(0, 1000, 0.5)  # full up: the vertical thrusters push up (−z)
    speeds, _ = rig.h.last_speeds()
    assert (speeds[4:] < -1.0).all() and abs(speeds[0]) < 1e-6
    # no input: the speeds go to zero once pilot_input_timeout_s of the service's time has
    # passed (waited for, at most 10 s of wall time: the pacer drops simulated cycles on a
    # loaded machine, so a fixed wall-time wait may cover less than the timeout)
    svc = rig.h.service
    last_input = svc.pilot_t
    rig.until(lambda: np.allclose(rig.h.last_speeds()[0], 0.0), 10.0, "the pilot's timeout")
    speeds, armed = rig.h.last_speeds()
    assert armed and np.allclose(speeds, 0.0)
    assert svc.pilot_t == last_input  # nothing arrived meanwhile: it is the timeout
    assert rig.h.clock.t - last_input >= svc.cfg.failsafe.pilot_input_timeout_s - 0.011


def test_a_command_the_stalled_loop_did_not_run_fails_and_never_runs(
    make_rig: Callable[..., Rig],
) -> None:
    rig: Rig = make_rig(command_timeout_s=0.3)
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))

    def arm_acks() -> list[Any]:
        return [a for a in rig.gcs.messages("COMMAND_ACK", since) if a.command == ARM]

    # the loop does not run: the bridge fails the command after command_timeout_s (its wall
    # clock); polled for at most 5 s, and no less than 0.8 s so that a second ACK shows
    t_end = since + 5.0
    while (not arm_acks() or time.monotonic() - since < 0.8) and time.monotonic() < t_end:
        time.sleep(0.01)
    assert [a.result for a in arm_acks()] == [M.MAV_RESULT_FAILED]
    rig.run(0.5)  # the loop resumes and finds the stale request: dropped
    assert not rig.svc.modes.armed
    assert rig.bridge.counters.commands_failed == 1
