"""The joystick as ArduSub reads it (pure): button presses through BTNn_FUNCTION with
shift, input hold, pilot gain; RC_CHANNELS_OVERRIDE on ArduSub's channels."""

from __future__ import annotations

import pytest

from controller.config.gcs import DEFAULT_BUTTONS, ButtonFunction
from controller.gcs.joystick import Joystick, JoystickGain, RcOverride, rc_to_pilot

F = ButtonFunction


def test_defaults_are_ardusubs() -> None:
    assert DEFAULT_BUTTONS[:9] == (F.DISABLED, F.MODE_MANUAL, F.MODE_DEPTH_HOLD,
                                   F.MODE_STABILIZE, F.DISARM, F.SHIFT, F.ARM,
                                   F.MOUNT_CENTER, F.INPUT_HOLD_SET)  # fmt: skip


def test_a_press_acts_once_while_held_and_again_after_release() -> None:
    js = Joystick()
    assert [(p.button, p.function) for p in js.presses(1 << 6)] == [(6, F.ARM)]
    assert js.presses(1 << 6) == []  # held: no repeat
    assert js.presses(0) == []
    assert [p.function for p in js.presses(1 << 6)] == [F.ARM]
    assert [p.function for p in js.presses((1 << 6) | (1 << 4))] == [F.DISARM]


def test_shift_selects_the_sfunction() -> None:
    sf = [0] * 16
    sf[1] = F.MODE_POSHOLD
    js = Joystick(DEFAULT_BUTTONS, sf)
    assert js.presses(1 << 5) == []  # shift itself does nothing
    assert [p.function for p in js.presses((1 << 5) | (1 << 1))] == [F.MODE_POSHOLD]
    js.presses(0)
    assert [p.function for p in js.presses(1 << 1)] == [F.MODE_MANUAL]
    js.presses(0)
    assert js.presses((1 << 5) | (1 << 2)) == []  # no SFUNCTION for button 2


def test_unknown_values_and_high_bits_are_harmless() -> None:
    js = Joystick([200] * 16)
    assert js.presses(0xFFFF) == []  # 200 is no function: disabled
    js2 = Joystick()
    assert js2.presses(1 << 20) == []  # only 16 buttons


def test_input_hold_as_ardusub() -> None:
    js = Joystick()
    assert js.pilot(600, 0, 800, 0)[:3] == pytest.approx((0.6, 0.0, -0.6))
    assert js.hold(armed=False) == ""  # disarmed: nothing
    assert js.hold(armed=True) == "Input Hold Set"
    # the sticks are ignored until they all come back to neutral
    assert js.pilot(1000, 0, 1000, 0)[:3] == pytest.approx((0.6, 0.0, -0.6))
    assert js.pilot(0, 0, 500, 0)[:3] == pytest.approx((0.6, 0.0, -0.6))
    # then they add to the held input
    assert js.pilot(200, 300, 500, 0)[:3] == pytest.approx((0.8, 0.3, -0.6))
    js.pilot(0, 0, 500, 0)
    assert js.hold(armed=True) == "Input Hold Disabled"  # pressed with centred sticks
    assert not js.input_hold
    assert js.pilot(100, 0, 500, 0)[0] == pytest.approx(0.1)


def test_pilot_gain_steps() -> None:
    js = Joystick(gain=JoystickGain(default=0.5, maximum=1.0, minimum=0.25, steps=4))
    assert js.gain == 0.5
    assert js.pilot(1000, 0, 1000, -1000) == pytest.approx((0.5, 0.0, -0.5, 0.0, 0.0, -0.5))
    assert js.change_gain(F.GAIN_INC) == "Gain is 75%"
    assert js.change_gain(F.GAIN_INC) == "Gain is 100%"
    assert js.change_gain(F.GAIN_INC) == "Gain is 100%"  # at the maximum
    for _ in range(5):
        js.change_gain(F.GAIN_DEC)
    assert js.gain == pytest.approx(0.25)
    js.change_gain(F.GAIN_TOGGLE)
    assert js.gain == 0.5


def test_manual_control_axes_and_extensions() -> None:
    js = Joystick()
    assert js.pilot(0, 0, 500, 0) == (0.0,) * 6
    assert js.pilot(1000, -1000, 1000, 500) == (1.0, -1.0, -1.0, 0.0, 0.0, 0.5)
    assert js.pilot(0, 0, 0, 0)[2] == 1.0  # z = 0: full down (+z NED)
    assert js.pilot(32767, 32767, 32767, 32767) == (0.0,) * 6  # invalid axes
    assert js.pilot(0, 0, 500, 0, s=500, t=-250, extensions=3)[3:5] == (-0.25, 0.5)


def test_rc_override_channels_as_ardusub() -> None:
    # ch1 pitch, ch2 roll, ch3 throttle (up), ch4 yaw, ch5 forward, ch6 lateral
    assert rc_to_pilot([1500] * 6) == (0.0,) * 6
    assert rc_to_pilot([1500, 1500, 1900, 1500, 1700, 1300]) == pytest.approx(
        (0.5, -0.5, -1.0, 0.0, 0.0, 0.0))  # fmt: skip
    assert rc_to_pilot([1900, 1100, 1500, 1600, 1500, 1500]) == pytest.approx(
        (0.0, 0.0, 0.0, -1.0, 1.0, 0.25))  # fmt: skip
    rc = RcOverride()
    assert rc.update([65535, 65535, 65535, 65535, 1700, 65535])  # only forward
    assert rc.pilot()[0] == pytest.approx(0.5)
    assert rc.update([65535, 65535, 65535, 65535, 65535, 1400])  # forward kept
    assert rc.pilot()[:2] == pytest.approx((0.5, -0.25))
    assert not rc.update([0, 0, 0, 0, 0, 0])  # released: neutral
    rc.update([65535, 65535, 3000, 65535, 65535, 65535])
    assert rc.invalid == 1 and rc.pilot()[2] == 0.0  # out of range: ignored, counted
