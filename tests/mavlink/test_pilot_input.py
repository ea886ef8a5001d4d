"""The pilot over MAVLink as with ArduSub: MANUAL_CONTROL buttons through BTNn_FUNCTION
(arm, disarm, modes, input hold, gain), the buttons set live by PARAM_SET, and
RC_CHANNELS_OVERRIDE on ArduSub's channels, held until its timeout."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from controller.supervision.modes import VehicleMode
from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M

ARM_BTN, DISARM_BTN, MANUAL_BTN, DEPTH_BTN, STAB_BTN, SHIFT, HOLD_BTN = 6, 4, 1, 2, 3, 5, 8


def press(rig: Rig, button: int, x: int = 0, z: int = 500, seconds: float = 0.15) -> None:
    """Hold ``button`` down (MANUAL_CONTROL at 20 Hz), then release it."""
    mav = rig.gcs.mav
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        rig.gcs.send(mav.manual_control_encode(1, x, 0, z, 0, 1 << button))
        rig.run(0.05)
    rig.gcs.send(mav.manual_control_encode(1, x, 0, z, 0, 0))
    rig.run(0.1)


def test_buttons_arm_change_modes_and_disarm(rig: Rig) -> None:
    press(rig, DEPTH_BTN)  # disarmed: selects the mode arming enters, as DO_SET_MODE
    rig.until(lambda: rig.gcs.texts() and any("DEPTH_HOLD selected" in t
                                              for t in rig.gcs.texts()), 3.0, "selected")
    press(rig, ARM_BTN)
    rig.until(lambda: rig.svc.modes.mode is VehicleMode.DEPTH_HOLD, 3.0, "armed in ALT_HOLD")
    press(rig, STAB_BTN)
    rig.until(lambda: rig.svc.modes.mode is VehicleMode.STABILIZE, 3.0, "STABILIZE")
    press(rig, MANUAL_BTN)
    rig.until(lambda: rig.svc.modes.mode is VehicleMode.MANUAL, 3.0, "MANUAL")
    press(rig, DISARM_BTN)
    rig.until(lambda: not rig.svc.modes.armed, 3.0, "disarmed by its button")


def test_a_button_function_set_by_parameter(rig: Rig) -> None:
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.param_set_encode(1, 1, b"BTN0_FUNCTION", 2.0,
                                              M.MAV_PARAM_TYPE_INT8))  # arm_toggle
    rig.wait_for("PARAM_VALUE", since, lambda m: m.param_id == "BTN0_FUNCTION")
    press(rig, 0)
    rig.until(lambda: rig.svc.modes.armed, 3.0, "armed by the toggle")
    press(rig, 0)
    rig.until(lambda: not rig.svc.modes.armed, 3.0, "disarmed by the toggle")
    # with shift held, button 1's SFUNCTION (none by default): nothing happens
    rig.gcs.send(rig.gcs.mav.manual_control_encode(1, 0, 0, 500, 0, (1 << SHIFT) | (1 << 6)))
    rig.run(0.3)
    assert not rig.svc.modes.armed


def test_input_hold_keeps_the_pilots_thrust(rig: Rig) -> None:
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    since = time.monotonic()
    press(rig, HOLD_BTN, x=600)  # holding 60 % forward when pressed
    rig.wait_text("Input Hold Set", since)
    mav = rig.gcs.mav
    for _ in range(10):  # sticks back to neutral: the held input goes on
        rig.gcs.send(mav.manual_control_encode(1, 0, 0, 500, 0, 0))
        rig.run(0.05)
    speeds, armed = rig.h.last_speeds()
    assert armed and speeds[0] > 1.0 and speeds[1] > 1.0  # T1, T2 surge forward
    rig.until(lambda: [m for m in rig.gcs.messages("NAMED_VALUE_FLOAT", since)
                       if m.name == "InputHold" and m.value == 1.0], 3.0, "InputHold 1")


def test_rc_override_drives_and_holds_until_its_timeout(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(rc_override_timeout_s=1.0)
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    mav = rig.gcs.mav
    ign = 65535
    # channel 5 forward at 1700 µs, once: ArduSub keeps an override until its timeout
    sent = time.monotonic()
    rig.gcs.send(mav.rc_channels_override_encode(1, 1, ign, ign, ign, ign, 1700, ign, ign, ign))
    rig.run(0.7)  # longer than the service's 0.5 s pilot timeout
    speeds, armed = rig.h.last_speeds()
    assert armed and speeds[0] > 1.0 and np.allclose(speeds[4:], 0.0, atol=1e-6)
    # past the override's 1 s (the bridge's wall clock) and then the pilot timeout (the
    # service's clock, slower than wall time on a loaded machine): neutral, waited for
    svc = rig.h.service
    rig.until(lambda: np.allclose(rig.h.last_speeds()[0], 0.0), 10.0, "the override's timeout")
    assert time.monotonic() - sent >= 1.0  # held by the override, not only the pilot timeout
    speeds, _ = rig.h.last_speeds()
    assert np.allclose(speeds, 0.0)
    assert rig.h.clock.t - svc.pilot_t >= svc.cfg.failsafe.pilot_input_timeout_s - 0.011
    # throttle (channel 3) up: the vertical thrusters push up; 0 releases it
    rig.gcs.send(mav.rc_channels_override_encode(1, 1, ign, ign, 1900, ign, ign, ign, ign, ign))
    rig.run(0.3)
    assert (rig.h.last_speeds()[0][4:] < -1.0).all()
    rig.gcs.send(mav.rc_channels_override_encode(1, 1, 0, 0, 0, 0, 0, 0, 0, 0))
    rig.run(0.3)
    assert np.allclose(rig.h.last_speeds()[0], 0.0)
