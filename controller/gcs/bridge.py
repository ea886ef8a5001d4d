"""MAVLink 2 bridge between the control service and a ground station (QGC, MAVProxy).

The service looks like an ArduSub vehicle where the conventions fit (docs/mavlink.md):
MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA, ArduSub custom modes, MANUAL_CONTROL
axes, a GCS heartbeat failsafe, MAVLink 2 signing.

Threads: the loop's thread only runs :meth:`MavlinkBridge._on_cycle` (a cycle hook that
copies the cycle into a preallocated :class:`~controller.gcs.codec.Snapshot` with
one ``np.concatenate``, under a lock it never waits for: if the bridge's thread holds it,
the copy is skipped that cycle) and :meth:`MavlinkBridge._on_event` (a deque append).
One bridge thread owns the pymavlink connection: it receives and checks commands, sends
the telemetry on its own wall-clock schedule, answers commands when the loop has run
them (``service.submit`` futures), and watches the GCS heartbeat. Nothing the bridge
does waits on the loop, and the loop never waits on the bridge or the network.

Commands reach the loop through the service's thread-safe requests; each is guarded: a
command the loop has not run within ``command_timeout_s`` is dropped (answered FAILED)
and never runs later.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import logging
import math
import os
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, fields
from types import TracebackType
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks MAVLink 2 from this variable

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.config.gcs import (
    MavlinkConfig,
    SigningKeyError,
    key_file_is_private,
    load_signing_key,
)
from controller.estimation import Source
from controller.gcs.codec import (
    ARDUSUB_MODE_NAMES,
    H_ARMED,
    H_CYCLE,
    H_FAILSAFES,
    H_MODE,
    H_MONO,
    H_SOURCES,
    H_SURFACE,
    H_T,
    LAW_SIGNALS,
    Snapshot,
    TelemetryEncoder,
    manual_control_to_pilot,
    mode_from_custom,
    statustext_chunks,
    wrap_pi,
)
from controller.gcs.params import GainParam, GainTable
from controller.guidance.references import SetpointFollower
from controller.service.loop import ControlService
from controller.supervision.failsafes import Failsafe, FailsafeEvent
from controller.supervision.modes import CommandResult, ModeEvent, ResultCode, VehicleMode

__all__ = ["BridgeCounters", "HookStats", "MavlinkBridge", "MavlinkLinkError", "SigningKeyError"]

log = logging.getLogger("rov.gcs")
M = mavlink2

#: The bridge thread wakes at least this often (answers, GCS watch), s.
IO_POLL_S = 0.01
#: Most messages handled per wake-up before telemetry gets its turn.
MAX_RX_PER_WAKE = 256
#: Commands waiting for the loop at once; more are answered TEMPORARILY_REJECTED.
MAX_PENDING = 16
#: The FAILED answer waits this much longer than the guard that drops the command, s.
ANSWER_MARGIN_S = 0.25
#: The hook keeps its last this many call times for percentiles.
HOOK_WINDOW = 1024
#: Security notices (rejected packets) at most this often, s.
SECURITY_NOTICE_PERIOD_S = 5.0
#: MAVLink signing timestamps count 10 µs units from 2015-01-01 00:00 UTC.
SIGNING_EPOCH_S = 1420070400
#: A new signed stream may start at most this far behind our timestamp (10 µs units: 60 s).
SIGNING_NEW_STREAM_WINDOW = 6_000_000

#: Messages that ask the vehicle to do something: only the configured GCS may send them.
COMMAND_TYPES = frozenset(
    {
        "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MANUAL_CONTROL",
        "SET_POSITION_TARGET_LOCAL_NED", "PARAM_SET", "PARAM_REQUEST_LIST",
        "PARAM_REQUEST_READ", "SETUP_SIGNING",
    }
)  # fmt: skip



class MavlinkLinkError(OSError):
    """The MAVLink connection named in the config cannot be opened."""


@dataclass
class BridgeCounters:
    """What the bridge received, sent and refused (written by its thread only)."""

    rx_messages: int = 0  # messages that passed the signature check
    tx_messages: int = 0
    send_errors: int = 0
    rejected_unsigned: int = 0  # unsigned while a key is set (or commands with commands off)
    rejected_wrong_key: int = 0  # signed, but not with our key
    rejected_replay: int = 0  # signed with our key, timestamp not newer than the stream's
    bad_packets: int = 0  # CRC, length or framing errors
    ignored_foreign: int = 0  # commands from a system other than gcs_system_id
    ignored_not_for_us: int = 0  # commands addressed to another system/component
    commands: int = 0  # commands handed to the loop
    commands_failed: int = 0  # answered FAILED (loop did not answer / dropped / raised)
    gcs_losses: int = 0

    def copy(self) -> BridgeCounters:
        return BridgeCounters(**{f.name: getattr(self, f.name) for f in fields(self)})

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_wrong_key + self.rejected_replay


@dataclass(frozen=True)
class HookStats:
    """Cost of the cycle hook on the loop's thread."""

    calls: int
    copies: int  # cycles whose state was copied into the snapshot
    skipped: int  # copies skipped because the bridge's thread held the snapshot lock
    mean_us: float  # over all calls
    max_us: float
    p50_us: float  # over the last HOOK_WINDOW calls
    p99_us: float


@dataclass
class _Pending:
    deadline: float
    future: Future[Any]
    done: Callable[[CommandResult | None, str], None]


_EXPIRED = CommandResult(
    False, "dropped: the control loop did not run it in time", ResultCode.DENIED_BAD_REQUEST
)


def _signing_now() -> int:
    return int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 1e5)


class MavlinkBridge:
    """Telemetry to and commands from a ground station, for one :class:`ControlService`.

    Args:
        service: the running (or about to run) control service.
        cfg: the ``[mavlink]`` table.
        clock: wall clock of the bridge (s, monotonic): telemetry schedule, GCS timeout,
            command guard and snapshot age. Injected for tests; the loop's own clock may
            be a simulated one.

    Raises:
        SigningKeyError: the signing key file is missing or unusable.
    """

    def __init__(
        self,
        service: ControlService,
        cfg: MavlinkConfig,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.service = service
        self.cfg = cfg
        self.clock = clock
        self._key: bytes | None = None
        if cfg.signing:
            self._key = load_signing_key(cfg.signing_key_file)
            if not key_file_is_private(cfg.signing_key_file):
                log.warning("signing key file %s is readable by others: chmod 600 it",
                            cfg.signing_key_file)  # fmt: skip
        vehicle = service.cfg.vehicle
        n = len(vehicle.thrusters)
        self._max_rps = tuple(t.max_speed_rps for t in vehicle.thrusters)
        self._min_rps = tuple(t.min_speed_rps for t in vehicle.thrusters)
        # ---- loop side: snapshot sources (live arrays the loop refills in place)
        self._shared = Snapshot(n)
        self._snap = Snapshot(n)
        self._snap_lock = threading.Lock()
        law = service.pipeline.law
        sig = law.signals
        zeros = np.zeros(6)
        self._law_signal_names = tuple(
            name for name, _ in LAW_SIGNALS if name in sig or name == "tau_bar"
        )
        est = service.estimator.output
        self._est = est
        self._sources: tuple[np.ndarray, ...] = (
            est.eta, est.eta_dot, est.valid, service.eta_d, service.eta_d_dot,
            est.raw[Source.PRESSURE, 1:3],
            *(
                service.pipeline.tau_bar if name == "tau_bar" else sig.get(name, zeros)
                for name, _ in LAW_SIGNALS
            ),
            service.pipeline.speeds, service.drivers.voltage_V, service.drivers.current_A,
        )  # fmt: skip
        if sum(a.size for a in self._sources) != self._shared.arrays.size:
            raise AssertionError("snapshot layout does not match the service's arrays")
        rates = [
            cfg.attitude_hz, cfg.scaled_pressure_hz, cfg.local_position_hz, cfg.vfr_hud_hz,
            cfg.sys_status_hz, cfg.servo_output_hz, cfg.position_target_hz, cfg.named_value_hz,
            cfg.heartbeat_hz,
        ]  # fmt: skip
        #: the hook copies at twice the fastest message rate (loop time, s)
        self._copy_period = 0.5 / max(rates)
        self._last_copy_t = -math.inf
        self._hook_calls = 0
        self._hook_copies = 0
        self._hook_skipped = 0
        self._hook_ns_total = 0
        self._hook_ns_max = 0
        self._hook_ns_ring = [0] * HOOK_WINDOW
        self._outbox: deque[FailsafeEvent | ModeEvent | tuple[int, str]] = deque(maxlen=512)
        # ---- GCS link (bridge thread state; the failsafe is the service's: report_failsafe)
        self._gcs_seen = False
        self._gcs_last = -math.inf
        self._gcs_lost = False
        # ---- commands
        self._arm_mode = VehicleMode.MANUAL  # what ARM enters; DO_SET_MODE sets it disarmed
        self._pending: list[_Pending] = []
        self._pilot: tuple[float, ...] = (0.0,) * 6
        self._pilot_t = -math.inf
        self._pilot_future: Future[Any] | None = None
        self.params = GainTable(law, cfg.param_range_factor)
        self.counters = BridgeCounters()
        self._noticed = (0, 0, 0, 0)
        self._notice_t = -math.inf
        self._stale_reported = False
        self._text_id = 0
        # ---- lifecycle
        self._conn: Any = None
        self._enc: TelemetryEncoder | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._started = False
        self._closed = False
        self._streams: list[list[Any]] = []

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> MavlinkBridge:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(self) -> None:
        """Open the connection, hook into the service and start the thread (idempotent).

        Does nothing when ``cfg.enabled`` is false. Raises :class:`MavlinkLinkError` when
        the connection cannot be opened.
        """
        if self._started:
            return
        if self._closed:
            raise RuntimeError("a closed MavlinkBridge cannot be started again")
        if not self.cfg.enabled:
            log.info("MAVLink disabled ([mavlink] enabled = false)")
            self._started = True
            return
        cfg = self.cfg
        os.environ["MAVLINK20"] = "1"  # mavlink_connection(dialect=...) then selects v2.0
        try:
            conn = mavutil.mavlink_connection(
                cfg.address,
                source_system=cfg.source_system,
                source_component=cfg.source_component,
                dialect="ardupilotmega",
            )
        except Exception as exc:  # pymavlink raises many types for a bad address
            raise MavlinkLinkError(f"MAVLink: cannot open {cfg.address!r}: {exc}") from None
        if not isinstance(conn.mav, mavlink2.MAVLink):
            conn.close()
            raise MavlinkLinkError("MAVLink: pymavlink did not select MAVLink 2")
        conn.mav.robust_parsing = True
        if self._key is not None:
            conn.setup_signing(self._key, sign_outgoing=True, allow_unsigned_callback=None,
                               link_id=0)  # fmt: skip
            # pymavlink records a stream's timestamp before it checks the signature, so
            # one forged packet could lock the real GCS out: check the signature first
            conn.mav.check_signature = self._check_signature
        self._conn = conn
        self._enc = TelemetryEncoder(
            conn.mav, self._max_rps, self._min_rps, cfg.named_value_dofs,
            self._law_signal_names,
        )  # fmt: skip
        now = self.clock()
        table: list[tuple[float, Callable[[float], None]]] = [
            (cfg.heartbeat_hz, self._send_heartbeat),
            (cfg.sys_status_hz, self._send_sys_status),
            (cfg.attitude_hz, self._state_sender("attitude")),
            (cfg.scaled_pressure_hz, self._state_sender("scaled_pressure")),
            (cfg.local_position_hz, self._state_sender("local_position")),
            (cfg.vfr_hud_hz, self._state_sender("vfr_hud")),
            (cfg.servo_output_hz, self._state_sender("servo_output")),
            (cfg.position_target_hz, self._state_sender("position_target")),
            (cfg.named_value_hz, self._state_sender("named_values")),
        ]
        self._streams = [[now, 1.0 / hz, fn] for hz, fn in table if hz > 0.0]
        self.service.event_hooks.append(self._on_event)
        self.service.cycle_hooks.append(self._on_cycle)
        self._started = True
        self._thread = threading.Thread(target=self._run, name="mavlink", daemon=True)
        self._thread.start()
        log.info(
            "MAVLink: %s as system %d component %d, GCS system %d, signing %s",
            cfg.address, cfg.source_system, cfg.source_component, cfg.gcs_system_id,
            "on" if self._key is not None else (
                "off (unsigned commands accepted)" if cfg.allow_unsigned_when_no_key
                else "off (telemetry only)"),
        )  # fmt: skip

    def close(self) -> None:
        """Stop the thread (a last HEARTBEAT says POWEROFF), close the link; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.close()
        with contextlib.suppress(ValueError):
            self.service.event_hooks.remove(self._on_event)
        if self._gcs_lost:
            self._gcs_lost = False
            self.service.report_failsafe(Failsafe.GCS_LINK, False)  # cleared after the hold-off
        with contextlib.suppress(ValueError):
            self.service.cycle_hooks.remove(self._on_cycle)

    # ------------------------------------------------------------------ loop thread

    def _on_cycle(self, t: float) -> None:
        """The cycle hook (loop thread): copy the cycle; never waits."""
        t_ns = time.perf_counter_ns()
        self._hook_calls += 1
        svc = self.service
        active = svc.failsafes.active
        if t - self._last_copy_t >= self._copy_period or t < self._last_copy_t:
            lock = self._snap_lock
            if lock.acquire(blocking=False):
                try:
                    h = self._shared.head
                    h[H_T] = t
                    h[H_MONO] = self.clock()
                    h[H_MODE] = svc.modes.mode
                    h[H_ARMED] = svc.modes.armed
                    h[H_CYCLE] = svc.cycle_status
                    h[H_FAILSAFES] = tuple(active)
                    est = self._est
                    h[H_SOURCES] = tuple(est.status)
                    h[H_SURFACE] = est.surface_pressure_Pa
                    np.concatenate(self._sources, out=self._shared.arrays)
                finally:
                    lock.release()
                self._last_copy_t = t
                self._hook_copies += 1
            else:
                self._hook_skipped += 1
        dt = time.perf_counter_ns() - t_ns
        self._hook_ns_total += dt
        self._hook_ns_ring[self._hook_calls % HOOK_WINDOW] = dt
        if dt > self._hook_ns_max:
            self._hook_ns_max = dt

    def _on_event(self, ev: FailsafeEvent | ModeEvent) -> None:
        """Event hook (loop thread): queue the event for a STATUSTEXT."""
        self._outbox.append(ev)

    @property
    def hook_stats(self) -> HookStats:
        calls = self._hook_calls
        ring = np.array(self._hook_ns_ring[: min(calls, HOOK_WINDOW)], dtype=float) / 1e3
        p50, p99 = np.percentile(ring, [50, 99]) if ring.size else (0.0, 0.0)
        return HookStats(
            calls,
            self._hook_copies,
            self._hook_skipped,
            self._hook_ns_total / calls / 1e3 if calls else 0.0,
            self._hook_ns_max / 1e3,
            float(p50),
            float(p99),
        )

    # ------------------------------------------------------------------ status

    @property
    def gcs_connected(self) -> bool:
        """A GCS heartbeat was seen and the link is not lost."""
        return self._gcs_seen and not self._gcs_lost

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Our end of a UDP link (host, port), or None (not started, not UDP)."""
        port = getattr(self._conn, "port", None)
        try:
            host, p = port.getsockname()[:2]  # type: ignore[union-attr]
        except (AttributeError, OSError):
            return None
        return str(host), int(p)

    @property
    def arm_mode(self) -> VehicleMode:
        """The mode ARM enters (DO_SET_MODE while disarmed selects it)."""
        return self._arm_mode

    # ------------------------------------------------------------------ bridge thread

    def _run(self) -> None:
        conn = self._conn
        while not self._stop.is_set():
            try:
                now = self.clock()
                due = min(s[0] for s in self._streams)
                timeout = min(max(due - now, 0.0), IO_POLL_S)
                if conn.select(timeout):
                    self._receive()
                now = self.clock()
                self._take_snapshot()
                self._answer(now)
                self._watch_gcs(now)
                self._flush_outbox()
                self._security_notice(now)
                self._send_due(now)
            except Exception:  # the link must outlive any one bad message
                log.exception("MAVLink bridge: unexpected error")
                self._stop.wait(0.1)
        with contextlib.suppress(Exception):
            self._send_heartbeat(self.clock(), poweroff=True)

    def _take_snapshot(self) -> None:
        with self._snap_lock:
            self._snap.copy_from(self._shared)

    def _fresh(self, now: float) -> bool:
        s = self._snap
        return s.filled and now - s.mono <= self.cfg.stale_after_s

    def _send(self, msg: Any) -> None:
        mav = self._conn.mav
        if self._key is not None:
            ts = _signing_now()
            if mav.signing.timestamp < ts:  # pymavlink only counts up by one per packet
                mav.signing.timestamp = ts
        try:
            mav.send(msg)
            self.counters.tx_messages += 1
        except OSError:
            self.counters.send_errors += 1

    def text(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (any thread)."""
        self._outbox.append((int(severity), text))

    def _send_text(self, severity: int, text: str) -> None:
        self._text_id = self._text_id % 65535 + 1
        for chunk, tid, seq in statustext_chunks(text, self._text_id):
            self._send(self._conn.mav.statustext_encode(severity, chunk, tid, seq))

    def _flush_outbox(self) -> None:
        while self._outbox:
            item = self._outbox.popleft()
            if isinstance(item, tuple):
                self._send_text(*item)
            else:
                self._send_text(int(item.severity), item.text)

    # ---- telemetry

    def _send_due(self, now: float) -> None:
        for s in self._streams:
            if now >= s[0]:
                s[0] += s[1]
                if s[0] <= now:  # fell behind (a pause): keep the rate, no burst
                    s[0] = now + s[1]
                s[2](now)

    def _send_heartbeat(self, now: float, poweroff: bool = False) -> None:
        assert self._enc is not None
        snap = self._snap if self._snap.filled else None
        fresh = self._fresh(now)
        msg = self._enc.heartbeat(snap, fresh, self._arm_mode)
        if poweroff:
            msg.system_status = M.MAV_STATE_POWEROFF
        self._send(msg)
        if snap is not None and not fresh and not self._stale_reported:
            self._stale_reported = True
            age = now - snap.mono
            log.error("MAVLink: no control cycle for %.2f s: reporting EMERGENCY", age)
            self._send_text(
                M.MAV_SEVERITY_EMERGENCY, f"control loop stalled: no cycle for {age:.1f} s"
            )
        elif fresh and self._stale_reported:
            self._stale_reported = False
            self._send_text(M.MAV_SEVERITY_NOTICE, "control loop running again")

    def _send_sys_status(self, now: float) -> None:
        assert self._enc is not None
        if not self._snap.filled:
            return
        f = self.service.stats.snapshot()
        load = 0
        if f.cycles and math.isfinite(f.cycle_us_p50):
            load = round(f.cycle_us_p50 / (1e6 * self.service.dt) * 1000.0)
        c = self.counters
        errors = (c.rejected + c.bad_packets, c.rejected_unsigned, c.rejected_wrong_key,
                  c.rejected_replay, c.ignored_foreign)  # fmt: skip
        self._send(self._enc.sys_status(self._snap, self._fresh(now), load, errors))

    def _state_sender(self, name: str) -> Callable[[float], None]:
        def send(now: float) -> None:
            if not self._fresh(now):
                return  # stale state is not shown as current (HEARTBEAT says why)
            out = getattr(self._enc, name)(self._snap)
            if out is None:
                return
            for msg in out if isinstance(out, list) else (out,):
                self._send(msg)

        return send

    def _send_autopilot_version(self) -> None:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)  # fmt: skip
        try:
            from importlib.metadata import version

            parts = [int(x) for x in version("ariana-rov").split(".")[:3]]
        except Exception:
            parts = [0, 0, 0]
        parts += [0] * (3 - len(parts))
        sw = (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8)
        self._send(self._conn.mav.autopilot_version_encode(
            caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0))  # fmt: skip

    # ---- receiving

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """Replaces pymavlink's check: signature first, then the stream's timestamp."""
        sg = self._conn.mav.signing
        key = sg.secret_key
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        ts = tlow + (thigh << 32)
        digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            self.counters.rejected_wrong_key += 1
            return False
        stream = (link_id, src_system, src_component)
        last = sg.stream_timestamps.get(stream)
        if (last is not None and ts <= last) or (
            last is None and ts + SIGNING_NEW_STREAM_WINDOW < sg.timestamp
        ):
            self.counters.rejected_replay += 1
            return False
        sg.stream_timestamps[stream] = ts
        sg.timestamp = max(sg.timestamp, ts)
        return True

    def _receive(self) -> None:
        conn = self._conn
        for _ in range(MAX_RX_PER_WAKE):
            try:
                m = conn.recv_msg()
            except (OSError, mavutil.mavlink.MAVError) as exc:
                self.counters.bad_packets += 1
                log.debug("MAVLink receive error: %s", exc)
                continue
            if m is None:
                # UDP carries whole packets: a datagram that left a partial packet in the
                # parser must not be completed by the next datagram's bytes
                mav = conn.mav
                if len(mav.buf) - mav.buf_index > 0:
                    mav.buf = bytearray()
                    mav.buf_index = 0
                    self.counters.bad_packets += 1
                return
            self._handle(m)

    def _handle(self, m: Any) -> None:
        typ = m.get_type()
        c = self.counters
        if typ == "BAD_DATA":
            if "signature" in str(getattr(m, "reason", "")):
                data = bytes(m.data)
                signed = len(data) > 2 and data[0] == 0xFD and data[2] & 0x01
                if not signed:
                    c.rejected_unsigned += 1  # signed ones were counted by _check_signature
            else:
                c.bad_packets += 1
            return
        if typ == "UNKNOWN" or m.get_msgId() < 0:
            return
        if self._key is not None and not m.get_signed():
            c.rejected_unsigned += 1  # cannot happen with pymavlink's checks; never act on it
            return
        c.rx_messages += 1
        if m.get_srcSystem() != self.cfg.gcs_system_id:
            if typ in COMMAND_TYPES:
                c.ignored_foreign += 1
            return
        if typ == "HEARTBEAT":
            self._on_gcs_heartbeat()
            return
        if typ not in COMMAND_TYPES:
            return
        if not self.cfg.accepts_commands:
            c.rejected_unsigned += 1
            return
        handler = getattr(self, "_on_" + typ.lower(), None)
        if handler is not None:
            handler(m)

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.cfg.source_system) and (
            target_component is None or target_component in (0, self.cfg.source_component)
        )
        if not ok:
            self.counters.ignored_not_for_us += 1
        return ok

    # ---- commands → loop

    def _submit_guarded(self, fn: Callable[[float], Any]) -> Future[Any]:
        """``service.submit(fn)``, dropped (returns _EXPIRED) if the loop runs it too late."""
        created = self.clock()
        timeout = self.cfg.command_timeout_s
        clock = self.clock

        def run(t: float) -> Any:
            if clock() - created > timeout:
                return _EXPIRED
            return fn(t)

        return self.service.submit(run)

    def _loop_command(
        self,
        fn: Callable[[float], Any],
        on_result: Callable[[CommandResult | None, str], None],
    ) -> bool:
        if len(self._pending) >= MAX_PENDING:
            return False
        self.counters.commands += 1
        fut = self._submit_guarded(fn)
        deadline = self.clock() + self.cfg.command_timeout_s + ANSWER_MARGIN_S
        self._pending.append(_Pending(deadline, fut, on_result))
        return True

    def _answer(self, now: float) -> None:
        keep: list[_Pending] = []
        for p in self._pending:
            fut = p.future
            while fut.done():
                try:
                    r = fut.result()
                except Exception as exc:
                    self.counters.commands_failed += 1
                    p.done(None, f"failed on the control loop: {exc}")
                    break
                if isinstance(r, Future):  # a request queued by the guarded function
                    fut = p.future = r
                    continue
                if r is _EXPIRED:
                    self.counters.commands_failed += 1
                    p.done(None, f"dropped: the control loop did not run it within "
                                 f"{self.cfg.command_timeout_s:g} s")  # fmt: skip
                elif isinstance(r, CommandResult):
                    p.done(r, "")
                else:
                    p.done(CommandResult(True, "done", ResultCode.ACCEPTED), "")
                break
            else:
                if now > p.deadline:
                    self.counters.commands_failed += 1
                    p.done(None, "no answer from the control loop")
                else:
                    keep.append(p)
        self._pending = keep

    def _ack(self, m: Any, command: int, result: int, text: str = "", severity: int = 4) -> None:
        self._send(self._conn.mav.command_ack_encode(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))  # fmt: skip
        if text:
            self._send_text(severity, text)

    def _command_answer(
        self, m: Any, command: int, name: str, report_refusal: bool
    ) -> Callable[[CommandResult | None, str], None]:
        """The COMMAND_ACK for a loop command; ModeManager refusals already make a
        STATUSTEXT (through their event), others get one when ``report_refusal``."""

        def done(res: CommandResult | None, why: str) -> None:
            if res is None:
                self._ack(m, command, M.MAV_RESULT_FAILED, f"{name}: {why}", M.MAV_SEVERITY_ERROR)
            elif res.accepted:
                self._ack(m, command, M.MAV_RESULT_ACCEPTED)
            else:
                self._ack(m, command, M.MAV_RESULT_DENIED, res.reason if report_refusal else "")

        return done

    def _on_command_long(self, m: Any) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        cmd = int(m.command)
        p1, p2 = float(m.param1), float(m.param2)
        svc = self.service
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p1 == 1.0:
                fn: Callable[[float], Any] = lambda t: svc.request_arm(self._arm_mode)  # noqa: E731
                name = "arm"
            elif p1 == 0.0:
                fn, name = (lambda t: svc.request_disarm()), "disarm"
            else:
                self._ack(
                    m, cmd, M.MAV_RESULT_DENIED, f"ARM_DISARM: param1 must be 0 or 1, got {p1:g}"
                )
                return
            if not self._loop_command(fn, self._command_answer(m, cmd, name, False)):
                self._ack(
                    m, cmd, M.MAV_RESULT_TEMPORARILY_REJECTED, "busy: too many commands waiting"
                )
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            self._set_mode(m, cmd, int(p1), int(p2))
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or (
            cmd == M.MAV_CMD_REQUEST_MESSAGE and int(p1) == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        ):
            self._ack(m, cmd, M.MAV_RESULT_ACCEPTED)
            self._send_autopilot_version()
        else:
            self._ack(m, cmd, M.MAV_RESULT_UNSUPPORTED)

    _on_command_int = _on_command_long

    def _on_set_mode(self, m: Any) -> None:
        if not self._for_us(m.target_system):
            return
        # ArduPilot answers SET_MODE with a COMMAND_ACK whose command is the message id (11)
        self._set_mode(m, M.MAVLINK_MSG_ID_SET_MODE, int(m.base_mode), int(m.custom_mode))

    def _set_mode(self, m: Any, ack_cmd: int, base_mode: int, custom: int) -> None:
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._ack(m, ack_cmd, M.MAV_RESULT_UNSUPPORTED,
                      "set mode: only custom (ArduSub) modes are supported")  # fmt: skip
            return
        mode = mode_from_custom(custom)
        if mode is None:
            name = ARDUSUB_MODE_NAMES.get(custom, "unknown")
            why = f"mode {name} ({custom}) not supported: MANUAL, ALT_HOLD, GUIDED"
            self._ack(m, ack_cmd, M.MAV_RESULT_UNSUPPORTED, why)
            return
        svc = self.service

        def run(t: float) -> Any:
            if not svc.modes.armed:
                self._arm_mode = mode
                self.text(M.MAV_SEVERITY_INFO, f"{mode.name} selected: arming enters it")
                return CommandResult(True, f"{mode.name} selected", ResultCode.ACCEPTED)
            return svc.request_mode(mode)

        if not self._loop_command(run, self._command_answer(m, ack_cmd, "set mode", False)):
            self._ack(
                m, ack_cmd, M.MAV_RESULT_TEMPORARILY_REJECTED, "busy: too many commands waiting"
            )

    def _on_manual_control(self, m: Any) -> None:
        if not self._for_us(m.target):
            return
        self._pilot = manual_control_to_pilot(
            m.x, m.y, m.z, m.r, getattr(m, "s", 0), getattr(m, "t", 0),
            getattr(m, "enabled_extensions", 0),
        )  # fmt: skip
        self._pilot_t = self.clock()
        if self._pilot_future is None or self._pilot_future.done():
            self._pilot_future = self.service.submit(self._apply_pilot)

    def _apply_pilot(self, t: float) -> Any:
        """Loop thread: the newest pilot input, unless it is older than the pilot timeout."""
        if self.clock() - self._pilot_t > self.service.cfg.failsafe.pilot_input_timeout_s:
            return None
        return self.service.set_pilot(self._pilot)

    def _on_set_position_target_local_ned(self, m: Any) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        if m.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            why = f"target refused: frame {m.coordinate_frame} unsupported, use LOCAL_NED (1)"
            self.text(M.MAV_SEVERITY_WARNING, why)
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
            why = "target refused: no position or yaw (velocity targets unsupported)"
            self.text(M.MAV_SEVERITY_WARNING, why)
            return
        eta = (float(m.x), float(m.y), float(m.z), 0.0, 0.0, float(m.yaw))
        svc = self.service

        def run(t: float) -> Any:
            ref = svc.reference
            if isinstance(ref, SetpointFollower) and svc.modes.mode is VehicleMode.TRACK:
                cur = ref.target
                same = all(
                    not mk or abs(wrap_pi(a - b) if i == 5 else a - b) < 1e-6
                    for i, (mk, a, b) in enumerate(zip(mask, eta, cur, strict=True))
                )
                if same:  # a GCS streaming the same target: no replanning
                    return CommandResult(True, "target unchanged", ResultCode.UNCHANGED)
            return svc.set_target(eta, mask)

        def done(res: CommandResult | None, why: str) -> None:
            if res is None:
                self.text(M.MAV_SEVERITY_ERROR, f"target: {why}")
            elif not res.accepted:
                self.text(M.MAV_SEVERITY_WARNING, res.reason)

        if not self._loop_command(run, done):
            self.text(M.MAV_SEVERITY_WARNING, "target refused: busy, too many commands waiting")

    # ---- parameters

    def _param_value(self, p: GainParam, value: float | None = None) -> None:
        i = self.params.index[p.name]
        v = self.params.value(p) if value is None else value
        self._send(self._conn.mav.param_value_encode(
            p.name.encode("ascii"), v, M.MAV_PARAM_TYPE_REAL32, len(self.params), i))  # fmt: skip

    def _on_param_request_list(self, m: Any) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        for p in self.params.params:
            self._param_value(p)

    def _on_param_request_read(self, m: Any) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        idx = int(m.param_index)
        if 0 <= idx < len(self.params):
            self._param_value(self.params.params[idx])
        elif idx < 0:
            p = self.params.find(str(m.param_id))
            if p is not None:
                self._param_value(p)

    def _on_param_set(self, m: Any) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        name = str(m.param_id)
        p = self.params.find(name)
        if p is None:
            self.text(M.MAV_SEVERITY_WARNING, f"PARAM_SET {name}: no such parameter")
            return
        value = float(m.param_value)
        why = self.params.check(p, value)
        if why is not None:
            self._param_value(p)  # the unchanged value: the GCS sees the set did not take
            self._send_text(M.MAV_SEVERITY_WARNING, why)
            return
        table = self.params

        def done(res: CommandResult | None, why: str) -> None:
            self._param_value(p)
            if res is None:
                self._send_text(M.MAV_SEVERITY_ERROR, f"{p.name}: {why}")
            elif not res.accepted:
                self._send_text(M.MAV_SEVERITY_WARNING, res.reason)
            else:
                log.info("MAVLink: %s", res.reason)

        if not self._loop_command(lambda t: table.apply(p, value), done):
            self._param_value(p)
            self._send_text(M.MAV_SEVERITY_WARNING, f"{p.name}: busy, too many commands waiting")

    def _on_setup_signing(self, m: Any) -> None:
        self.text(M.MAV_SEVERITY_WARNING,
                  "SETUP_SIGNING ignored: the key comes from the vehicle's config")  # fmt: skip

    # ---- GCS heartbeat failsafe

    def _on_gcs_heartbeat(self) -> None:
        self._gcs_last = self.clock()
        if not self._gcs_seen:
            self._gcs_seen = True
            log.info("MAVLink: GCS %d connected", self.cfg.gcs_system_id)
            self._send_text(M.MAV_SEVERITY_INFO, f"GCS {self.cfg.gcs_system_id} connected")
        if self._gcs_lost:
            self._gcs_lost = False
            log.warning("MAVLink: GCS %d heartbeat back", self.cfg.gcs_system_id)
            self.service.report_failsafe(Failsafe.GCS_LINK, False)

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
        self.service.report_failsafe(Failsafe.GCS_LINK, True, detail)

    # ---- security notices

    def _security_notice(self, now: float) -> None:
        c = self.counters
        counts = (c.rejected_unsigned, c.rejected_wrong_key, c.rejected_replay, c.ignored_foreign)
        if counts == self._noticed or now - self._notice_t < SECURITY_NOTICE_PERIOD_S:
            return
        d = [a - b for a, b in zip(counts, self._noticed, strict=True)]
        self._noticed = counts
        self._notice_t = now
        names = ("unsigned", "wrong-key", "replayed", "foreign-system")
        parts = [f"{n} {what}" for n, what in zip(d, names, strict=True) if n]
        if parts:
            text = "rejected packets: " + ", ".join(parts)
            log.warning("MAVLink: %s", text)
            self._send_text(M.MAV_SEVERITY_WARNING, text)
