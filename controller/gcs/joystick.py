"""The pilot's joystick as ArduSub reads it: axes, buttons, input hold, pilot gain.

Pure: no I/O, no clock. :class:`Joystick` turns each MANUAL_CONTROL (x, y, z, r, s, t,
buttons) into pilot inputs in [-1, 1] and the button *presses* (a released button going
down; holding does not repeat, as ArduSub's ``handle_jsbutton_press`` with ``held``)
into :class:`ButtonFunction` actions, through the ``BTNn_FUNCTION`` / ``BTNn_SFUNCTION``
parameters (ArduSub numbering, libraries/AP_JSButton/AP_JSButton.h). A button whose
function is ``shift`` selects the ``SFUNCTION`` of the others while it is held.

Implemented here (the rest needs hardware we do not drive: lights, camera mount,
relays, servos, scripting; a press of one is reported once, never acted on):

* ``arm_toggle``, ``arm``, ``disarm``, ``mode_manual``, ``mode_stabilize``,
  ``mode_depth_hold``, ``mode_poshold``, ``mode_guided`` (the caller runs them through
  the same checks as a ground station's command); ``mode_auto``, ``mode_circle``,
  ``mode_acro``, ``mode_surftrak`` are refused with their reason, as a DO_SET_MODE is;
* ``input_hold_set`` (ArduSub ``joystick.cpp``): the surge, sway and heave the sticks
  hold when it is pressed (each beyond 5 % of full) become a trim added to the sticks;
  the sticks are ignored until all three come back to neutral (so that letting go does
  not halve the held input), pressing again with centred sticks clears it;
* ``gain_toggle``, ``gain_inc``, ``gain_dec``: the pilot gain (``JS_GAIN_*``), which
  scales the sticks of MANUAL_CONTROL (not RC overrides, as ArduSub).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from controller.config.gcs import DEFAULT_BUTTONS, ButtonFunction
from controller.gcs.codec import manual_control_to_pilot

__all__ = [
    "BUTTONS",
    "DEFAULT_BUTTONS",
    "ButtonFunction",
    "Joystick",
    "JoystickGain",
    "RcOverride",
    "rc_to_pilot",
]

#: Buttons in MANUAL_CONTROL.buttons (bit n = button n).
BUTTONS = 16
#: MANUAL_CONTROL axes marked invalid.
INT16_MAX = 32767
#: Sticks within this of neutral count as centred (ArduSub: 50 of 1000).
DEADBAND = 50


F = ButtonFunction

#: Functions the vehicle acts on (the caller dispatches arm, disarm and modes).
ACTED_ON = frozenset({
    F.SHIFT, F.ARM_TOGGLE, F.ARM, F.DISARM, F.MODE_MANUAL, F.MODE_STABILIZE,
    F.MODE_DEPTH_HOLD, F.MODE_POSHOLD, F.MODE_AUTO, F.MODE_CIRCLE, F.MODE_GUIDED,
    F.MODE_ACRO, F.MODE_SURFTRAK, F.INPUT_HOLD_SET, F.GAIN_TOGGLE, F.GAIN_INC, F.GAIN_DEC,
})  # fmt: skip
#: ArduSub custom mode each mode button asks for.
MODE_OF_BUTTON: dict[ButtonFunction, int] = {
    F.MODE_MANUAL: 19, F.MODE_STABILIZE: 0, F.MODE_DEPTH_HOLD: 2, F.MODE_POSHOLD: 16,
    F.MODE_AUTO: 3, F.MODE_CIRCLE: 7, F.MODE_GUIDED: 4, F.MODE_ACRO: 1, F.MODE_SURFTRAK: 21,
}  # fmt: skip


@dataclass(frozen=True)
class JoystickGain:
    """``JS_GAIN_DEFAULT``, ``JS_GAIN_MAX``, ``JS_GAIN_MIN`` (fractions of full stick) and
    ``JS_GAIN_STEPS`` (settings between min and max)."""

    default: float = 1.0
    maximum: float = 1.0
    minimum: float = 0.25
    steps: int = 4

    def initial(self) -> float:
        return min(max(self.default, self.minimum), self.maximum)

    def step(self, gain: float, up: bool) -> float:
        """The next setting up or down (ArduSub ``gain_inc``/``gain_dec``)."""
        lo = min(max(self.minimum, 0.1), 0.8)
        hi = min(max(self.maximum, lo), 1.0)
        n = min(max(self.steps, 1), 10)
        if n == 1:
            return min(max(self.default, lo), hi)
        d = (hi - lo) / (n - 1)
        return min(max(gain + (d if up else -d), lo), hi)


@dataclass(frozen=True)
class Press:
    """A button press: its number, the function it has now (shift applied)."""

    button: int
    function: ButtonFunction


class Joystick:
    """MANUAL_CONTROL → pilot inputs and button presses (see the module docstring).

    Args:
        functions, sfunctions: each button's FUNCTION and SFUNCTION (parameter values).
        gain: the ``JS_GAIN_*`` settings.
    """

    def __init__(
        self,
        functions: Sequence[int] = DEFAULT_BUTTONS,
        sfunctions: Sequence[int] = (0,) * BUTTONS,
        gain: JoystickGain | None = None,
    ) -> None:
        self.functions = [int(f) for f in functions]
        self.sfunctions = [int(f) for f in sfunctions]
        self.gain_cfg = gain or JoystickGain()
        self.gain = self.gain_cfg.initial()
        self._prev = 0
        self._trim = (0, 0, 0)  # x, y, z − 500 (MANUAL_CONTROL units)
        self._released_since_hold = True
        self._last_xyz = (0, 0, 500)
        self._low_gain = False

    @property
    def input_hold(self) -> bool:
        return self._trim != (0, 0, 0)

    def function(self, button: int, shift: bool) -> ButtonFunction:
        v = (self.sfunctions if shift else self.functions)[button]
        try:
            return ButtonFunction(v)
        except ValueError:
            return ButtonFunction.DISABLED

    def presses(self, buttons: int) -> list[Press]:
        """The buttons newly pressed in ``buttons`` (a released one going down)."""
        buttons &= (1 << BUTTONS) - 1
        shift = any(
            buttons & (1 << i) and self.function(i, False) is F.SHIFT for i in range(BUTTONS)
        )
        new = buttons & ~self._prev
        self._prev = buttons
        out = []
        for i in range(BUTTONS):
            if new & (1 << i):
                f = self.function(i, shift)
                if f is not F.DISABLED and f is not F.SHIFT:
                    out.append(Press(i, f))
        return out

    def hold(self, armed: bool) -> str:
        """``input_hold_set`` (ArduSub): trim to what the sticks hold now; a message."""
        if not armed:
            return ""
        x, y, z = self._last_xyz
        trim = (
            x if abs(x) > DEADBAND else 0,
            y if abs(y) > DEADBAND else 0,
            (z - 500) if abs(z - 500) > DEADBAND else 0,
        )
        was = self.input_hold
        self._trim = trim
        self._released_since_hold = not self.input_hold
        if self.input_hold:
            return "Input Hold Set"
        return "Input Hold Disabled" if was else ""

    def clear_hold(self) -> None:
        self._trim = (0, 0, 0)
        self._released_since_hold = True

    def change_gain(self, f: ButtonFunction) -> str:
        g = self.gain_cfg
        if f is F.GAIN_TOGGLE:
            self._low_gain = not self._low_gain
            self.gain = 0.5 if self._low_gain else 1.0
        else:
            self.gain = g.step(self.gain, f is F.GAIN_INC)
        return f"Gain is {self.gain * 100:.0f}%"

    def pilot(
        self, x: int, y: int, z: int, r: int, s: int = 0, t: int = 0, extensions: int = 0
    ) -> tuple[float, ...]:
        """Pilot inputs in [-1, 1] (surge, sway, heave, roll, pitch, yaw) for the sticks.

        ``x`` forward, ``y`` right, ``r`` yaw clockwise: −1000…1000; ``z`` 0…1000 with 500
        neutral, 1000 full *up* (heave, NED down, is −(z − 500)/500); ``s`` pitch and ``t``
        roll when their bit in ``extensions`` (bit 0: s, bit 1: t) is set; ``INT16_MAX`` is
        an invalid axis (neutral); beyond the range is clipped. Input hold and gain apply
        (gain on every axis, as ArduSub's ``rpyScale``/``throttleScale``).
        """
        xi = 0 if x == INT16_MAX else max(-1000, min(1000, int(x)))
        yi = 0 if y == INT16_MAX else max(-1000, min(1000, int(y)))
        zi = 500 if z == INT16_MAX else max(0, min(1000, int(z)))
        self._last_xyz = (xi, yi, zi)
        tx, ty, tz = self._trim
        if not self._released_since_hold:
            xi, yi, zi = tx, ty, 500 + tz
            self._released_since_hold = (
                abs(self._last_xyz[2] - 500) < DEADBAND
                and abs(self._last_xyz[1]) < DEADBAND
                and abs(self._last_xyz[0]) < DEADBAND
            )
        else:
            xi, yi, zi = xi + tx, yi + ty, zi + tz
        g = self.gain
        out = manual_control_to_pilot(xi, yi, zi, r, s, t, extensions)
        return tuple(max(-1.0, min(1.0, v * g)) for v in out)


# --------------------------------------------------------------------------- RC override

#: RC_CHANNELS_OVERRIDE: "ignore this channel" (ch 1-8), and ch 9-18 "release" (65534).
RC_IGNORE = 65535
RC_RELEASE_HIGH = 65534
#: ArduSub's input channels (RCMAP defaults): 1 pitch, 2 roll, 3 throttle, 4 yaw,
#: 5 forward, 6 lateral (1-based). Pilot vector index of each.
RC_CHANNEL_OF = {4: 0, 5: 1, 2: 2, 1: 3, 0: 4, 3: 5}  # channel index (0-based) → DOF
#: PWM accepted as a stick position (µs); other values are invalid for that channel.
RC_MIN_US, RC_MAX_US = 800, 2200
RC_NEUTRAL_US, RC_SPAN_US = 1500, 400


class RcOverride:
    """The override state of ArduSub's six pilot channels (RC_CHANNELS_OVERRIDE).

    Per the message: 65535 on channels 1-8 leaves that channel's override as it was, 0
    releases it (here: neutral; there is no radio to go back to). A value outside
    800…2200 µs is invalid: that channel is left as it was and counted.
    """

    def __init__(self) -> None:
        self.us = [RC_NEUTRAL_US] * 6
        self.invalid = 0

    def update(self, channels: Sequence[int]) -> bool:
        """Apply channels 1…6 (µs); True if any channel is overridden (not neutral)."""
        for ch in range(6):
            v = int(channels[ch])
            if v == RC_IGNORE:
                continue
            if v == 0:
                self.us[ch] = RC_NEUTRAL_US
            elif RC_MIN_US <= v <= RC_MAX_US:
                self.us[ch] = v
            else:
                self.invalid += 1
        return any(u != RC_NEUTRAL_US for u in self.us)

    def pilot(self) -> tuple[float, ...]:
        return rc_to_pilot(self.us)


def rc_to_pilot(us: Sequence[int]) -> tuple[float, ...]:
    """Channels 1…6 (µs) → pilot inputs (surge, sway, heave, roll, pitch, yaw) in [-1, 1]:
    (PWM − 1500)/400 clipped; throttle (ch 3) above 1500 is *up*, so heave is its negative."""
    out = [0.0] * 6
    for ch, dof in RC_CHANNEL_OF.items():
        v = (float(us[ch]) - RC_NEUTRAL_US) / RC_SPAN_US
        v = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        out[dof] = -v if ch == 2 else v
    return tuple(out)
