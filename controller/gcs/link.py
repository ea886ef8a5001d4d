"""Transports of the ground-station bridge: bytes in and out, bounded and budgeted.

:class:`UdpLink` (``udpout:HOST:PORT``, ``udpin:HOST:PORT``) owns its socket instead of
pymavlink's ``mavudp``, which keeps every source address it ever heard from as a
destination. Here:

* **peers** are the sources of a *valid* packet (parsed, and correctly signed when a key
  is set: the caller says so with :meth:`UdpLink.note_valid`); the table is bounded
  (``max_peers``) and a peer expires after ``peer_timeout_s`` without a valid packet. With
  ``udpin`` the live peers are the telemetry destinations; with ``udpout`` the configured
  address is the destination, and a permanent peer;
* every datagram is charged to a **budget** before it is parsed: a peer has its own token
  bucket, every other source shares one ("the crowd"). A datagram over budget is read
  and dropped unparsed (counted): a flood from one source, or from thousands of new
  ports, costs one ``recvfrom`` per datagram and cannot starve a peer's share.

:class:`StreamLink` wraps pymavlink's serial and TCP transports (one peer, bytes).
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Budget",
    "Datagram",
    "LinkError",
    "StreamLink",
    "UdpLink",
    "open_link",
]

UDP_MAX = 65535


class LinkError(OSError):
    """The link named in the config cannot be opened."""


class Budget:
    """A token bucket: ``rate`` tokens per second up to ``burst``; time is passed in (s)."""

    __slots__ = ("burst", "rate", "t", "tokens")

    def __init__(self, rate: float, burst: float, t: float) -> None:
        self.rate = rate
        self.burst = burst
        self.tokens = burst
        self.t = t

    def take(self, now: float, n: float = 1.0) -> bool:
        """Spend ``n`` tokens if there are that many (after refilling to ``now``)."""
        dt = now - self.t
        if dt > 0.0:
            self.tokens = min(self.burst, self.tokens + dt * self.rate)
            self.t = now
        if self.tokens >= n:
            self.tokens -= n
            return True
        return False


@dataclass
class _Peer:
    addr: tuple[str, int]
    last_valid: float
    budget: Budget
    permanent: bool = False


@dataclass(frozen=True)
class Datagram:
    """A datagram within budget: its source and bytes."""

    source: tuple[str, int]
    data: bytes


class UdpLink:
    """A UDP socket with a bounded, expiring peer table and per-source budgets.

    Args:
        listen: True for ``udpin`` (bind ``host:port``, answer the peers), False for
            ``udpout`` (send to ``host:port``).
        host, port: the address of the config string.
        max_peers: most sources kept as peers (telemetry destinations with ``udpin``).
        peer_timeout_s: a peer without a valid packet for this long is dropped (s).
        peer_rate, peer_burst: each peer's budget (datagrams/s, datagrams).
        crowd_rate, crowd_burst: the budget all other sources share.
        now: the caller's clock at creation (s, monotonic).
    """

    def __init__(
        self,
        listen: bool,
        host: str,
        port: int,
        *,
        max_peers: int,
        peer_timeout_s: float,
        peer_rate: float,
        peer_burst: float,
        crowd_rate: float,
        crowd_burst: float,
        now: float,
    ) -> None:
        self.listen = listen
        self.max_peers = max_peers
        self.peer_timeout_s = peer_timeout_s
        self.peer_rate = peer_rate
        self.peer_burst = peer_burst
        self._crowd = Budget(crowd_rate, crowd_burst, now)
        self._peers: dict[tuple[str, int], _Peer] = {}
        self.dropped = 0  # datagrams over budget
        self.refused = 0  # valid packets from new sources while the table was full
        self.send_errors = 0
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError) as exc:
            raise LinkError(f"cannot resolve {host!r}: {exc}") from None
        family, _, _, _, sockaddr = infos[0]
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if listen:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind(sockaddr)
                self._dest: tuple[str, int] | None = None
            else:
                self._dest = (str(sockaddr[0]), int(sockaddr[1]))
                self.sock.bind((_local_for(self._dest[0], family), 0))
                self._peers[self._dest] = _Peer(self._dest, now, self._budget(now), True)
            self.sock.setblocking(False)
            with contextlib.suppress(OSError):  # room for a burst while the bridge is busy
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot open UDP {host}:{port}: {exc.strerror or exc}") from None

    def _budget(self, now: float) -> Budget:
        return Budget(self.peer_rate, self.peer_burst, now)

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def datagrams(self) -> bool:
        """Each read is one whole datagram: a parser must not carry bytes across reads."""
        return True

    # ---- receiving

    def receive(self, now: float, limit: int) -> list[Datagram]:
        """Up to ``limit`` datagrams read; those within their source's budget returned."""
        out: list[Datagram] = []
        peers = self._peers
        crowd = self._crowd
        recv = self.sock.recvfrom
        for _ in range(limit):
            try:
                data, addr = recv(UDP_MAX)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # ICMP port unreachable from an earlier send, …
                if exc.errno in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                    continue
                raise
            src = (str(addr[0]), int(addr[1]))
            peer = peers.get(src)
            ok = peer.budget.take(now) if peer is not None else crowd.take(now)
            if ok:
                out.append(Datagram(src, data))
            else:
                self.dropped += 1
        return out

    def note_valid(self, source: tuple[str, int], now: float) -> bool:
        """A valid (signed, with a key) packet came from ``source``: make or keep it a
        peer. False if the table is full of live peers (the source stays in the crowd)."""
        peer = self._peers.get(source)
        if peer is not None:
            peer.last_valid = now
            return True
        if len(self._peers) >= self.max_peers:
            self.expire(now)
            if len(self._peers) >= self.max_peers:
                self.refused += 1
                return False
        self._peers[source] = _Peer(source, now, self._budget(now))
        return True

    def expire(self, now: float) -> None:
        """Forget the peers without a valid packet for ``peer_timeout_s``."""
        limit = now - self.peer_timeout_s
        gone = [a for a, p in self._peers.items() if not p.permanent and p.last_valid < limit]
        for a in gone:
            del self._peers[a]

    @property
    def peers(self) -> list[tuple[str, int]]:
        return list(self._peers)

    # ---- sending

    @property
    def destinations(self) -> list[tuple[str, int]]:
        if self._dest is not None:
            return [self._dest]
        return list(self._peers)

    def send(self, buf: bytes) -> int:
        """Send ``buf`` to every destination; returns how many sends failed."""
        failed = 0
        for dest in self.destinations:
            try:
                self.sock.sendto(buf, dest)
            except (BlockingIOError, InterruptedError, OSError):
                failed += 1
        self.send_errors += failed
        return failed

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


def _local_for(dest_host: str, family: int) -> str:
    """The address to bind a ``udpout`` socket to: loopback for a loopback destination."""
    try:
        if ipaddress.ip_address(dest_host).is_loopback:
            return "::1" if family == socket.AF_INET6 else "127.0.0.1"
    except ValueError:
        pass
    return "::" if family == socket.AF_INET6 else "0.0.0.0"


class StreamLink:
    """A serial port or TCP connection through pymavlink (one peer, a byte stream)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.dropped = 0
        self.refused = 0
        self.send_errors = 0

    def fileno(self) -> int:
        fd = getattr(self.conn, "fd", None)
        if fd is None:
            fd = self.conn.port.fileno()
        return int(fd)

    @property
    def local_address(self) -> tuple[str, int] | None:
        port = getattr(self.conn, "port", None)
        try:
            host, p = port.getsockname()[:2]  # type: ignore[union-attr]
        except (AttributeError, OSError, ValueError):
            return None
        return str(host), int(p)

    @property
    def datagrams(self) -> bool:
        return False

    def receive(self, now: float, limit: int) -> list[Datagram]:
        out: list[Datagram] = []
        for _ in range(max(1, limit // 64)):
            data = self.conn.recv(4096)
            if not data:
                break
            out.append(Datagram(("stream", 0), bytes(data)))
        return out

    def note_valid(self, source: tuple[str, int], now: float) -> bool:
        return True

    def expire(self, now: float) -> None:
        return

    @property
    def peers(self) -> list[tuple[str, int]]:
        return [("stream", 0)]

    def send(self, buf: bytes) -> int:
        try:
            self.conn.write(buf)
        except OSError:
            self.send_errors += 1
            return 1
        return 0

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


def open_link(
    address: str,
    *,
    max_peers: int,
    peer_timeout_s: float,
    peer_rate: float,
    peer_burst: float,
    crowd_rate: float,
    crowd_burst: float,
    now: float,
    pymavlink_open: Callable[[str], Any] | None = None,
) -> UdpLink | StreamLink:
    """The link for a pymavlink-style address string (``udpout:``, ``udpin:``, ``udp:``,
    ``tcp:``, ``tcpin:``, a serial device). Raises :class:`LinkError`."""
    kind, sep, rest = address.partition(":")
    if sep and kind in ("udpin", "udpout", "udp"):
        host, sep2, port_s = rest.rpartition(":")
        try:
            port = int(port_s)
        except ValueError:
            port = -1
        if not sep2 or not host or not 0 <= port <= 65535:
            raise LinkError(f"{address!r}: expected {kind}:HOST:PORT")
        return UdpLink(kind != "udpout", host.strip("[]"), port, max_peers=max_peers,
                       peer_timeout_s=peer_timeout_s, peer_rate=peer_rate,
                       peer_burst=peer_burst, crowd_rate=crowd_rate, crowd_burst=crowd_burst,
                       now=now)  # fmt: skip
    if pymavlink_open is None:
        raise LinkError(f"{address!r}: only udpin/udpout links are available here")
    try:
        conn = pymavlink_open(address)
    except Exception as exc:  # pymavlink raises many types for a bad address
        raise LinkError(f"cannot open {address!r}: {exc}") from None
    return StreamLink(conn)

