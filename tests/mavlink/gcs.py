"""Test rig: a pymavlink ground station on loopback UDP and a real-time pacer for the Harness."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from hil_sim.harness import Harness

M = mavlink2
#: characters in one STATUSTEXT (MAVLink common.xml); a shorter chunk ends a chunked text
STATUSTEXT_CHUNK = 50


class GcsClient:
    """A ground station: ``udpin`` on a free 127.0.0.1 port, a receive thread that keeps
    every message with its arrival time, and a heartbeat at ``heartbeat_hz`` (toggle
    :attr:`heartbeat`)."""

    def __init__(
        self,
        key: bytes | None = None,
        sysid: int = 255,
        compid: int = 190,
        heartbeat_hz: float = 2.0,
        accept_unsigned: bool = True,
        address: str = "udpin:127.0.0.1:0",
    ) -> None:
        """``address``: where the GCS listens (default: a free port) or, ``udpout:…``, the
        vehicle's own port when the vehicle listens."""
        self.conn = mavutil.mavlink_connection(
            address, source_system=sysid, source_component=compid, dialect="ardupilotmega",
        )  # fmt: skip
        if address.startswith("udpout:"):  # bind now, so that our port is known
            self.conn.port.bind(("127.0.0.1", 0))
        assert isinstance(self.conn.mav, mavlink2.MAVLink)
        self.port: int = self.conn.port.getsockname()[1]
        self.ids = (sysid, compid)
        if key is not None:
            cb = (lambda mav, msg_id: True) if accept_unsigned else None
            self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=cb)
        self.mav: Any = self.conn.mav
        self.heartbeat = True
        self.heartbeat_hz = heartbeat_hz
        self.last_heartbeat_sent = -1.0
        self.received: list[tuple[float, Any]] = []
        self._lock = threading.Lock()  # one sender at a time (seq, signing timestamp)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def address(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeat and now >= next_hb:
                next_hb = now + 1.0 / self.heartbeat_hz
                self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                    0, 0, M.MAV_STATE_ACTIVE))  # fmt: skip
                self.last_heartbeat_sent = now
            if self.conn.select(0.005):
                while True:
                    m = self.conn.recv_msg()
                    if m is None:
                        break
                    with self._lock:
                        self.received.append((time.monotonic(), m))

    def send(self, msg: Any) -> None:
        with self._lock:
            self.mav.send(msg)

    def send_raw(self, buf: bytes) -> None:
        with self._lock:
            self.conn.write(buf)

    def messages(self, typ: str, since: float = 0.0) -> list[Any]:
        with self._lock:
            return [m for t, m in self.received if t >= since and m.get_type() == typ]

    def stamped(self, typ: str, since: float = 0.0) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.received if t >= since and m.get_type() == typ]

    def texts(self, since: float = 0.0, complete: bool = False) -> list[str]:
        """STATUSTEXTs since ``since``, MAVLink 2 chunks (same ``id``) joined, in order.
        ``complete``: only the texts whose last chunk (shorter than 50 characters) came; a
        chunked text is otherwise returned as far as it has come."""
        out: list[str] = []
        done: list[bool] = []
        open_: dict[int, int] = {}  # text id → index in out
        for m in self.messages("STATUSTEXT", since):
            tid = getattr(m, "id", 0)
            if tid == 0:
                out.append(m.text)
                done.append(True)
                continue
            if getattr(m, "chunk_seq", 0) == 0 or tid not in open_:
                open_[tid] = len(out)
                out.append(m.text)
                done.append(False)
            else:
                out[open_[tid]] += m.text
            done[open_[tid]] = len(m.text) < STATUSTEXT_CHUNK
        return [t for t, d in zip(out, done, strict=True) if d or not complete]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


class Pacer:
    """Steps the harness at its service rate in wall-clock time (so that the bridge's
    wall-clock schedule and the loop agree), at most ``burst`` cycles per call."""

    def __init__(self, h: Harness, burst: int = 10) -> None:
        self.h = h
        self.burst = burst
        self.t0 = time.monotonic()
        self.done = 0

    def tick(self) -> None:
        target = int((time.monotonic() - self.t0) * self.h.service.rate_hz)
        n = min(target - self.done, self.burst)
        if n > 0:
            self.h.step(n)
            self.done += n
        if target - self.done > 4 * self.burst:  # slower than real time: do not pile up
            self.done = target

    def run(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.tick()
            time.sleep(0.001)

    def until(self, pred: Callable[[], object], timeout: float, what: str = "") -> float:
        """Step until ``pred()`` is true; returns the wall time it took. Fails on timeout."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            self.tick()
            if pred():
                return time.monotonic() - t0
            time.sleep(0.001)
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what or pred}")


class Injector:
    """Raw packets to the bridge from any system id, signed with any key (or none)."""

    def __init__(
        self,
        to: tuple[str, int],
        key: bytes | None = None,
        sysid: int = 255,
        compid: int = 190,
        link_id: int = 0,
    ) -> None:
        import socket

        self.to = to
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav: Any = mavlink2.MAVLink(None, sysid, compid)
        if key is not None:
            sg = self.mav.signing
            sg.secret_key = key
            sg.sign_outgoing = True
            sg.link_id = link_id
            sg.timestamp = int((time.time() - 1420070400) * 1e5)

    def pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg_or_bytes: Any) -> bytes:
        buf = msg_or_bytes if isinstance(msg_or_bytes, bytes) else self.pack(msg_or_bytes)
        self.sock.sendto(buf, self.to)
        return buf

    def close(self) -> None:
        self.sock.close()
