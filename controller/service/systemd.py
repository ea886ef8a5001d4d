"""systemd's notify protocol (sd_notify), without a dependency.

With ``Type=notify`` and ``WatchdogSec=`` in the unit, systemd sets ``NOTIFY_SOCKET``
and ``WATCHDOG_USEC``. The control loop itself calls :meth:`SdNotifier.watchdog` every
cycle; the notifier pings at half the watchdog interval, so a stalled loop stops the
pings and systemd restarts the service. Outside systemd every call is a no-op.
"""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger("rov.service.systemd")


class SdNotifier:
    """Send READY/WATCHDOG/STATUS/STOPPING datagrams to ``$NOTIFY_SOCKET``."""

    def __init__(self, environ: dict[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self._addr = env.get("NOTIFY_SOCKET", "")
        self._sock: socket.socket | None = None
        usec = env.get("WATCHDOG_USEC", "")
        self.watchdog_interval_s = int(usec) / 1e6 if usec.isdigit() and int(usec) > 0 else 0.0
        self._last_ping = -1e18
        self.errors = 0
        if self._addr:
            addr = self._addr
            if addr.startswith("@"):
                addr = "\0" + addr[1:]  # abstract namespace
            self._sockaddr = addr
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError as exc:
                log.warning("systemd notify socket unavailable: %s", exc)
                self._sock = None

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def _send(self, msg: str) -> None:
        if self._sock is None:
            return
        try:
            self._sock.sendto(msg.encode(), self._sockaddr)
        except OSError:
            self.errors += 1

    def ready(self, status: str = "") -> None:
        self._send("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, status: str) -> None:
        self._send(f"STATUS={status}")

    def stopping(self) -> None:
        self._send("STOPPING=1")

    def watchdog(self, now: float) -> None:
        """Called from the loop every cycle; pings at half the watchdog interval."""
        if self._sock is None or self.watchdog_interval_s <= 0.0:
            return
        if now - self._last_ping >= 0.5 * self.watchdog_interval_s:
            self._last_ping = now
            self._send("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
