"""A python-can bus between two endpoints over a Unix socket pair: CAN across processes
without root, SocketCAN or a network.

    a, b = SocketPairBus.pair()                    # both ends in this process
    sa, sb = socket_pair()                         # or: one end for a child process …
    subprocess.Popen([..., "--can", f"socketpair:{sb.fileno()}"], pass_fds=(sb.fileno(),))
    bus = can.Bus(interface="socketpair", channel=sa.fileno())   # … through python-can

Each frame is one ``SOCK_SEQPACKET`` datagram (a 16-byte header, then the data bytes), so
frame boundaries hold and a frame is never torn. What one end sends the other receives, in
order; nothing else sees it (two nodes, as a point-to-point CAN segment: a simulator that
stands for several nodes dispatches among them itself). The kernel's socket buffer is the
bus's transmit queue: bounded, so a peer that stops reading makes :meth:`send` wait up to
its ``timeout`` and then raise :class:`can.CanTimeoutError` (``timeout=0``: at once),
never block for ever unless asked to with ``timeout=None``. A peer that is gone makes
``send`` and ``recv`` raise :class:`can.CanOperationError`. One send is one system call,
as on SocketCAN; no Python-level copy per receiver (python-can's ``virtual`` deep-copies
every frame for each receiver and does not cross processes).

Timestamps are the sender's ``time.time()`` (s, the same clock in every process of the
machine), as python-can's ``virtual`` sets them. Classic and FD frames, standard and
extended identifiers, remote and error frames all cross; ``receive_own_messages`` hands
an end its own frames too (marked ``is_rx = False``). Registered with python-can as the
interface ``socketpair`` (entry point), its channel the file descriptor of one end.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import can

__all__ = ["FLAG_BRS", "FLAG_ERROR", "FLAG_ESI", "FLAG_EXTENDED", "FLAG_FD", "FLAG_REMOTE",
           "RawFrame", "RawFrameBus", "SocketPairBus", "message_flags", "socket_pair"]  # fmt: skip

# timestamp (s), arbitration id, flags, dlc, data length, 1 pad byte
_HEADER = struct.Struct("<dIBBBx")
_MAX_DATA = 64  # CAN FD
_DATAGRAM = _HEADER.size + _MAX_DATA
_EXT, _RTR, _ERR, _FD, _BRS, _ESI = (1 << i for i in range(6))
#: the flag bits of :meth:`SocketPairBus.recv_raw`'s frames
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, FLAG_FD = _EXT, _RTR, _ERR, _FD
FLAG_BRS, FLAG_ESI = _BRS, _ESI
#: a frame without a Message: (timestamp s, arbitration id, ``FLAG_*`` bits, DLC, data)
RawFrame = tuple[float, int, int, int, bytes]
_CLASSIC = 8  # data bytes of a classic frame
#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; Python's socket module does not name it)
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESPEC = struct.Struct("@qq")  # struct timespec: tv_sec, tv_nsec
_ANCILLARY = socket.CMSG_SPACE(_TIMESPEC.size)
#: the socket buffer of each end (bytes): the kernel doubles it and counts its own overhead
#: per datagram (≈ 0.7 KiB), so one direction holds ≈ 170 classic frames (measured here):
#: 85 cycles of the service's two command frames, 0.4 s at 200 Hz
SOCKET_BUFFER_BYTES = 64 * 1024


def message_flags(msg: can.Message) -> int:
    """A frame's flag bits in the datagram's header."""
    return ((_EXT if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0)
            | (_ERR if msg.is_error_frame else 0) | (_FD if msg.is_fd else 0)
            | (_BRS if msg.bitrate_switch else 0)
            | (_ESI if msg.error_state_indicator else 0))  # fmt: skip


@runtime_checkable
class RawFrameBus(Protocol):
    """A bus that can send and receive classic frames without a :class:`can.Message` each:
    :class:`SocketPairBus`, and the wrappers that keep its path (the HIL's fault injection,
    the CAN traffic log). :class:`~firmware_iface.can_link.CanLink` uses it while
    :attr:`raw_frames` says so, python-can's ``send`` / ``recv`` otherwise."""

    @property
    def raw_frames(self) -> bool:
        """:meth:`send_classic` and :meth:`recv_raw` may stand for ``send`` and
        ``recv(timeout=0)`` now (no filter set, on this bus or any it wraps)."""
        ...

    def send_classic(self, arbitration_id: int, data: bytes,
                     timeout: float | None = None) -> None: ...  # fmt: skip

    def send_classic_pair(self, id_a: int, a: bytes, id_b: int, b: bytes,
                          timeout: float | None = None
                          ) -> tuple[Exception | None, Exception | None]:  # fmt: skip
        """``send_classic(id_a, a)``, then ``send_classic(id_b, b)`` whatever the first
        did: what each raised (``can.CanError`` or ``OSError``), or None where it went."""
        ...

    def recv_raw(self) -> RawFrame | None: ...

    def waiting(self) -> bool:
        """A frame may wait for :meth:`recv_raw` (or the socket hung up, failed or was
        closed: :meth:`recv_raw` then raises): False means it would return None now."""
        ...


def _parse(data: bytes, kernel_ts: float | None) -> tuple[float, int, int, int, bytes]:
    """A received datagram's (timestamp s, arbitration id, flags, DLC, data); the kernel's
    stamp stands for the sender's when there is one. Raises CanOperationError for the
    peer's end of file and for a datagram too short to be a frame."""
    if not data:
        raise can.CanOperationError("socketpair: the other end is closed")
    if len(data) < _HEADER.size:
        raise can.CanOperationError(f"socketpair: a {len(data)}-byte datagram is no frame")
    ts, arb, flags, dlc, n = _HEADER.unpack_from(data)
    payload = data[_HEADER.size : _HEADER.size + n]
    return (ts if kernel_ts is None else kernel_ts), arb, flags, dlc, payload


def _one(send: Callable[[int, bytes, float | None], None], arbitration_id: int, data: bytes,
         timeout: float | None) -> Exception | None:  # fmt: skip
    """What ``send(arbitration_id, data, timeout)`` raised (a CAN or OS error), or None."""
    try:
        send(arbitration_id, data, timeout)
    except (can.CanError, OSError) as exc:
        return exc
    return None


def socket_pair(buffer_bytes: int = SOCKET_BUFFER_BYTES) -> tuple[socket.socket, socket.socket]:
    """Two connected ``AF_UNIX`` ``SOCK_SEQPACKET`` sockets, close-on-exec (pass one end to
    a child with ``pass_fds``), each with ``buffer_bytes`` of send and receive buffer."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for s in (a, b):
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, buffer_bytes)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, buffer_bytes)
    return a, b


class SocketPairBus(can.BusABC):
    """One end of a socket-pair CAN bus (see the module docstring).

    Args:
        channel: the end: a connected ``SOCK_SEQPACKET`` socket, or its file descriptor
            (an int, or its decimal text as given on a command line). The bus owns it and
            closes it on :meth:`shutdown`.
        receive_own_messages: this end's own frames come back from :meth:`recv` too.
        kernel_timestamps: a received frame's timestamp is the kernel's (the moment the
            datagram was queued, ``SO_TIMESTAMPNS``, ``time.time()``'s clock), as SocketCAN
            stamps a frame, not the sender's ``time.time()`` before it sent.
    """

    def __init__(
        self,
        channel: socket.socket | int | str | None = None,
        *,
        receive_own_messages: bool = False,
        kernel_timestamps: bool = False,
        can_filters: can.typechecking.CanFilters | None = None,
        **kwargs: Any,
    ) -> None:
        if channel is None:
            raise can.CanInitializationError("socketpair: give the socket (or its fd) as channel")
        try:
            if isinstance(channel, socket.socket):
                sock = channel
            else:
                fd = int(channel)
                sock = socket.socket(fileno=fd)
        except (ValueError, OSError) as exc:
            raise can.CanInitializationError(f"socketpair: bad channel {channel!r}: {exc}") from exc
        if sock.family != socket.AF_UNIX or sock.type != socket.SOCK_SEQPACKET:
            raise can.CanInitializationError(
                f"socketpair: channel {channel!r} is not an AF_UNIX SOCK_SEQPACKET socket")
        sock.setblocking(False)
        self._kernel_ts = kernel_timestamps
        if kernel_timestamps:
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            except OSError as exc:
                raise can.CanInitializationError(
                    f"socketpair: no kernel timestamps here: {exc}") from exc
        self._sock = sock
        self._fd = sock.fileno()
        self.channel_info = f"socketpair fd {self._fd}"
        self._own = receive_own_messages
        self._own_queue: deque[can.Message] = deque(maxlen=4096)
        self._tx = bytearray(_DATAGRAM)
        # send_classic's datagrams: the header and 0..8 data bytes of _tx (never resized)
        self._tx_views = [memoryview(self._tx)[: _HEADER.size + n] for n in range(_CLASSIC + 1)]
        # waiting(): one poll(2) of the socket, 4× cheaper here than an empty receive's
        # BlockingIOError, which most control cycles would otherwise pay
        self._poller = select.poll()
        self._poller.register(self._fd, select.POLLIN)
        self._closed = False
        super().__init__(channel=self._fd, can_filters=can_filters, **kwargs)

    @classmethod
    def pair(cls, **kwargs: Any) -> tuple[SocketPairBus, SocketPairBus]:
        """Both ends of a new bus, in this process."""
        a, b = socket_pair()
        return cls(a, **kwargs), cls(b, **kwargs)

    def fileno(self) -> int:
        """The socket's descriptor: readable when a frame waits (python-can's Notifier)."""
        return self._fd

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame; wait at most ``timeout`` s for room in the queue (None: block)."""
        if self._closed:
            raise can.CanOperationError("socketpair: the bus is shut down")
        n = len(msg.data) if not msg.is_remote_frame else 0
        if n > _MAX_DATA:
            raise can.CanOperationError(f"socketpair: {n} data bytes (at most {_MAX_DATA})")
        flags = message_flags(msg)
        buf = self._tx
        ts = time.time()
        _HEADER.pack_into(buf, 0, ts, msg.arbitration_id, flags, msg.dlc, n)
        if n:
            buf[_HEADER.size:_HEADER.size + n] = msg.data[:n]
        view = memoryview(buf)[:_HEADER.size + n]
        try:
            self._send_datagram(view, timeout)
        finally:
            view.release()
        if self._own:
            own = can.Message(timestamp=ts, arbitration_id=msg.arbitration_id,
                              is_extended_id=msg.is_extended_id,
                              is_remote_frame=msg.is_remote_frame,
                              is_error_frame=msg.is_error_frame, dlc=msg.dlc,
                              data=bytes(msg.data[:n]), is_fd=msg.is_fd,
                              bitrate_switch=msg.bitrate_switch,
                              error_state_indicator=msg.error_state_indicator,
                              channel=self._fd, is_rx=False)  # fmt: skip
            self._own_queue.append(own)

    # ---- without a can.Message (CanLink's hot path; the same datagrams, tested byte for byte)

    @property
    def receives_own_messages(self) -> bool:
        """This end's own frames come back from :meth:`recv` and :meth:`recv_raw`."""
        return self._own

    @property
    def raw_frames(self) -> bool:
        """:meth:`send_classic` and :meth:`recv_raw` may stand for :meth:`send` and
        ``recv(timeout=0)``: no filters are set (they match on a Message)."""
        return not self.filters

    def send_classic(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        """:meth:`send` of a classic data frame with a standard id (0..8 bytes, DLC = length)
        without building a Message: the same datagram, the same errors."""
        if self._closed:
            raise can.CanOperationError("socketpair: the bus is shut down")
        n = len(data)
        if n > _CLASSIC:
            raise can.CanOperationError(f"socketpair: {n} data bytes in a classic frame")
        buf = self._tx
        ts = time.time()
        _HEADER.pack_into(buf, 0, ts, arbitration_id, 0, n, n)
        buf[_HEADER.size : _HEADER.size + n] = data
        self._send_datagram(self._tx_views[n], timeout)
        if self._own:
            self._own_queue.append(can.Message(timestamp=ts, arbitration_id=arbitration_id,
                                               is_extended_id=False, dlc=n, data=bytes(data),
                                               channel=self._fd, is_rx=False))  # fmt: skip

    def waiting(self) -> bool:
        """A frame (or an own frame) waits, or the socket has an event that makes
        :meth:`recv_raw` raise (the peer gone, an error, the bus shut down); False: none.
        Never blocks, never raises."""
        if self._own_queue or self._closed:
            return True
        try:
            return bool(self._poller.poll(0))
        except OSError:  # (EINTR: let recv_raw look)
            return True

    def send_classic_pair(self, id_a: int, a: bytes, id_b: int, b: bytes,
                          timeout: float | None = None
                          ) -> tuple[Exception | None, Exception | None]:  # fmt: skip
        """Two :meth:`send_classic` calls in one (the control cycle's two command frames):
        the second is sent whatever the first did; returns what each raised, or None."""
        if self._own or self._closed:  # (rare: the general path)
            return _one(self.send_classic, id_a, a, timeout), _one(self.send_classic, id_b,
                                                                   b, timeout)  # fmt: skip
        na, nb = len(a), len(b)
        if na > _CLASSIC or nb > _CLASSIC:
            return _one(self.send_classic, id_a, a, timeout), _one(self.send_classic, id_b,
                                                                   b, timeout)  # fmt: skip
        buf = self._tx
        hs = _HEADER.size
        _HEADER.pack_into(buf, 0, time.time(), id_a, 0, na, na)
        buf[hs : hs + na] = a
        ea: Exception | None = None
        try:
            self._send_datagram(self._tx_views[na], timeout)
        except (can.CanError, OSError) as exc:
            ea = exc
        _HEADER.pack_into(buf, 0, time.time(), id_b, 0, nb, nb)
        buf[hs : hs + nb] = b
        try:
            self._send_datagram(self._tx_views[nb], timeout)
        except (can.CanError, OSError) as exc:
            return ea, exc
        return ea, None

    def recv_raw(self) -> RawFrame | None:
        """The next waiting frame as ``(timestamp s, arbitration id, flags, DLC, data)``, or
        None at once when none waits: ``recv(timeout=0)`` without a Message. ``flags``: the
        ``FLAG_*`` bits. Raises as :meth:`recv` does (the peer gone, a datagram that is no
        frame). Filters are not applied: see :attr:`raw_frames`."""
        if self._closed:
            raise can.CanOperationError("socketpair: the bus is shut down")
        if self._own_queue:
            m = self._own_queue.popleft()
            return m.timestamp, m.arbitration_id, message_flags(m), m.dlc, bytes(m.data)
        try:
            data, kts = self._recv1(self._sock)
        except BlockingIOError:
            return None
        except OSError as exc:
            raise can.CanOperationError(f"socketpair: receive failed: {exc}") from exc
        return _parse(data, kts)

    def _send_datagram(self, view: memoryview, timeout: float | None) -> None:
        sock = self._sock
        try:
            sock.send(view)
            return
        except BlockingIOError:
            pass
        except OSError as exc:
            raise can.CanOperationError(f"socketpair: send failed: {exc}") from exc
        # the queue is full: wait for room
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0.0:
                raise can.CanTimeoutError("socketpair: transmit queue full (the peer is not "
                                          "reading)")
            try:
                _r, w, _x = select.select([], [self._fd], [], left)
            except (OSError, ValueError) as exc:
                raise can.CanOperationError(f"socketpair: {exc}") from exc
            if not w:
                continue
            try:
                sock.send(view)
                return
            except BlockingIOError:
                continue
            except OSError as exc:
                raise can.CanOperationError(f"socketpair: send failed: {exc}") from exc

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._closed:
            raise can.CanOperationError("socketpair: the bus is shut down")
        if self._own_queue:
            return self._own_queue.popleft(), False
        sock = self._sock
        try:
            data, kts = self._recv1(sock)
        except BlockingIOError:
            if timeout is not None and timeout <= 0.0:
                return None, False
            try:
                r, _w, _x = select.select([self._fd], [], [], timeout)
            except (OSError, ValueError) as exc:
                raise can.CanOperationError(f"socketpair: {exc}") from exc
            if not r:
                return None, False
            try:
                data, kts = self._recv1(sock)
            except BlockingIOError:
                return None, False
            except OSError as exc:
                raise can.CanOperationError(f"socketpair: receive failed: {exc}") from exc
        except OSError as exc:
            raise can.CanOperationError(f"socketpair: receive failed: {exc}") from exc
        ts, arb, flags, dlc, payload = _parse(data, kts)
        msg = can.Message(timestamp=ts, arbitration_id=arb, is_extended_id=bool(flags & _EXT),
                          is_remote_frame=bool(flags & _RTR), is_error_frame=bool(flags & _ERR),
                          dlc=dlc, data=payload if payload else None,
                          is_fd=bool(flags & _FD), bitrate_switch=bool(flags & _BRS),
                          error_state_indicator=bool(flags & _ESI), channel=self._fd,
                          is_rx=True, check=False)  # fmt: skip
        return msg, False

    def _recv1(self, sock: socket.socket) -> tuple[bytes, float | None]:
        """One datagram (raises BlockingIOError when none waits) and, with kernel
        timestamps on, the kernel's stamp of it (s)."""
        if not self._kernel_ts:
            return sock.recv(_DATAGRAM), None
        data, anc, _flags, _addr = sock.recvmsg(_DATAGRAM, _ANCILLARY)
        for level, kind, payload in anc:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                sec, nsec = _TIMESPEC.unpack_from(payload)
                return data, sec + nsec * 1e-9
        return data, None

    def shutdown(self) -> None:
        """Close this end (the peer then gets CanOperationError). Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._sock.close()
        finally:
            super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []  # a socket pair is made, not found

