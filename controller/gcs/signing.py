"""MAVLink 2 message signing as the spec keeps it: one timestamp per stream.

A stream is (system id, component id, link id) of the sender. A signed packet is
accepted when its signature is right (checked *first*: pymavlink records a stream's
timestamp before it checks the signature, so one forged packet could lock the real
ground station out) and its timestamp is newer than its own stream's last one. A stream
seen for the first time may start at most :data:`NEW_STREAM_WINDOW` behind our clock
(a replay of an old capture is refused).

Unlike pymavlink and the C library, a received timestamp never moves *our* timestamp or
any other stream's: one stream stamped a day ahead (by a key holder whose clock is
wrong) only moves its own, the others are unaffected. Our outgoing timestamp follows
our clock (10 µs units since 2015-01-01 UTC), one count more per packet if packets come
faster than the clock.

The stream table is bounded (:data:`MAX_STREAMS`, least recently used forgotten); only
correctly signed packets make entries, so only a key holder can fill it.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

__all__ = [
    "MAX_STREAMS",
    "NEW_STREAM_WINDOW",
    "SIGNING_EPOCH_S",
    "SigningPolicy",
    "SigningStats",
    "signing_timestamp",
]

#: MAVLink signing timestamps count 10 µs units from 2015-01-01 00:00 UTC.
SIGNING_EPOCH_S = 1420070400
#: A new stream may start at most this far behind our clock (10 µs units: 60 s).
NEW_STREAM_WINDOW = 6_000_000
#: Streams remembered at most.
MAX_STREAMS = 64


def signing_timestamp(unix_s: float) -> int:
    """``unix_s`` (s since 1970, UTC) as a signing timestamp (10 µs since 2015)."""
    return int((max(unix_s, SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 1e5)


@dataclass
class SigningStats:
    good: int = 0
    wrong_key: int = 0
    replay: int = 0  # not newer than the stream's last, or a new stream too far behind


class SigningPolicy:
    """Checks incoming signatures and stamps outgoing packets for one key.

    Args:
        key: the 32-byte secret.
        unix_clock: wall clock (s since 1970) for our timestamp, injected for tests.
    """

    def __init__(self, key: bytes, unix_clock: Callable[[], float]) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        self.key = key
        self.unix_clock = unix_clock
        self.streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self.stats = SigningStats()
        self._last_out = 0

    def check(self, msgbuf: bytes | bytearray, src_system: int, src_component: int) -> bool:
        """pymavlink's ``check_signature`` hook: True to accept the signed packet."""
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        ts = tlow + (thigh << 32)
        digest = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            self.stats.wrong_key += 1
            return False
        stream = (src_system, src_component, link_id)
        last = self.streams.get(stream)
        if last is None:
            if ts + NEW_STREAM_WINDOW < signing_timestamp(self.unix_clock()):
                self.stats.replay += 1
                return False
        elif ts <= last:
            self.stats.replay += 1
            return False
        self.streams[stream] = ts
        self.streams.move_to_end(stream)
        while len(self.streams) > MAX_STREAMS:
            self.streams.popitem(last=False)
        self.stats.good += 1
        return True

    def next_timestamp(self) -> int:
        """Our timestamp for the next packet: the clock, strictly increasing."""
        ts = max(signing_timestamp(self.unix_clock()), self._last_out + 1)
        self._last_out = ts
        return ts
