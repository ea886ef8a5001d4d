"""The ground-station bridge proper: the link, signing, telemetry, commands, parameters,
missions, FTP and the GCS heartbeat watch, composed; on its own side of the boundary.

:class:`GcsCore` runs in its own process (:func:`run_core_process`, the default) or in a
thread of the service's process, and talks to the control loop only through the
boundary of :mod:`controller.gcs.channel`: it reads the shared snapshot, sends requests,
receives replies and events. One loop (:meth:`GcsCore.run`) waits on the link's socket
and the pipe, handles what came in (each datagram charged to its source's budget before
it is parsed: :mod:`controller.gcs.link`), then sends what is due. Its work per second
is bounded by those budgets, the paced parameter list and the telemetry rates; nothing
it does can make the loop wait.
"""

from __future__ import annotations

import logging
import math
import os
import select
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks MAVLink 2 from this variable

import contextlib

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.config.gcs import MavlinkConfig
from controller.gcs.channel import (
    BridgeCounters,
    Event,
    GcsState,
    LoopInfo,
    Ready,
    Reply,
    ReportFailsafe,
    StartFailed,
    StatusBlock,
)
from controller.gcs.codec import Origin, TelemetryEncoder, autopilot_version
from controller.gcs.commands import CommandHandler
from controller.gcs.context import LoopRequests, Outbox
from controller.gcs.ftp import asks_for_parameters, ftp_reply
from controller.gcs.joystick import Joystick, JoystickGain
from controller.gcs.link import LinkError, StreamLink, UdpLink, open_link
from controller.gcs.missions import MissionHandler
from controller.gcs.param_server import ParamServer
from controller.gcs.params import ParamSpec, ParamTable, vehicle_params
from controller.gcs.signing import SigningPolicy
from controller.gcs.snapshot import SharedSnapshot, Snapshot
from controller.gcs.telemetry import PERIODIC, Schedule
from controller.gcs.tlog import TlogWriter

__all__ = ["COMMAND_TYPES", "CoreSetup", "GcsCore", "run_core_process"]

log = logging.getLogger("rov.gcs")
M = mavlink2

#: The bridge wakes at least this often (answers, GCS watch, budgets), s.
IO_POLL_S = 0.01
#: Datagrams read per wake-up at most (those over budget cost a recvfrom each).
RX_PER_WAKE = 512
#: Messages from the loop's side handled per wake-up at most.
PORT_PER_WAKE = 256
#: Security notices (rejected packets) at most this often, s.
SECURITY_NOTICE_PERIOD_S = 5.0
#: Silent peers are looked for this often, s.
PEER_EXPIRY_PERIOD_S = 0.02
#: The tlog is flushed this often, s.
TLOG_FLUSH_S = 1.0

#: Messages only the configured ground station (``gcs_system_id``) may send: from any
#: other system they are counted and ignored. HEARTBEAT and TIMESYNC are answered (or
#: watched) from the GCS only too, but are not counted as foreign commands.
COMMAND_TYPES = frozenset(
    {
        "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE",
        "SET_POSITION_TARGET_LOCAL_NED", "PARAM_SET", "PARAM_REQUEST_LIST",
        "PARAM_REQUEST_READ", "SETUP_SIGNING", "REQUEST_DATA_STREAM", "MISSION_REQUEST_LIST",
        "MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_REQUEST", "MISSION_REQUEST_INT",
        "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_SET_CURRENT", "FILE_TRANSFER_PROTOCOL",
    }
)  # fmt: skip

#: Messages sent only while the loop's snapshot is fresh (they describe its state).
_STATE = frozenset({
    M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_SCALED_PRESSURE,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    M.MAVLINK_MSG_ID_ALTITUDE, M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
    M.MAVLINK_MSG_ID_BATTERY_STATUS,
})  # fmt: skip


@dataclass(frozen=True)
class CoreSetup:
    """Everything the bridge needs to know of the vehicle (plain data: picklable)."""

    cfg: MavlinkConfig
    n_thrusters: int
    max_rps: tuple[float, ...]  # each thruster's full forward speed (rev/s)
    min_rps: tuple[float, ...]  # full reverse (rev/s, negative)
    law_signals: tuple[str, ...]  # the law signals the active law has
    gains: tuple[ParamSpec, ...]
    gain_values: tuple[tuple[str, float], ...]
    key: bytes | None  # the 32-byte signing key, None without signing
    version: tuple[int, int, int] = (0, 0, 0)
    log_level: int = logging.INFO


class _LinkFile:
    """pymavlink's ``file`` for sending: the link and the tlog."""

    def __init__(self, core: GcsCore) -> None:
        self.core = core

    def write(self, buf: bytes | bytearray) -> None:
        core = self.core
        failed = core.link.send(bytes(buf))
        if failed:
            core.counters.send_errors += failed
        if core.tlog is not None:
            core.tlog.write(core.unix_clock(), buf)


class GcsCore:
    """The bridge (see the module docstring).

    Args:
        setup: the vehicle as the bridge knows it.
        shared: the snapshot the loop's hook writes.
        conn: the bridge's end of the pipe to the loop's side.
        status: where the counters are published.
        clock: monotonic clock (s): schedule, timeouts, budgets, snapshot age.
        unix_clock: wall clock (s since 1970): signing, SYSTEM_TIME, the tlog.
    """

    def __init__(
        self,
        setup: CoreSetup,
        shared: SharedSnapshot,
        conn: Connection,
        status: StatusBlock,
        clock: Callable[[], float] = time.monotonic,
        unix_clock: Callable[[], float] = time.time,
    ) -> None:
        self.setup = setup
        self.cfg = setup.cfg
        self.shared = shared
        self.conn = conn
        self.status = status
        self.clock = clock
        self.unix_clock = unix_clock
        self.counters = BridgeCounters()
        self.snap = Snapshot(setup.n_thrusters)
        self.link: UdpLink | StreamLink
        self.tlog: TlogWriter | None = None
        self.signing = SigningPolicy(setup.key, unix_clock) if setup.key is not None else None
        self.load_permille = 0
        self._gcs_seen = False
        self._gcs_last = -math.inf
        self._gcs_lost = False
        self._stale_reported = False
        self._noticed = (0, 0, 0, 0, 0)
        self._notice_t = -math.inf
        self._status_t = -math.inf
        self._flush_t = -math.inf
        self._opened = False

    # ------------------------------------------------------------------ opening

    def open(self) -> Ready:
        """Open the link and build the handlers. Raises :class:`LinkError`."""
        cfg = self.cfg
        now = self.clock()

        def pymavlink_open(address: str) -> Any:
            conn = mavutil.mavlink_connection(address, source_system=cfg.source_system,
                                              source_component=cfg.source_component,
                                              dialect="ardupilotmega")  # fmt: skip
            return conn

        self.link = open_link(
            cfg.address, max_peers=cfg.max_peers, peer_timeout_s=cfg.peer_timeout_s,
            peer_rate=cfg.peer_rate_per_s, peer_burst=max(20.0, cfg.peer_rate_per_s / 5.0),
            crowd_rate=cfg.crowd_rate_per_s, crowd_burst=max(10.0, cfg.crowd_rate_per_s / 5.0),
            now=now, pymavlink_open=pymavlink_open,
        )  # fmt: skip
        if cfg.tlog:
            try:
                self.tlog = TlogWriter(cfg.tlog, int(cfg.tlog_max_MiB * 2**20))
            except OSError as exc:
                self.link.close()
                raise LinkError(f"cannot write the tlog {cfg.tlog}: {exc.strerror or exc}"
                                ) from None  # fmt: skip
        # one MAVLink object sends (and signs), another parses (and checks signatures)
        self.mav = mavlink2.MAVLink(_LinkFile(self), cfg.source_system, cfg.source_component)
        self.parser = mavlink2.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        if self.signing is not None:
            for obj in (self.mav, self.parser):
                obj.signing.secret_key = self.signing.key
                obj.signing.link_id = 0
                obj.signing.allow_unsigned_callback = None
            self.mav.signing.sign_outgoing = True
            # pymavlink records a stream's timestamp before it checks the signature, and
            # lets one stream's future timestamp move every other's: ours does neither
            self.parser.check_signature = self.signing.check
        self.out = Outbox(self.mav, self.counters)
        if self.signing is not None:
            policy, sg = self.signing, self.mav.signing

            def stamp() -> None:
                sg.timestamp = policy.next_timestamp()

            self.out.before_send = stamp
        self.requests = LoopRequests(self.conn, self.clock, cfg.command_timeout_s, self.counters)
        s = self.setup
        self.encoder = TelemetryEncoder(
            self.mav, s.max_rps, s.min_rps, cfg.named_value_dofs, s.law_signals,
            Origin(cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_alt_m),
        )  # fmt: skip
        defaults = {p.msg_id: getattr(cfg, p.rate_key) for p in PERIODIC if p.rate_key}
        self.schedule = Schedule(defaults, now)
        self.params = ParamTable(vehicle_params(cfg, s.gains), dict(s.gain_values))
        self.joystick = Joystick(cfg.buttons, cfg.shift_buttons, self._joystick_gain())
        self.commands = CommandHandler(
            cfg, self.out, self.requests, self.counters, self.schedule, self.send_message,
            self._armed, self.joystick, self.clock,
        )  # fmt: skip
        self.param_server = ParamServer(self.params, self.out, self.requests,
                                        self.commands.for_us, self._on_param_change,
                                        cfg.param_rate_per_s, now)  # fmt: skip
        self.missions = MissionHandler(self.out, self.commands.for_us)
        c, p, mi = self.commands, self.param_server, self.missions
        self._dispatch: dict[str, Callable[[Any], None]] = {
            "COMMAND_LONG": c.on_command_long, "COMMAND_INT": c.on_command_int,
            "SET_MODE": c.on_set_mode, "MANUAL_CONTROL": c.on_manual_control,
            "RC_CHANNELS_OVERRIDE": c.on_rc_channels_override,
            "SET_POSITION_TARGET_LOCAL_NED": c.on_set_position_target_local_ned,
            "SETUP_SIGNING": c.on_setup_signing, "REQUEST_DATA_STREAM": c.on_request_data_stream,
            "PARAM_REQUEST_LIST": p.on_request_list, "PARAM_REQUEST_READ": p.on_request_read,
            "PARAM_SET": p.on_set, "MISSION_REQUEST_LIST": mi.on_request_list,
            "MISSION_COUNT": mi.on_count, "MISSION_CLEAR_ALL": mi.on_clear_all,
            "MISSION_REQUEST": mi.on_request, "MISSION_REQUEST_INT": mi.on_request,
            "MISSION_ITEM": mi.on_item, "MISSION_ITEM_INT": mi.on_item,
            "MISSION_SET_CURRENT": mi.on_set_current,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }  # fmt: skip
        self._senders: dict[int, Callable[[float], list[Any]]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_ATTITUDE: self._state(self.encoder.attitude),
            M.MAVLINK_MSG_ID_SCALED_PRESSURE: self._state(self.encoder.scaled_pressure),
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._state(self.encoder.local_position),
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._state(self.encoder.global_position),
            M.MAVLINK_MSG_ID_ALTITUDE: self._state(self.encoder.altitude),
            M.MAVLINK_MSG_ID_VFR_HUD: self._state(self.encoder.vfr_hud),
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._state(self.encoder.servo_output),
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._state(
                self.encoder.position_target),
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._named_values,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._state(self.encoder.battery_status),
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }  # fmt: skip
        self._opened = True
        local = self.link.local_address
        return Ready(local[0], local[1]) if local is not None else Ready("", 0)

    def _armed(self) -> bool:
        """Armed, as the latest snapshot says, unless an arm/disarm was accepted since."""
        hint = self.commands.armed_hint
        if hint is not None and (not self.snap.filled or self.snap.mono < hint[0]):
            return hint[1]
        return self.snap.filled and self.snap.armed

    def _joystick_gain(self) -> JoystickGain:
        p = self.params
        return JoystickGain(p.value("JS_GAIN_DEFAULT"), p.value("JS_GAIN_MAX"),
                            p.value("JS_GAIN_MIN"), p.int_value("JS_GAIN_STEPS"))  # fmt: skip

    def _on_param_change(self, name: str) -> None:
        """A LOCAL parameter changed: the joystick reads its own from the table."""
        js, p = self.joystick, self.params
        if name.startswith("BTN") and name.endswith("SFUNCTION"):
            js.sfunctions[int(name[3:-10])] = p.int_value(name)
        elif name.startswith("BTN") and name.endswith("FUNCTION"):
            js.functions[int(name[3:-9])] = p.int_value(name)
        elif name.startswith("JS_GAIN"):
            js.gain_cfg = self._joystick_gain()
            if name == "JS_GAIN_DEFAULT":
                js.gain = js.gain_cfg.initial()

    # ------------------------------------------------------------------ status

    @property
    def gcs_connected(self) -> bool:
        return self._gcs_seen and not self._gcs_lost

    def publish_status(self, now: float) -> None:
        c = self.counters
        c.rx_dropped = self.link.dropped
        c.peers_refused = self.link.refused
        if self.tlog is not None:
            c.tlog_dropped = self.tlog.dropped
        if self.signing is not None:
            c.rejected_wrong_key = self.signing.stats.wrong_key
            c.rejected_replay = self.signing.stats.replay
        local = self.link.local_address
        self.status.publish(c, self.gcs_connected, local[1] if local else 0,
                            int(now * 1000.0), len(self.link.peers))  # fmt: skip

    # ------------------------------------------------------------------ the loop

    def run(self, stop: Any) -> None:
        """Serve until ``stop`` (a threading or multiprocessing Event) is set; then one
        last HEARTBEAT says POWEROFF."""
        if not self._opened:
            raise RuntimeError("GcsCore.open() first")
        fds = [self.link.fileno(), self.conn.fileno()]
        link_fd = fds[0]
        errors = 0
        while not stop.is_set():
            try:
                now = self.clock()
                timeout = min(max(self.schedule.next_due() - now, 0.0), IO_POLL_S)
                if self.param_server.sending:
                    timeout = min(timeout, 0.002)
                try:
                    readable, _, _ = select.select(fds, [], [], timeout)
                except InterruptedError:
                    readable = []
                now = self.clock()
                if link_fd in readable:
                    self._receive(now)
                    self.publish_status(now)  # the counts of what was just handled
                if self.conn.fileno() in readable:
                    self._drain_port()
                self.tick(self.clock())
                errors = 0
            except (EOFError, BrokenPipeError):
                log.error("MAVLink: the control service's side closed the pipe: stopping")
                break
            except Exception:  # the link must outlive any one bad message
                errors += 1
                if errors <= 3 or errors % 1000 == 0:
                    log.exception("MAVLink bridge: unexpected error (%d in a row)", errors)
        self.shutdown()

    def shutdown(self) -> None:
        with contextlib.suppress(Exception):
            self.out.send(self._heartbeat_msg(poweroff=True))
        self.publish_status(self.clock())
        if self.tlog is not None:
            self.tlog.close()
        self.link.close()

    def tick(self, now: float) -> None:
        """Everything but receiving: snapshot, answers' timeouts, the GCS watch, texts,
        telemetry, the parameter list, the RC override, status."""
        if not self.shared.read_into(self.snap):
            self.counters.snapshot_misses += 1
        self.requests.expire(now)
        self._watch_gcs(now)
        self.commands.tick(now)
        self.out.flush_texts()
        self._security_notice(now)
        for msg_id in self.schedule.due(now):
            for msg in self._senders[msg_id](now):
                self.out.send(msg)
        self.param_server.tick(now)
        if now - self._status_t >= PEER_EXPIRY_PERIOD_S:
            self._status_t = now
            self.link.expire(now)
        self.publish_status(now)  # every wake-up: a reader sees the counters of what it saw
        if self.tlog is not None and now - self._flush_t >= TLOG_FLUSH_S:
            self._flush_t = now
            self.tlog.flush()

    # ------------------------------------------------------------------ the loop's side

    def _drain_port(self) -> None:
        for _ in range(PORT_PER_WAKE):
            if not self.conn.poll():
                return
            msg = self.conn.recv()
            if isinstance(msg, Reply):
                self.requests.on_reply(msg)
            elif isinstance(msg, Event):
                self.out.text(msg.severity, msg.text)
            elif isinstance(msg, LoopInfo):
                self.load_permille = msg.load_permille

    # ------------------------------------------------------------------ receiving

    def _receive(self, now: float) -> None:
        link = self.link
        parser = self.parser
        for dg in link.receive(now, RX_PER_WAKE):
            try:
                msgs = parser.parse_buffer(dg.data) or []
            except Exception:
                self.counters.bad_packets += 1
                msgs = []
            if link.datagrams and len(parser.buf) - parser.buf_index > 0:
                # UDP carries whole packets: a datagram that left a partial packet in the
                # parser must not be completed by the next datagram's bytes
                parser.buf = bytearray()
                parser.buf_index = 0
                parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
                parser.have_prefix_error = False
                self.counters.bad_packets += 1
            for m in msgs:
                try:
                    self._handle(m, dg.source, now)
                except Exception:
                    self.counters.bad_packets += 1
                    log.exception("MAVLink: handling %s failed", m.get_type())

    def _handle(self, m: Any, source: tuple[str, int], now: float) -> None:
        typ = m.get_type()
        c = self.counters
        if typ == "BAD_DATA":
            if "signature" in str(getattr(m, "reason", "")):
                data = bytes(m.data)
                signed = len(data) > 2 and data[0] == 0xFD and data[2] & 0x01
                if not signed:
                    c.rejected_unsigned += 1  # signed ones were counted by the policy
            else:
                c.bad_packets += 1
            return
        if typ == "UNKNOWN" or m.get_msgId() < 0:
            return
        if self.signing is not None and not m.get_signed():
            c.rejected_unsigned += 1  # cannot happen with pymavlink's checks; never act on it
            return
        if not self.link.note_valid(source, now):
            return  # the peer table is full: neither a destination nor acted on
        if self.tlog is not None:
            self.tlog.write(self.unix_clock(), m.get_msgbuf())
        c.rx_messages += 1
        if m.get_srcSystem() != self.cfg.gcs_system_id:
            if typ in COMMAND_TYPES:
                c.ignored_foreign += 1
            return
        if typ == "HEARTBEAT":
            self._on_gcs_heartbeat(now)
            return
        if typ == "TIMESYNC":
            if int(m.tc1) == 0:  # a request: answer with our time (ns), echo theirs
                self.out.send(self.mav.timesync_encode(int(now * 1e9), int(m.ts1)))
            return
        handler = self._dispatch.get(typ)
        if handler is None:
            return
        if not self.cfg.accepts_commands:
            c.rejected_unsigned += 1
            return
        handler(m)

    def _on_ftp(self, m: Any) -> None:
        if not self.commands.for_us(m.target_system, m.target_component):
            return
        reply = ftp_reply(m.payload)
        if reply is None:
            self.commands.invalid("FILE_TRANSFER_PROTOCOL", "payload shorter than its header")
            return
        self.out.send(self.mav.file_transfer_protocol_encode(
            0, m.get_srcSystem(), m.get_srcComponent(), list(reply)))  # fmt: skip
        if asks_for_parameters(m.payload):  # what it wanted: the list, without FTP
            self.param_server.send_list()

    # ------------------------------------------------------------------ telemetry

    def _fresh(self, now: float) -> bool:
        s = self.snap
        return s.filled and now - s.mono <= self.cfg.stale_after_s

    def _heartbeat_msg(self, poweroff: bool = False) -> Any:
        snap = self.snap if self.snap.filled else None
        msg = self.encoder.heartbeat(snap, self._fresh(self.clock()), self.commands.arm_mode)
        if poweroff:
            msg.system_status = M.MAV_STATE_POWEROFF
        return msg

    def _heartbeat(self, now: float) -> list[Any]:
        snap = self.snap
        fresh = self._fresh(now)
        if snap.filled and not fresh and not self._stale_reported:
            self._stale_reported = True
            age = now - snap.mono
            log.error("MAVLink: no control cycle for %.2f s: reporting EMERGENCY", age)
            self.out.text(M.MAV_SEVERITY_EMERGENCY,
                          f"control loop stalled: no cycle for {age:.1f} s")  # fmt: skip
        elif fresh and self._stale_reported:
            self._stale_reported = False
            self.out.text(M.MAV_SEVERITY_NOTICE, "control loop running again")
        return [self._heartbeat_msg()]

    def _sys_status(self, now: float) -> list[Any]:
        if not self.snap.filled:
            return []
        c = self.counters
        if self.signing is not None:
            c.rejected_wrong_key = self.signing.stats.wrong_key
            c.rejected_replay = self.signing.stats.replay
        errors = (c.rejected + c.bad_packets, c.rejected_unsigned, c.rejected_wrong_key,
                  c.rejected_replay, c.ignored_foreign)  # fmt: skip
        return [self.encoder.sys_status(self.snap, self._fresh(now), self.load_permille, errors)]

    def _state(self, encode: Callable[[Snapshot], Any]) -> Callable[[float], list[Any]]:
        def send(now: float) -> list[Any]:
            if not self._fresh(now):
                return []  # stale state is not shown as current (HEARTBEAT says why)
            out = encode(self.snap)
            if out is None:
                return []
            return out if isinstance(out, list) else [out]

        return send

    def _named_values(self, now: float) -> list[Any]:
        if not self._fresh(now):
            return []
        js = self.joystick
        extra = ((b"PilotGain", js.gain), (b"InputHold", 1.0 if js.input_hold else 0.0))
        return self.encoder.named_values(self.snap) + self.encoder.extra_named(self.snap, extra)

    def _system_time(self, now: float) -> list[Any]:
        return [self.encoder.system_time(self.snap, self.unix_clock())]

    def _home(self, now: float) -> list[Any]:
        return [self.encoder.home_position(self.unix_clock())]

    def _autopilot_version(self, now: float) -> list[Any]:
        return [autopilot_version(self.mav, self.setup.version)]

    def send_message(self, msg_id: int, m: Any) -> bool:
        """REQUEST_MESSAGE: ACCEPTED and the message, FAILED when there is no valid state
        to send it from; False for a message this vehicle does not send."""
        sender = self._senders.get(msg_id)
        if sender is None:
            return False
        now = self.clock()
        msgs = sender(now)
        cmd = int(m.command)
        if not msgs:
            why = "no valid state to send it from" if msg_id in _STATE else "not available"
            self.commands.ack(m, cmd, M.MAV_RESULT_FAILED, f"message {msg_id}: {why}")
            return True
        self.commands.ack(m, cmd, M.MAV_RESULT_ACCEPTED)
        for msg in msgs:
            self.out.send(msg)
        return True

    # ------------------------------------------------------------------ GCS watch

    def _on_gcs_heartbeat(self, now: float) -> None:
        self._gcs_last = now
        gcs = self.cfg.gcs_system_id
        if not self._gcs_seen:
            self._gcs_seen = True
            log.info("MAVLink: GCS %d connected", gcs)
            self.out.text(M.MAV_SEVERITY_INFO, f"GCS {gcs} connected")
            self.requests.post(GcsState(True))
        if self._gcs_lost:
            self._gcs_lost = False
            log.warning("MAVLink: GCS %d heartbeat back", gcs)
            self.requests.post(ReportFailsafe(False))
            self.requests.post(GcsState(True))

    def _watch_gcs(self, now: float) -> None:
        """No heartbeat from the GCS for ``gcs_timeout_s``: the service's gcs_link failsafe,
        whose action ``[failsafe.actions] gcs_link`` chooses (armed only)."""
        if not self._gcs_seen or self._gcs_lost or not self.cfg.accepts_commands:
            return
        silence = now - self._gcs_last
        if silence <= self.cfg.gcs_timeout_s:
            return
        self._gcs_lost = True
        self.counters.gcs_losses += 1
        detail = f"no heartbeat from GCS {self.cfg.gcs_system_id} for {silence:.1f} s"
        log.error("MAVLink: %s", detail)
        self.requests.post(GcsState(False))
        self.requests.post(ReportFailsafe(True, detail))

    def _security_notice(self, now: float) -> None:
        c = self.counters
        if self.signing is not None:
            c.rejected_wrong_key = self.signing.stats.wrong_key
            c.rejected_replay = self.signing.stats.replay
        counts = (c.rejected_unsigned, c.rejected_wrong_key, c.rejected_replay,
                  c.ignored_foreign, self.link.dropped)  # fmt: skip
        if counts == self._noticed or now - self._notice_t < SECURITY_NOTICE_PERIOD_S:
            return
        d = [a - b for a, b in zip(counts, self._noticed, strict=True)]
        self._noticed = counts
        self._notice_t = now
        names = ("unsigned", "wrong-key", "replayed", "foreign-system", "over-budget")
        parts = [f"{n} {what}" for n, what in zip(d, names, strict=True) if n]
        if parts:
            text = "rejected packets: " + ", ".join(parts)
            log.warning("MAVLink: %s", text)
            self.out.text(M.MAV_SEVERITY_WARNING, text)


# --------------------------------------------------------------------------- process


def run_core_process(
    setup: CoreSetup,
    snapshot_handle: Any,
    conn: Connection,
    status_name: str,
    stop: Any,
) -> None:
    """The bridge process (multiprocessing ``spawn`` target): open, say Ready (or
    StartFailed), serve until ``stop``. Runs niced (``process_nice``) so that the
    control loop's process wins the CPU when both want it."""
    logging.basicConfig(level=setup.log_level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")  # fmt: skip
    with contextlib.suppress(AttributeError, OSError):
        os.nice(setup.cfg.process_nice)
    shared = SharedSnapshot.attach(snapshot_handle)
    status = StatusBlock.attach(status_name)
    core = GcsCore(setup, shared, conn, status)
    try:
        ready = core.open()
    except LinkError as exc:
        conn.send(StartFailed(str(exc)))
        shared.close()
        status.close()
        return
    conn.send(ready)
    try:
        core.run(stop)
    finally:
        shared.close()
        status.close()


def run_core_thread(core: GcsCore, stop: threading.Event) -> None:
    """The bridge in a thread (``separate_process = false``)."""
    core.run(stop)
