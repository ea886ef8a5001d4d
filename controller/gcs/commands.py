"""Commands from the ground station: COMMAND_LONG/INT, SET_MODE, targets, the pilot.

Every field is checked before it is used (:mod:`controller.gcs.validate`): a NaN, an
infinity or a value out of range is answered COMMAND_ACK DENIED with a STATUSTEXT that
says which field (texts at most once a second), and counted
(``counters.commands_invalid``). What reaches the loop goes through
:class:`~controller.gcs.context.LoopRequests` and is answered when the loop ran it.

Pilot input comes from MANUAL_CONTROL (the joystick: axes, buttons mapped by
``BTNn_FUNCTION``, input hold, pilot gain; :mod:`controller.gcs.joystick`) or from
RC_CHANNELS_OVERRIDE (ArduSub's channels 1…6), the newest source winning. An RC override
stays in force until ``rc_override_timeout_s`` after the last one (ArduPilot's
RC_OVERRIDE_TIME): the bridge repeats it to the loop meanwhile, within the service's own
pilot-input timeout.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.config.gcs import MavlinkConfig
from controller.gcs.channel import Arm, BridgeCounters, Disarm, Pilot, Reply, SetMode, SetTarget
from controller.gcs.codec import mode_from_custom, mode_refusal
from controller.gcs.context import LoopRequests, Outbox
from controller.gcs.joystick import (
    MODE_OF_BUTTON,
    ButtonFunction,
    Joystick,
    Press,
    RcOverride,
)
from controller.gcs.telemetry import STREAM_GROUPS, Schedule
from controller.gcs.validate import FieldError, finite, integer, one_of
from controller.supervision.modes import VehicleMode

__all__ = ["CommandHandler"]

log = logging.getLogger("rov.gcs")
M = mavlink2

#: A refused command's STATUSTEXT at most this often (the ACK is always sent), s.
INVALID_TEXT_PERIOD_S = 1.0
#: An RC override is repeated to the loop this often while it lasts, s.
RC_REPEAT_S = 0.1
#: ARM_DISARM param2 that asks to skip the pre-arm checks (they always apply here).
FORCE_MAGIC = 21196.0
#: Largest |x|, |y|, |z| of a position target worth checking further (m).
TARGET_LIMIT_M = 1e4

F = ButtonFunction


class CommandHandler:
    """The command messages of the configured ground station.

    Args:
        cfg: the ``[mavlink]`` table.
        outbox, requests: the way out and the way to the loop.
        counters: the bridge's counters.
        schedule: the telemetry schedule (message intervals, data streams).
        send_message: sends one message now by id (REQUEST_MESSAGE); False if unknown.
        armed: whether the vehicle is armed (the latest snapshot, or :attr:`armed_hint`).
        joystick: the button and axis mapping (its parameters are the BTNn_*, JS_GAIN_*).
        clock: the bridge's clock (s).
    """

    def __init__(
        self,
        cfg: MavlinkConfig,
        outbox: Outbox,
        requests: LoopRequests,
        counters: BridgeCounters,
        schedule: Schedule,
        send_message: Callable[[int, Any], bool],
        armed: Callable[[], bool],
        joystick: Joystick,
        clock: Callable[[], float],
    ) -> None:
        self.cfg = cfg
        self.out = outbox
        self.mav = outbox.mav
        self.requests = requests
        self.counters = counters
        self.schedule = schedule
        self.send_message = send_message
        self.armed = armed
        self.joystick = joystick
        self.clock = clock
        #: the mode arming enters (DO_SET_MODE while disarmed selects it)
        self.arm_mode = VehicleMode.MANUAL
        #: (bridge time, armed) of the last accepted arm or disarm: newer than a snapshot
        #: copied before it (the loop copies its state at most every few cycles)
        self.armed_hint: tuple[float, bool] | None = None
        self.rc = RcOverride()
        self._rc_until = -math.inf
        self._rc_sent = -math.inf
        self._invalid_text_t = -math.inf
        self._invalid_logged = 0

    # ------------------------------------------------------------------ helpers

    def for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.cfg.source_system) and (
            target_component is None or target_component in (0, self.cfg.source_component)
        )
        if not ok:
            self.counters.ignored_not_for_us += 1
        return ok

    def ack(self, m: Any, command: int, result: int, text: str = "", severity: int = 4) -> None:
        self.out.send(self.mav.command_ack_encode(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))  # fmt: skip
        if text:
            self.out.text(severity, text)

    def invalid(self, what: str, why: str, m: Any = None, command: int | None = None) -> None:
        """A field that cannot be used: counted, logged, DENIED (commands), a text."""
        self.counters.commands_invalid += 1
        now = self.clock()
        text = f"{what} refused: {why}"
        if now - self._invalid_text_t >= INVALID_TEXT_PERIOD_S:
            self._invalid_text_t = now
            n = self.counters.commands_invalid - self._invalid_logged
            self._invalid_logged = self.counters.commands_invalid
            log.warning("MAVLink: %s (%d invalid since the last notice)", text, n)
            self.out.text(M.MAV_SEVERITY_WARNING, text)
        if m is not None and command is not None:
            self.ack(m, command, M.MAV_RESULT_DENIED)

    def _busy(self, m: Any, command: int) -> None:
        self.ack(m, command, M.MAV_RESULT_TEMPORARILY_REJECTED, "busy: too many commands waiting")

    # ------------------------------------------------------------------ loop requests

    def _answer(self, m: Any, command: int, name: str) -> Callable[[Reply | None, str], None]:
        """The COMMAND_ACK of a loop request; a refusal's STATUSTEXT comes from the
        service's own event (mode and arming refusals)."""

        def done(r: Reply | None, why: str) -> None:
            if r is None:
                self.ack(m, command, M.MAV_RESULT_FAILED, f"{name}: {why}", M.MAV_SEVERITY_ERROR)
            elif r.accepted:
                self.ack(m, command, M.MAV_RESULT_ACCEPTED)
            else:
                self.ack(m, command, M.MAV_RESULT_DENIED)

        return done

    def _noting(self, armed: bool, then: Callable[[Reply | None, str], None]
                ) -> Callable[[Reply | None, str], None]:  # fmt: skip
        def done(r: Reply | None, why: str) -> None:
            if r is not None and r.accepted:
                self.armed_hint = (self.clock(), armed)
            then(r, why)

        return done

    def arm(self, m: Any | None, command: int = M.MAV_CMD_COMPONENT_ARM_DISARM) -> None:
        mode = self.arm_mode
        done = self._answer(m, command, "arm") if m is not None else self._quiet("arm")
        if not self.requests.submit(lambda i, d: Arm(i, d, mode), self._noting(True, done)):
            self._busy_or_text(m, command)

    def disarm(self, m: Any | None, command: int = M.MAV_CMD_COMPONENT_ARM_DISARM) -> None:
        done = self._answer(m, command, "disarm") if m is not None else self._quiet("disarm")
        if not self.requests.submit(lambda i, d: Disarm(i, d), self._noting(False, done)):
            self._busy_or_text(m, command)

    def _quiet(self, name: str) -> Callable[[Reply | None, str], None]:
        """A button's request: no ACK; a failure to run is a STATUSTEXT."""

        def done(r: Reply | None, why: str) -> None:
            if r is None:
                self.out.text(M.MAV_SEVERITY_ERROR, f"{name}: {why}")

        return done

    def _busy_or_text(self, m: Any | None, command: int) -> None:
        if m is not None:
            self._busy(m, command)
        else:
            self.out.text(M.MAV_SEVERITY_WARNING, "busy: too many commands waiting")

    def set_mode(self, m: Any | None, ack_cmd: int, custom: int) -> None:
        """ArduSub custom mode ``custom``: armed, a mode change; disarmed, the mode arming
        enters (ArduSub lets the pilot pick a mode before arming)."""
        mode = mode_from_custom(custom)
        if mode is None:
            why = mode_refusal(custom)
            if m is not None:
                self.ack(m, ack_cmd, M.MAV_RESULT_UNSUPPORTED, why)
            else:
                self.out.text(M.MAV_SEVERITY_WARNING, why)
            return
        answer = self._answer(m, ack_cmd, "set mode") if m is not None else self._quiet("mode")

        def done(r: Reply | None, why: str) -> None:
            if r is not None and r.selected:
                self.arm_mode = mode
                self.out.text(M.MAV_SEVERITY_INFO, f"{mode.name} selected: arming enters it")
            answer(r, why)

        if not self.requests.submit(lambda i, d: SetMode(i, d, mode), done):
            self._busy_or_text(m, ack_cmd)

    # ------------------------------------------------------------------ COMMAND_LONG/INT

    def on_command_long(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command(m, int(m.command), p)

    def on_command_int(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        self._command(m, int(m.command), p)

    def _command(self, m: Any, cmd: int, p: tuple[float, ...]) -> None:
        try:
            if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
                arm = one_of(p[0], "ARM_DISARM param1", (0.0, 1.0)) == 1.0
                one_of(p[1], "ARM_DISARM param2 (force)", (0.0, FORCE_MAGIC))  # checks apply
                (self.arm if arm else self.disarm)(m)
            elif cmd == M.MAV_CMD_DO_SET_MODE:
                base = integer(p[0], "DO_SET_MODE param1 (base mode)", 0, 255)
                custom = integer(p[1], "DO_SET_MODE param2 (custom mode)", 0, 2**32 - 1)
                self._base_then_custom(m, cmd, base, custom)
            elif cmd == M.MAV_CMD_NAV_LAND:  # ArduSub: SURFACE
                self.set_mode(m, cmd, 9)
            elif cmd == M.MAV_CMD_NAV_LOITER_UNLIM:  # ArduSub: POSHOLD
                self.set_mode(m, cmd, 16)
            elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
                msg_id = integer(p[0], "REQUEST_MESSAGE param1 (message id)", 0, 2**24 - 1)
                self._request_message(m, cmd, msg_id, p)
            elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                one_of(p[0], "REQUEST_AUTOPILOT_CAPABILITIES param1", (1.0,))
                self._request_message(m, cmd, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, p)
            elif cmd == M.MAV_CMD_GET_HOME_POSITION:
                self._request_message(m, cmd, M.MAVLINK_MSG_ID_HOME_POSITION, p)
            elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                msg_id = integer(p[0], "SET_MESSAGE_INTERVAL param1 (message id)", 0, 2**24 - 1)
                interval = finite(p[1], "SET_MESSAGE_INTERVAL param2 (interval, us)", -1.0, 1e8)
                why = self.schedule.set_interval(msg_id, interval, self.clock())
                if why is None:
                    self.ack(m, cmd, M.MAV_RESULT_ACCEPTED)
                elif self.schedule.knows(msg_id):
                    self.invalid("SET_MESSAGE_INTERVAL", why, m, cmd)
                else:
                    self.ack(m, cmd, M.MAV_RESULT_UNSUPPORTED, why)
            elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
                msg_id = integer(p[0], "GET_MESSAGE_INTERVAL param1 (message id)", 0, 2**24 - 1)
                us = self.schedule.interval_us(msg_id) if self.schedule.knows(msg_id) else 0
                self.ack(m, cmd, M.MAV_RESULT_ACCEPTED)
                self.out.send(self.mav.message_interval_encode(msg_id, us))
            else:
                self.ack(m, cmd, M.MAV_RESULT_UNSUPPORTED)
        except FieldError as exc:
            self.invalid(f"command {cmd}", str(exc), m, cmd)

    def _base_then_custom(self, m: Any, cmd: int, base: int, custom: int) -> None:
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.ack(m, cmd, M.MAV_RESULT_UNSUPPORTED,
                     "set mode: only custom (ArduSub) modes are supported")  # fmt: skip
            return
        self.set_mode(m, cmd, custom)

    def _request_message(self, m: Any, cmd: int, msg_id: int, p: tuple[float, ...]) -> None:
        if self.send_message(msg_id, m):
            return  # sent after its ACCEPTED (send_message acks)
        self.ack(m, cmd, M.MAV_RESULT_UNSUPPORTED)

    def on_set_mode(self, m: Any) -> None:
        if not self.for_us(m.target_system):
            return
        # ArduPilot answers SET_MODE with a COMMAND_ACK whose command is the message id (11)
        self._base_then_custom(m, M.MAVLINK_MSG_ID_SET_MODE, int(m.base_mode), int(m.custom_mode))

    # ------------------------------------------------------------------ targets

    def on_set_position_target_local_ned(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        what = "target"
        if m.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            why = f"frame {m.coordinate_frame} unsupported, use LOCAL_NED (1)"
            self.out.text(M.MAV_SEVERITY_WARNING, f"{what} refused: {why}")
            return
        tm = int(m.type_mask)
        mask = (
            not tm & M.POSITION_TARGET_TYPEMASK_X_IGNORE,
            not tm & M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
            not tm & M.POSITION_TARGET_TYPEMASK_Z_IGNORE,
            False,
            False,
            not tm & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE,
        )
        if not any(mask):
            self.out.text(M.MAV_SEVERITY_WARNING,
                          "target refused: no position or yaw (velocity targets unsupported)")
            return
        raw = (m.x, m.y, m.z, 0.0, 0.0, m.yaw)
        names = ("x", "y", "z", "roll", "pitch", "yaw")
        try:
            eta = tuple(
                finite(v, names[i], -TARGET_LIMIT_M, TARGET_LIMIT_M) if mask[i] else 0.0
                for i, v in enumerate(raw)
            )
        except FieldError as exc:
            self.invalid(what, str(exc))
            return

        def done(r: Reply | None, why: str) -> None:
            if r is None:
                self.out.text(M.MAV_SEVERITY_ERROR, f"target: {why}")
            elif not r.accepted:
                self.out.text(M.MAV_SEVERITY_WARNING, r.reason)

        if not self.requests.submit(lambda i, d: SetTarget(i, d, eta, mask), done):
            self.out.text(M.MAV_SEVERITY_WARNING, "target refused: busy, too many commands waiting")

    # ------------------------------------------------------------------ the pilot

    def on_manual_control(self, m: Any) -> None:
        if not self.for_us(m.target):
            return
        js = self.joystick
        presses = js.presses(int(m.buttons))
        pilot = js.pilot(
            m.x, m.y, m.z, m.r, getattr(m, "s", 0), getattr(m, "t", 0),
            getattr(m, "enabled_extensions", 0),
        )  # fmt: skip
        self._rc_until = -math.inf  # the joystick took over from an RC override
        self.requests.post(Pilot(pilot))
        for press in presses:
            self._button(press)

    def _button(self, press: Press) -> None:
        f = press.function
        if f is F.ARM_TOGGLE:
            (self.disarm if self.armed() else self.arm)(None)
        elif f is F.ARM:
            self.arm(None)
        elif f is F.DISARM:
            self.disarm(None)
        elif f in MODE_OF_BUTTON:
            self.set_mode(None, 0, MODE_OF_BUTTON[f])
        elif f is F.INPUT_HOLD_SET:
            text = self.joystick.hold(self.armed())
            if text:
                self.out.text(M.MAV_SEVERITY_INFO, text)
        elif f in (F.GAIN_TOGGLE, F.GAIN_INC, F.GAIN_DEC):
            self.out.text(M.MAV_SEVERITY_INFO, self.joystick.change_gain(f))
        else:
            self.out.text(M.MAV_SEVERITY_INFO,
                          f"button {press.button}: {f.name.lower()} not available on this "
                          "vehicle")  # fmt: skip

    def on_rc_channels_override(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        before = self.rc.invalid
        chans = (m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw, m.chan5_raw, m.chan6_raw)
        active = self.rc.update(chans)
        if self.rc.invalid > before:
            self.invalid("RC_CHANNELS_OVERRIDE", "a channel outside 800…2200 µs was ignored")
        now = self.clock()
        self._rc_until = now + self.cfg.rc_override_timeout_s if active else -math.inf
        self._rc_sent = now
        self.requests.post(Pilot(self.rc.pilot()))

    def tick(self, now: float) -> None:
        """Keep an RC override in force until its timeout (repeated to the loop)."""
        if now < self._rc_until and now - self._rc_sent >= RC_REPEAT_S:
            self._rc_sent = now
            self.requests.post(Pilot(self.rc.pilot()))

    # ------------------------------------------------------------------ data streams

    def on_request_data_stream(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        sid = int(m.req_stream_id)
        if sid != M.MAV_DATA_STREAM_ALL and sid not in STREAM_GROUPS:
            self.invalid("REQUEST_DATA_STREAM", f"stream {sid} is not one this vehicle has")
            return
        if m.start_stop not in (0, 1):
            self.invalid("REQUEST_DATA_STREAM", f"start_stop {m.start_stop} (0 or 1)")
            return
        rate = float(m.req_message_rate) if m.start_stop == 1 else 0.0
        changed = self.schedule.set_stream(sid, rate, self.clock())
        if changed:
            log.info("MAVLink: data stream %s at %g Hz: %s",
                     STREAM_GROUPS.get(sid, "ALL"), rate, ", ".join(changed))  # fmt: skip

    def on_setup_signing(self, m: Any) -> None:
        self.out.text(M.MAV_SEVERITY_WARNING,
                      "SETUP_SIGNING ignored: the key comes from the vehicle's config")  # fmt: skip
