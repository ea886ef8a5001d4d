"""The vehicle's own telemetry log, in MAVLink's ``.tlog`` format.

A tlog is the packets one after another, each preceded by the time it passed as a
big-endian uint64 of microseconds since 1970 (what MAVProxy writes, and what pymavlink's
``mavutil.mavlink_connection("x.tlog")``, ``mavlogdump.py`` and MAVExplorer read). The
bridge logs every packet it sends and every packet it accepted (after the signature
check): rejected and over-budget packets are counted, not logged, so a flood cannot
fill the disk. The file stops growing at ``max_bytes`` (the packets after are counted
as dropped); it is written by the bridge, never by the control loop, in 64 KiB blocks.
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path
from typing import BinaryIO

__all__ = ["TlogWriter"]

log = logging.getLogger("rov.gcs")
_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends ``(µs since 1970, packet)`` records to ``path``.

    Raises:
        OSError: the file cannot be created (the caller decides whether that is fatal).
    """

    def __init__(self, path: str | Path, max_bytes: int) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO | None = open(self.path, "ab", buffering=65536)  # noqa: SIM115
        self.written = self.path.stat().st_size
        self.packets = 0
        self.dropped = 0
        self._full_logged = False

    def write(self, unix_s: float, packet: bytes | bytearray) -> None:
        f = self._f
        if f is None:
            self.dropped += 1
            return
        n = 8 + len(packet)
        if self.written + n > self.max_bytes:
            self.dropped += 1
            if not self._full_logged:
                self._full_logged = True
                log.warning("MAVLink: tlog %s reached %d bytes: not logging more",
                            self.path, self.max_bytes)  # fmt: skip
            return
        try:
            f.write(_STAMP.pack(int(unix_s * 1e6)))
            f.write(packet)
        except OSError as exc:
            self.dropped += 1
            log.error("MAVLink: tlog %s: %s; not logging more", self.path, exc)
            self.close()
            return
        self.written += n
        self.packets += 1

    def flush(self) -> None:
        if self._f is not None:
            try:
                self._f.flush()
            except OSError as exc:
                log.error("MAVLink: tlog %s: %s", self.path, exc)

    def close(self) -> None:
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()
            except OSError as exc:
                log.error("MAVLink: tlog %s: %s", self.path, exc)
