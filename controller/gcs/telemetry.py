"""Which telemetry message is due when: the bridge's schedule, pure (time passed in).

Each periodic message has an interval: its ``[mavlink]`` rate by default, changed by a
ground station as ArduPilot lets it:

* ``REQUEST_DATA_STREAM`` sets every message of one of ArduPilot's stream groups (the
  ``SRn_*`` groups of ArduSub/GCS_Mavlink.cpp, :data:`STREAM_GROUPS`) to a rate, 0 or
  ``start_stop`` 0 stops them; ``MAV_DATA_STREAM_ALL`` sets every group;
* ``MAV_CMD_SET_MESSAGE_INTERVAL`` sets one message (µs; −1 off, 0 back to the default);
  ``MAV_CMD_GET_MESSAGE_INTERVAL`` reads it.

Rates are bounded per message (:attr:`Periodic.max_hz`); HEARTBEAT cannot be turned off.
A message whose time has come is sent once even if the bridge woke late: no bursts to
catch up, the next one is one interval later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = [
    "PERIODIC",
    "STREAM_GROUPS",
    "Periodic",
    "Schedule",
    "periodic",
]

M = mavlink2


@dataclass(frozen=True)
class Periodic:
    """A message the bridge can send periodically.

    ``rate_key``: the ``[mavlink]`` field with its default rate (Hz), or None for a
    message sent on request only (default off). ``group``: its ArduPilot stream group
    (MAV_DATA_STREAM), or None.
    """

    msg_id: int
    name: str
    rate_key: str | None
    group: int | None
    max_hz: float
    min_hz: float = 0.0  # > 0: cannot be turned off (HEARTBEAT)


#: ArduSub's stream groups (ArduSub/GCS_Mavlink.cpp STREAM_*_msgs), restricted to what we
#: send; ALTITUDE and POSITION_TARGET_LOCAL_NED are not in ArduSub's lists: they go with
#: the position and the controller status.
STREAM_GROUPS: dict[int, str] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: "RAW_SENSORS",  # SCALED_PRESSURE
    M.MAV_DATA_STREAM_EXTENDED_STATUS: "EXTENDED_STATUS",  # SYS_STATUS, NAMED_VALUE_FLOAT
    M.MAV_DATA_STREAM_RC_CHANNELS: "RC_CHANNELS",  # SERVO_OUTPUT_RAW
    M.MAV_DATA_STREAM_POSITION: "POSITION",  # GLOBAL_POSITION_INT, LOCAL_POSITION_NED
    M.MAV_DATA_STREAM_EXTRA1: "EXTRA1",  # ATTITUDE
    M.MAV_DATA_STREAM_EXTRA2: "EXTRA2",  # VFR_HUD
    M.MAV_DATA_STREAM_EXTRA3: "EXTRA3",  # SYSTEM_TIME, BATTERY_STATUS
}

#: Every message the schedule knows, in the order they are sent when due together.
PERIODIC: tuple[Periodic, ...] = (
    Periodic(M.MAVLINK_MSG_ID_HEARTBEAT, "HEARTBEAT", "heartbeat_hz", None, 10.0, 0.2),
    Periodic(M.MAVLINK_MSG_ID_SYS_STATUS, "SYS_STATUS", "sys_status_hz",
             M.MAV_DATA_STREAM_EXTENDED_STATUS, 10.0),
    Periodic(M.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE", "attitude_hz", M.MAV_DATA_STREAM_EXTRA1,
             50.0),
    Periodic(M.MAVLINK_MSG_ID_SCALED_PRESSURE, "SCALED_PRESSURE", "scaled_pressure_hz",
             M.MAV_DATA_STREAM_RAW_SENSORS, 50.0),
    Periodic(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED", "local_position_hz",
             M.MAV_DATA_STREAM_POSITION, 50.0),
    Periodic(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "GLOBAL_POSITION_INT",
             "global_position_hz", M.MAV_DATA_STREAM_POSITION, 50.0),
    Periodic(M.MAVLINK_MSG_ID_ALTITUDE, "ALTITUDE", "altitude_hz", M.MAV_DATA_STREAM_POSITION,
             50.0),
    Periodic(M.MAVLINK_MSG_ID_VFR_HUD, "VFR_HUD", "vfr_hud_hz", M.MAV_DATA_STREAM_EXTRA2,
             50.0),
    Periodic(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, "SERVO_OUTPUT_RAW", "servo_output_hz",
             M.MAV_DATA_STREAM_RC_CHANNELS, 50.0),
    Periodic(M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, "POSITION_TARGET_LOCAL_NED",
             "position_target_hz", M.MAV_DATA_STREAM_EXTENDED_STATUS, 50.0),
    Periodic(M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, "NAMED_VALUE_FLOAT", "named_value_hz",
             M.MAV_DATA_STREAM_EXTENDED_STATUS, 20.0),
    Periodic(M.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME", "system_time_hz",
             M.MAV_DATA_STREAM_EXTRA3, 10.0),
    Periodic(M.MAVLINK_MSG_ID_BATTERY_STATUS, "BATTERY_STATUS", "battery_hz",
             M.MAV_DATA_STREAM_EXTRA3, 10.0),
    Periodic(M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION", None, None, 10.0),
)  # fmt: skip
_BY_ID = {p.msg_id: p for p in PERIODIC}


class _Entry:
    __slots__ = ("default_s", "interval_s", "next_t", "sent", "spec")

    def __init__(self, spec: Periodic, default_s: float, now: float) -> None:
        self.spec = spec
        self.default_s = default_s
        self.interval_s = default_s
        self.next_t = now
        self.sent = 0


class Schedule:
    """The interval of every periodic message and when each is due next.

    Args:
        defaults_hz: the default rate of each message id (Hz; 0: off by default).
        now: the schedule's start (s, the bridge's clock).
    """

    def __init__(self, defaults_hz: dict[int, float], now: float) -> None:
        self._e: dict[int, _Entry] = {}
        for p in PERIODIC:
            hz = float(defaults_hz.get(p.msg_id, 0.0))
            hz = min(hz, p.max_hz)
            self._e[p.msg_id] = _Entry(p, 1.0 / hz if hz > 0.0 else math.inf, now)

    def knows(self, msg_id: int) -> bool:
        return msg_id in self._e

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: µs, −1 when off (0 is not used: never 'unknown')."""
        s = self._e[msg_id].interval_s
        return -1 if math.isinf(s) else round(s * 1e6)

    def rate_hz(self, msg_id: int) -> float:
        s = self._e[msg_id].interval_s
        return 0.0 if math.isinf(s) else 1.0 / s

    def sent(self, msg_id: int) -> int:
        return self._e[msg_id].sent

    def _set(self, e: _Entry, interval_s: float, now: float) -> None:
        if interval_s == e.interval_s:
            return  # a ground station repeating its request: no reset, no extra send
        e.interval_s = interval_s
        if not math.isinf(interval_s):
            e.next_t = min(e.next_t, now + interval_s) if math.isfinite(e.next_t) else now

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> str | None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: why it is refused, or None (applied).

        ``interval_us``: −1 off, 0 the default, else the interval (µs).
        """
        e = self._e.get(msg_id)
        if e is None:
            return f"message {msg_id} is not one this vehicle sends"
        spec = e.spec
        if interval_us == -1:
            if spec.min_hz > 0.0:
                return f"{spec.name} cannot be turned off"
            self._set(e, math.inf, now)
            return None
        if interval_us == 0:
            self._set(e, e.default_s, now)
            return None
        if interval_us < 0:
            return f"interval {interval_us:g} µs: use -1 (off), 0 (default) or > 0"
        hz = 1e6 / interval_us
        if hz > spec.max_hz * (1 + 1e-9):
            return f"{spec.name} at most {spec.max_hz:g} Hz ({1e6 / spec.max_hz:.0f} µs)"
        if spec.min_hz > 0.0 and hz < spec.min_hz:
            return f"{spec.name} at least {spec.min_hz:g} Hz"
        self._set(e, interval_us / 1e6, now)
        return None

    def set_stream(self, stream_id: int, rate_hz: float, now: float) -> list[str]:
        """REQUEST_DATA_STREAM: every message of the group (all for MAV_DATA_STREAM_ALL) at
        ``rate_hz`` (0 stops them), each bounded by its own maximum; the names changed."""
        groups = (
            set(STREAM_GROUPS) if stream_id == M.MAV_DATA_STREAM_ALL else {stream_id}
        )
        changed = []
        for e in self._e.values():
            if e.spec.group not in groups:
                continue
            hz = min(max(rate_hz, 0.0), e.spec.max_hz)
            interval = 1.0 / hz if hz > 0.0 else math.inf
            if interval != e.interval_s:
                changed.append(e.spec.name)
            self._set(e, interval, now)
        return changed

    def due(self, now: float) -> list[int]:
        """The message ids due at ``now`` (each advanced by its interval, no bursts)."""
        out = []
        for msg_id, e in self._e.items():
            if now >= e.next_t and not math.isinf(e.interval_s):
                e.next_t += e.interval_s
                if e.next_t <= now:  # woke late: keep the rate, do not catch up
                    e.next_t = now + e.interval_s
                e.sent += 1
                out.append(msg_id)
        return out

    def next_due(self) -> float:
        """The earliest time a message is due (s; inf when none is on)."""
        return min(
            (e.next_t for e in self._e.values() if not math.isinf(e.interval_s)),
            default=math.inf,
        )


def periodic(msg_id: int) -> Periodic | None:
    return _BY_ID.get(msg_id)
