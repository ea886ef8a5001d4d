"""Serial transport to the sensor board: pyserial in, :class:`BoardFrame` out (thin).

Everything about bytes lives in :mod:`firmware_iface.board_protocol`; this module only moves
bytes and attaches the host receive time it is given. The port is opened with
``serial.serial_for_url(url, baudrate=..., timeout=0)`` so ``/dev/ttyUSB0``, a pty path,
``loop://`` and ``socket://host:port`` all work unchanged.

Failure policy: opening fails loudly (:class:`~firmware_iface.errors.LinkError`); after
that, a port that vanishes (``SerialException``/``OSError``) never raises out of
:meth:`SerialLink.poll` or :meth:`SerialLink.write`: it is counted, logged once, and
reported as ``state == LinkState.DOWN`` until :meth:`SerialLink.reopen` succeeds.
"""

from __future__ import annotations

import contextlib
import enum
import logging
import os
import select
import termios
from types import TracebackType
from typing import NamedTuple

import serial

from firmware_iface.board_protocol import BoardDecoder, BoardFrame
from firmware_iface.errors import LinkClosedError, LinkError

__all__ = ["DEFAULT_BAUDRATE", "LinkState", "SerialLink", "SerialLinkStats", "TimestampedFrame"]

_log = logging.getLogger("rov.link.serial")

DEFAULT_BAUDRATE = 921_600  # Bd, 8N1 (docs/protocol.md §1.7)
DEFAULT_MAX_READ_BYTES = 16_384  # bytes per poll(); ≈ 0.18 s of a saturated 921600 Bd line
DEFAULT_WRITE_TIMEOUT_S = 0.05  # s


class LinkState(enum.Enum):
    """State of a transport."""

    UP = "up"
    DOWN = "down"  # the port failed; poll() returns [] until reopen() succeeds
    CLOSED = "closed"  # close() was called


class TimestampedFrame(NamedTuple):
    """A decoded frame and the host time (s, caller's clock) of the poll that received it."""

    host_time_s: float
    frame: BoardFrame


class SerialLinkStats:
    """Transport counters of a :class:`SerialLink` (decoder counters: ``link.decoder.stats``)."""

    __slots__ = ("bytes_read", "bytes_written", "link_down_events", "read_errors",
                 "reopen_attempts", "write_errors", "write_timeouts")

    def __init__(self) -> None:
        self.bytes_read = 0
        self.bytes_written = 0
        self.read_errors = 0  # SerialException/OSError in poll()
        self.write_errors = 0  # SerialException/OSError in write()
        self.write_timeouts = 0  # write() could not complete within write_timeout_s
        self.link_down_events = 0  # UP -> DOWN transitions
        self.reopen_attempts = 0

    def as_dict(self) -> dict[str, int]:
        """Snapshot for logging/telemetry."""
        return {k: getattr(self, k) for k in self.__slots__}

    def __repr__(self) -> str:
        return f"SerialLinkStats({self.as_dict()})"


class SerialLink:
    """Non-blocking serial link carrying the board protocol.

    ``poll(now_s)`` reads at most ``max_read_bytes`` of what the port holds, feeds the decoder
    and returns the completed frames stamped with ``now_s`` (s). Context manager; ``close()``
    is idempotent.
    """

    def __init__(
        self,
        url: str,
        baudrate: int = DEFAULT_BAUDRATE,
        *,
        decoder: BoardDecoder | None = None,
        max_read_bytes: int = DEFAULT_MAX_READ_BYTES,
        write_timeout_s: float = DEFAULT_WRITE_TIMEOUT_S,
    ) -> None:
        """Open ``url`` at ``baudrate`` (Bd, 8N1); :class:`LinkError` if it cannot be opened."""
        if max_read_bytes <= 0:
            raise ValueError("max_read_bytes must be > 0")
        self.url = url
        self.baudrate = int(baudrate)
        self.max_read_bytes = int(max_read_bytes)
        self.write_timeout_s = float(write_timeout_s)
        self.decoder = decoder if decoder is not None else BoardDecoder()
        self.stats = SerialLinkStats()
        self.last_error: str | None = None
        self._port: serial.SerialBase | None = None
        self._fd = -1  # a POSIX port's descriptor (read directly), or -1 (through pyserial)
        self._poller = select.poll()  # _fd's: POLLIN, or a hang-up or an error
        self._state = LinkState.DOWN
        try:
            self._port = self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial port {url!r}: {exc}") from exc
        self._state = LinkState.UP

    def _open(self) -> serial.SerialBase:
        port = serial.serial_for_url(
            self.url, baudrate=self.baudrate, bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
            timeout=0, write_timeout=self.write_timeout_s,
        )
        # a POSIX tty (a device or a pty: pyserial opens it O_NONBLOCK) is read with one
        # read(2) per poll; pyserial's read() adds an ioctl and a select() around it
        fd = getattr(port, "fd", None) if type(port).__module__ == "serial.serialposix" else None
        self._fd = fd if isinstance(fd, int) and fd >= 0 else -1
        if self._fd >= 0:
            # an empty read (most control cycles) is one poll(2): 4× cheaper here than the
            # read's EAGAIN, raised as BlockingIOError
            self._poller = select.poll()
            self._poller.register(self._fd, select.POLLIN)
            # VMIN = 1 (pyserial's timeout=0 sets 0): on a non-blocking tty an empty read is
            # then EAGAIN, one system call, where VMIN = 0 reads 0 bytes, empty or hung up
            # alike, and _read has to ask select() which. A hang-up still reads 0 bytes (or
            # fails with EIO), and if anything sets VMIN back, _read's select() still tells.
            with contextlib.suppress(termios.error, OSError):
                attrs = termios.tcgetattr(self._fd)
                attrs[6][termios.VMIN] = 1
                attrs[6][termios.VTIME] = 0
                termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        return port

    @property
    def state(self) -> LinkState:
        """UP, DOWN (port failed, see :attr:`last_error`) or CLOSED."""
        return self._state

    @property
    def link_up(self) -> bool:
        """True while the port is open and healthy."""
        return self._state is LinkState.UP

    def _down(self, exc: BaseException, what: str) -> None:
        self.last_error = f"{what}: {exc}"
        if self._state is LinkState.UP:
            self.stats.link_down_events += 1
            _log.warning("serial link %s down (%s)", self.url, self.last_error)
        self._state = LinkState.DOWN
        self._close_port()

    def _close_port(self) -> None:
        port, self._port = self._port, None
        self._fd = -1
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def _check_open(self) -> None:
        if self._state is LinkState.CLOSED:
            raise LinkClosedError(f"serial link {self.url!r} is closed")

    def poll(self, now_s: float) -> list[TimestampedFrame]:
        """Frames received since the last call, stamped with ``now_s`` (s). Never blocks."""
        data = self._read()
        if not data:
            return []
        return [TimestampedFrame(now_s, f) for f in self.decoder.feed(data)]

    def poll_arrays(self) -> int:
        """:meth:`poll` without a Python object per frame: the frames received since the last
        call are the first rows (returned: how many) of ``decoder.header`` and
        ``decoder.fields`` (:meth:`BoardDecoder.feed_arrays`), valid until the next poll.
        Never blocks."""
        data = self._read()
        return self.decoder.feed_arrays(data) if data else 0

    def _read(self) -> bytes:
        """What the port holds (at most ``max_read_bytes``), or b"". Never raises on a port
        failure: it is counted and the link goes DOWN."""
        self._check_open()
        port = self._port
        if port is None:
            return b""
        try:
            if self._fd >= 0:
                if not self._poller.poll(0):  # nothing there (a hang-up is an event)
                    return b""
                try:
                    data = os.read(self._fd, self.max_read_bytes)
                except BlockingIOError:  # nothing there
                    return b""
                if not data:
                    # nothing there (VMIN = VTIME = 0), or a hang-up. Readable now: bytes
                    # arrived since the read, or the port hung up; a second read tells them
                    # apart (pyserial: readable, then an empty read, is a hang-up)
                    if not select.select((self._fd,), (), (), 0.0)[0]:
                        return b""
                    try:
                        data = os.read(self._fd, self.max_read_bytes)
                    except BlockingIOError:
                        return b""
                    if not data:
                        raise serial.SerialException("device reports readiness to read but "
                                                     "returned no data (disconnected?)")
            else:
                # in_waiting is a byte count for real ports but only 0/1 for socket://, so
                # it only gates the read; with timeout=0 read() returns at once.
                data = port.read(self.max_read_bytes) if port.in_waiting > 0 else b""
        except (serial.SerialException, OSError) as exc:
            self.stats.read_errors += 1
            self._down(exc, "read")
            return b""
        self.stats.bytes_read += len(data)
        return data

    def write(self, data: bytes) -> bool:
        """Write ``data``; True if all bytes were written. Failures are counted, not raised."""
        self._check_open()
        port = self._port
        if port is None:
            return False
        try:
            n = port.write(data)
        except serial.SerialTimeoutException as exc:
            self.stats.write_timeouts += 1
            self.last_error = f"write: {exc}"
            return False
        except (serial.SerialException, OSError) as exc:
            self.stats.write_errors += 1
            self._down(exc, "write")
            return False
        written = len(data) if n is None else int(n)
        self.stats.bytes_written += written
        return written == len(data)

    def reopen(self) -> bool:
        """Try to open the port again (after DOWN, or to restart an UP link). True if UP.

        The decoder's partial frame and sequence history are reset; its counters are kept.
        """
        self._check_open()
        self.stats.reopen_attempts += 1
        self._close_port()
        try:
            self._port = self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            self.last_error = f"reopen: {exc}"
            self._state = LinkState.DOWN
            return False
        self.decoder.reset()
        self._state = LinkState.UP
        self.last_error = None
        _log.info("serial link %s up", self.url)
        return True

    def close(self) -> None:
        """Close the port. Idempotent; afterwards poll()/write() raise LinkClosedError."""
        if self._state is LinkState.CLOSED:
            return
        self._state = LinkState.CLOSED
        self._close_port()

    def __enter__(self) -> SerialLink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
