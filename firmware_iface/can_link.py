"""CAN transport to the thruster drivers: python-can in and out (thin).

The bus is built from parameters through ``can.Bus(interface=..., channel=..., bitrate=...,
**kwargs)``, so socketcan ``can0``/``vcan0``, ``virtual``, ``udp_multicast``, ``pcan``,
``slcan``... need no code change; a ready bus object can be passed instead (tests, the
simulator). Frames are built and parsed by :mod:`firmware_iface.thruster_protocol`.

Failure policy: opening fails loudly (:class:`~firmware_iface.errors.LinkError`); after that
no send or receive failure raises. Every send has an explicit timeout (python-can's
``virtual`` bus with a bounded rx queue blocks forever on ``send(timeout=None)``). A failed
send returns a :class:`SendResult`, is counted, and sets :attr:`CanLink.fault` until a later
send succeeds, so the control loop can act on it.

Own frames: a bus that hands a node its own frames back (``udp_multicast``, a socketcan
socket with ``recv_own_msgs``) would make this link's commands look like another node's.
The link remembers the last :data:`ECHO_MEMORY` frames it sent and drops a received frame
equal to one of them (counted in ``stats.own_echoes``, each remembered frame matched once),
so every topside frame :meth:`CanLink.poll` returns was sent by another node.

On a :class:`~firmware_iface.pair_bus.RawFrameBus` (the HIL's
:class:`~firmware_iface.pair_bus.SocketPairBus` between processes or in one, and the wrappers
that keep its path: the HIL's fault injection, the CAN traffic log) frames go out and come
in without a ``can.Message`` each: the same datagrams (a test checks them byte for byte), a
third of a send's and a poll's Python. Any other bus, or one with a filter set, goes through
python-can's ``send`` and ``recv``.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Mapping
from types import TracebackType
from typing import Any, NamedTuple

import can
import numpy as np
import numpy.typing as npt
from cantools.database.can import Database

from firmware_iface.errors import LinkClosedError, LinkError
from firmware_iface.pair_bus import (
    FLAG_ERROR,
    FLAG_EXTENDED,
    FLAG_REMOTE,
    RawFrame,
    RawFrameBus,
    message_flags,
)
from firmware_iface.thruster_protocol import (
    CMD_A_ID,
    CMD_B_ID,
    BusMessage,
    CanFrame,
    DriverStatus,
    ThrusterBusDecoder,
    ThrusterCommandEncoder,
    TopsideHeartbeatEncoder,
    TopsideState,
    load_database,
)

__all__ = ["CanFault", "CanLink", "CanLinkStats", "SendResult", "TimestampedMessage"]

_log = logging.getLogger("rov.link.can")

DEFAULT_SEND_TIMEOUT_S = 0.005  # s per frame; a 500 kbit/s bus sends a frame in ~0.25 ms
DEFAULT_MAX_RX_PER_POLL = 512  # frames; > one 100 ms burst of the whole bus (~40 frames)
ECHO_MEMORY = 16  # frames sent that a received copy is matched against (≥ 4 cycles of 3 frames)


class SendResult(enum.Enum):
    """Outcome of one send call."""

    OK = "ok"
    TIMEOUT = "timeout"  # can.CanTimeoutError: tx queue full / bus off / no ACK in time
    ERROR = "error"  # can.CanError (other) or OSError


class CanFault(enum.Enum):
    """Current fault of a :class:`CanLink`; NONE after a successful send."""

    NONE = "none"
    SEND_TIMEOUT = "send_timeout"
    SEND_ERROR = "send_error"
    RECEIVE_ERROR = "receive_error"  # the last poll() hit a bus error


class TimestampedMessage(NamedTuple):
    """A decoded bus message and the host time (s, caller's clock) of the poll that got it."""

    host_time_s: float
    message: BusMessage


class CanLinkStats:
    """Transport counters of a :class:`CanLink` (decoder counters: ``link.decoder.stats``)."""

    __slots__ = ("error_frames", "own_echoes", "rx_errors", "rx_frames", "tx_errors",
                 "tx_frames", "tx_timeouts", "undecoded")

    def __init__(self) -> None:
        self.tx_frames = 0
        self.tx_timeouts = 0
        self.tx_errors = 0
        self.rx_frames = 0
        self.rx_errors = 0  # exceptions raised by bus.recv
        self.error_frames = 0  # CAN error frames received
        self.undecoded = 0  # frames the decoder returned None for (unknown id, malformed)
        self.own_echoes = 0  # this link's own frames handed back by the bus, dropped

    def as_dict(self) -> dict[str, int]:
        """Snapshot for logging/telemetry."""
        return {k: getattr(self, k) for k in self.__slots__}

    def __repr__(self) -> str:
        return f"CanLinkStats({self.as_dict()})"


class CanLink:
    """Topside end of the thruster bus (the simulator's driver emulation can use it too).

    Context manager; :meth:`shutdown` is idempotent. Use after shutdown raises
    :class:`LinkClosedError`.
    """

    def __init__(
        self,
        interface: str | None = None,
        channel: str | int | None = None,
        bitrate: int | None = None,
        *,
        bus_kwargs: Mapping[str, Any] | None = None,
        bus: can.BusABC | None = None,
        db: Database | None = None,
        send_timeout_s: float = DEFAULT_SEND_TIMEOUT_S,
        max_rx_per_poll: int = DEFAULT_MAX_RX_PER_POLL,
        max_speed_rps: float | None = None,
    ) -> None:
        """Open ``can.Bus(interface, channel, bitrate (bit/s), **bus_kwargs)`` or adopt ``bus``.

        An adopted bus is shut down by :meth:`shutdown` as well.
        """
        if send_timeout_s <= 0:
            raise ValueError("send_timeout_s must be > 0 s (None would block forever)")
        self.send_timeout_s = float(send_timeout_s)
        self.max_rx_per_poll = int(max_rx_per_poll)
        self.stats = CanLinkStats()
        self._send_fault = CanFault.NONE
        self._rx_fault = False
        self.consecutive_send_failures = 0
        self.last_error: str | None = None
        self._closed = False
        # Codecs first: a bad DBC or speed limit must fail before a bus is opened (no leak).
        db = db if db is not None else load_database()
        self.encoder = ThrusterCommandEncoder(db, max_speed_rps=max_speed_rps)
        self.heartbeat_encoder = TopsideHeartbeatEncoder(db)
        self.decoder = ThrusterBusDecoder(db)
        if bus is None:
            if interface is None:
                raise ValueError("give interface (and channel) or a bus")
            kwargs: dict[str, Any] = dict(bus_kwargs or {})
            if bitrate is not None:
                kwargs["bitrate"] = int(bitrate)
            try:
                bus = can.Bus(interface=interface, channel=channel, **kwargs)
            except (can.CanError, OSError, ValueError, ImportError) as exc:
                raise LinkError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
        self._bus: can.BusABC = bus
        # frames without a can.Message each (see the module docstring), while no filter is set
        self._pair: RawFrameBus | None = bus if isinstance(bus, RawFrameBus) else None
        # the last frames sent (identifier, payload), for the echo check (-1: matched)
        self._sent_ids: list[int] = [-1] * ECHO_MEMORY
        self._sent: list[bytes] = [b""] * ECHO_MEMORY
        self._sent_i = 0
        self._cmd_msgs = tuple(
            can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False, dlc=8)
            for i in (CMD_A_ID, CMD_B_ID))

    @property
    def fault(self) -> CanFault:
        """The send fault of the last send if it failed, else RECEIVE_ERROR if the last poll
        hit a bus error, else NONE. ``consecutive_send_failures`` says for how long."""
        if self._send_fault is not CanFault.NONE:
            return self._send_fault
        return CanFault.RECEIVE_ERROR if self._rx_fault else CanFault.NONE

    @property
    def bus(self) -> can.BusABC:
        """The python-can bus (for filters, or for tests)."""
        return self._bus

    def _check_open(self) -> None:
        if self._closed:
            raise LinkClosedError("CAN link is shut down")

    def send_frame(self, frame: CanFrame) -> SendResult:
        """Send one frame with the link's timeout. Never raises on bus failure."""
        self._check_open()
        pair = self._pair
        if pair is not None and pair.raw_frames:
            return self._send_msg(None, frame.arbitration_id, frame.data)
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                          is_extended_id=False, dlc=len(frame.data))
        return self._send_msg(msg, frame.arbitration_id, frame.data)

    def _send_msg(self, msg: can.Message | None, arbitration_id: int, data: bytes) -> SendResult:
        """Send ``msg``, or (None) the classic frame ``arbitration_id``/``data`` on the socket
        pair without a Message."""
        try:
            if msg is None:
                assert self._pair is not None
                self._pair.send_classic(arbitration_id, data, self.send_timeout_s)
            else:
                self._bus.send(msg, timeout=self.send_timeout_s)
        except (can.CanError, OSError) as exc:
            return self._sent_failed(exc)
        return self._sent_ok(arbitration_id, data)

    def _sent_failed(self, exc: BaseException) -> SendResult:
        """A send that raised ``exc``: a timeout or an error, counted and kept."""
        if isinstance(exc, can.CanTimeoutError):
            return self._send_failed(SendResult.TIMEOUT, CanFault.SEND_TIMEOUT, exc)
        return self._send_failed(SendResult.ERROR, CanFault.SEND_ERROR, exc)

    def _sent_ok(self, arbitration_id: int, data: bytes) -> SendResult:
        """A frame that went out: counted, remembered for the echo check, a fault cleared."""
        self.stats.tx_frames += 1
        i = self._sent_i
        self._sent_ids[i] = arbitration_id
        self._sent[i] = data
        self._sent_i = (i + 1) % ECHO_MEMORY
        if self.consecutive_send_failures:
            _log.info("CAN send recovered after %d failures", self.consecutive_send_failures)
            self.consecutive_send_failures = 0
        if self._send_fault is not CanFault.NONE:
            self._send_fault = CanFault.NONE
        return SendResult.OK

    def _send_failed(self, result: SendResult, fault: CanFault, exc: BaseException) -> SendResult:
        if result is SendResult.TIMEOUT:
            self.stats.tx_timeouts += 1
        else:
            self.stats.tx_errors += 1
        if self.consecutive_send_failures == 0:
            _log.warning("CAN send failed: %s: %s", type(exc).__name__, exc)
        self.consecutive_send_failures += 1
        self._send_fault = fault
        self.last_error = f"{type(exc).__name__}: {exc}"
        return result

    def send_command(self, speeds_rps: npt.ArrayLike, armed: bool | npt.ArrayLike) -> SendResult:
        """Encode and send one control cycle's command frames (T1..T4, then T5..T8), back to
        back (both frames are encoded before the first is sent).

        ``speeds_rps``: shape (8,), rev/s; ``armed``: one flag or the 8 per-node ARM bits.
        Invalid speeds raise
        :class:`~firmware_iface.errors.CommandRangeError` before anything is sent (the
        drivers' 250 ms watchdog then stops the motors). Returns the worst result of the
        two sends; the second frame is attempted even if the first failed.
        """
        self._check_open()
        a, b = self.encoder.encode_payloads(speeds_rps, armed)
        return self._send_pair(a, b)

    def send_masked(self, speeds_rps: npt.NDArray[np.float64], arm_cmd: npt.NDArray[np.bool_],
                    armed: bool, sent: npt.NDArray[np.float64],
                    arms: npt.NDArray[np.bool_]) -> SendResult:  # fmt: skip
        """The control loop's :meth:`send_command`: encoded by
        :meth:`ThrusterCommandEncoder.encode_masked
        <firmware_iface.thruster_protocol.ThrusterCommandEncoder.encode_masked>` (which fills
        ``sent``, the speeds × ARM, and ``arms``, the ARM bits: ``arm_cmd`` while ``armed``),
        then :meth:`send_payloads`. Raises as :meth:`send_command` does, before anything is
        sent."""
        self._check_open()
        a, b = self.encoder.encode_masked(speeds_rps, arm_cmd, armed, sent, arms)
        return self._send_pair(a, b)

    def send_payloads(self, a: bytes, b: bytes) -> SendResult:
        """Send THR_CMD_A's payload ``a`` and THR_CMD_B's ``b`` (8 bytes each, from
        :attr:`encoder`), back to back: :meth:`send_command` without the encoding. Returns
        the worst result of the two sends; the second frame is attempted even if the first
        failed. A payload that is not 8 bytes raises ValueError (nothing is sent)."""
        self._check_open()
        if len(a) != 8 or len(b) != 8:
            raise ValueError(f"THR_CMD payloads are 8 bytes, got {len(a)} and {len(b)}")
        return self._send_pair(a, b)

    def _send_pair(self, a: bytes, b: bytes) -> SendResult:
        """The two command payloads on the bus (the link checked open, 8 bytes each)."""
        pair = self._pair
        if pair is not None and pair.raw_frames:
            # both in one call of the pair (the cycle's two frames), each accounted as
            # _send_msg does, in order
            ea, eb = pair.send_classic_pair(CMD_A_ID, a, CMD_B_ID, b, self.send_timeout_s)
            ra = self._sent_ok(CMD_A_ID, a) if ea is None else self._sent_failed(ea)
            rb = self._sent_ok(CMD_B_ID, b) if eb is None else self._sent_failed(eb)
        else:
            # two preallocated messages, their data replaced (python-can's backends copy or
            # pack a message on send; none keeps it)
            msg_a, msg_b = self._cmd_msgs
            msg_a.data[:] = a
            msg_b.data[:] = b
            ra = self._send_msg(msg_a, CMD_A_ID, a)
            rb = self._send_msg(msg_b, CMD_B_ID, b)
        if ra is SendResult.OK and rb is SendResult.OK:
            return SendResult.OK
        for r in (SendResult.ERROR, SendResult.TIMEOUT):
            if r is ra or r is rb:
                return r
        return SendResult.OK

    def _own_echo(self, arbitration_id: int, data: bytes) -> bool:
        """A frame this link sent, handed back by the bus (matched once)."""
        sent = self._sent
        ids = self._sent_ids
        for i in range(ECHO_MEMORY):
            if ids[i] == arbitration_id and sent[i] == data:
                ids[i] = -1
                return True
        return False

    def send_heartbeat(self, state: TopsideState) -> SendResult:
        """Send one TOPSIDE_HEARTBEAT (nominal 10 Hz)."""
        return self.send_frame(self.heartbeat_encoder.encode(state))

    def poll(self, now_s: float) -> list[TimestampedMessage]:
        """Drain up to ``max_rx_per_poll`` received frames without blocking; decoded, stamped
        with ``now_s`` (s). Unknown ids and malformed frames are counted and skipped."""
        self._check_open()
        pair = self._pair
        if pair is not None and pair.raw_frames:
            if not pair.waiting():  # most cycles: nothing came (one poll, no exception)
                self._rx_fault = False
                return []
            recv = pair.recv_raw
        else:
            recv = self._recv_message
        out: list[TimestampedMessage] = []
        decode = self.decoder.decode
        stats = self.stats
        rx_failed = False
        for _ in range(self.max_rx_per_poll):
            try:
                frame = recv()
            except (can.CanError, OSError) as exc:
                stats.rx_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                rx_failed = True
                break
            if frame is None:
                break
            stats.rx_frames += 1
            _ts, arb, flags, _dlc, data = frame
            if flags & FLAG_ERROR:
                stats.error_frames += 1
                continue
            ext = bool(flags & FLAG_EXTENDED)
            if not ext and arb < 0x180 and self._own_echo(arb, data):
                stats.own_echoes += 1  # topside ids only: drivers' frames are never ours
                continue
            value = decode(arb, data, is_extended_id=ext, is_remote_frame=bool(flags & FLAG_REMOTE))
            if value is None:
                stats.undecoded += 1
                continue
            out.append(TimestampedMessage(now_s, value))
        self._rx_fault = rx_failed
        return out

    def _recv_message(self) -> RawFrame | None:
        """python-can's ``recv(timeout=0)``, as :meth:`SocketPairBus.recv_raw` hands a frame
        (timestamp, id, the ``FLAG_*`` bits, DLC, data)."""
        msg = self._bus.recv(timeout=0.0)
        if msg is None:
            return None
        return msg.timestamp, msg.arbitration_id, message_flags(msg), msg.dlc, bytes(msg.data)

    def poll_statuses(self, now_s: float) -> list[tuple[float, DriverStatus]]:
        """Like :meth:`poll`, keeping only driver statuses: (host_time_s, DriverStatus)."""
        return [(t, m) for t, m in self.poll(now_s) if isinstance(m, DriverStatus)]

    def shutdown(self) -> None:
        """Shut the bus down. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._bus.shutdown()
        except (can.CanError, OSError) as exc:  # pragma: no cover - backend specific
            _log.warning("CAN bus shutdown failed: %s", exc)

    def __enter__(self) -> CanLink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.shutdown()
