"""The boundary between the control loop's process and the ground-station bridge.

Three things cross it, and nothing else:

* the cycle snapshot (:class:`controller.gcs.snapshot.SharedSnapshot`, shared memory,
  written by the loop's hook, read by the bridge);
* typed messages over one duplex :func:`multiprocessing.Pipe`: requests from the bridge
  (:data:`Request`: arm, disarm, mode, target, pilot input, gain, failsafe report), each
  answered by a :class:`Reply`; events and loop figures from the service's side
  (:class:`Event`, :class:`LoopInfo`); start-up news from the bridge (:class:`Ready`,
  :class:`StartFailed`);
* the bridge's counters (:class:`StatusBlock`, shared memory, written by the bridge only).

Everything is plain data (frozen dataclasses of numbers, strings and enums), so the same
contract holds whether the bridge runs in a thread or in a child process, and another
part of the service (the run recorder) can be put behind the same kind of boundary.
The number of requests in flight is bounded by the bridge (``MAX_PENDING``), pilot input
is coalesced, and events are a bounded deque on the service's side: no side can make
the other's queue grow without bound.
"""

from __future__ import annotations

import contextlib
import math
import struct
from dataclasses import dataclass, fields
from multiprocessing import shared_memory

from controller.gcs.snapshot import attach_shared_memory
from controller.supervision.modes import VehicleMode

__all__ = [
    "Arm",
    "BridgeCounters",
    "Disarm",
    "Event",
    "GcsState",
    "LoopInfo",
    "Pilot",
    "Ready",
    "Reply",
    "ReportFailsafe",
    "Request",
    "SetGain",
    "SetMode",
    "SetTarget",
    "StartFailed",
    "StatusBlock",
]


# --------------------------------------------------------------------------- requests
# ``deadline``: the bridge's monotonic clock (s) after which the loop must not run it.


@dataclass(frozen=True, slots=True)
class Arm:
    id: int
    deadline: float
    mode: VehicleMode  # the mode arming enters


@dataclass(frozen=True, slots=True)
class Disarm:
    id: int
    deadline: float


@dataclass(frozen=True, slots=True)
class SetMode:
    """Armed: change to ``mode``. Disarmed: the reply says ``selected`` (arming enters it)."""

    id: int
    deadline: float
    mode: VehicleMode


@dataclass(frozen=True, slots=True)
class SetTarget:
    id: int
    deadline: float
    eta: tuple[float, ...]  # x, y, z (m), roll, pitch, yaw (rad), NED
    mask: tuple[bool, ...]  # which DOF the target sets


@dataclass(frozen=True, slots=True)
class SetGain:
    id: int
    deadline: float
    name: str  # a GainTable parameter name
    value: float


@dataclass(frozen=True, slots=True)
class Pilot:
    """The pilot's newest inputs in [-1, 1] (surge … yaw); coalesced, never answered."""

    inputs: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class ReportFailsafe:
    """The GCS-link failsafe raised (``active``) or cleared; never answered."""

    active: bool
    detail: str = ""


@dataclass(frozen=True, slots=True)
class GcsState:
    """A ground station is connected (its heartbeat seen and not lost)."""

    connected: bool


Request = Arm | Disarm | SetMode | SetTarget | SetGain | Pilot | ReportFailsafe | GcsState


# --------------------------------------------------------------------------- answers


@dataclass(frozen=True, slots=True)
class Reply:
    """The outcome of a request that has an ``id``.

    ``code`` is a :class:`controller.supervision.modes.ResultCode` value, or "expired" (the
    loop did not run it before its deadline) or "failed" (it raised on the loop).
    """

    id: int
    accepted: bool
    reason: str
    code: str
    selected: bool = False  # SetMode while disarmed: the mode arming enters
    value: float = math.nan  # SetGain: the gain in use after the request


@dataclass(frozen=True, slots=True)
class Event:
    """A failsafe or mode event of the service, for a STATUSTEXT (MAV_SEVERITY)."""

    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class LoopInfo:
    """The loop's figures, about once a second: cycle time p50 in ‰ of the period."""

    load_permille: int


@dataclass(frozen=True, slots=True)
class Ready:
    """The bridge opened its link: UDP port it is bound to (0 for other links)."""

    local_host: str
    local_port: int


@dataclass(frozen=True, slots=True)
class StartFailed:
    """The bridge could not open its link (the text says why)."""

    text: str


# --------------------------------------------------------------------------- counters


@dataclass
class BridgeCounters:
    """What the bridge received, sent and refused (written by the bridge only)."""

    rx_messages: int = 0  # messages that passed the checks and were handled
    tx_messages: int = 0
    send_errors: int = 0
    rejected_unsigned: int = 0  # unsigned while a key is set (or commands with commands off)
    rejected_wrong_key: int = 0  # signed, but not with our key
    rejected_replay: int = 0  # signed with our key, timestamp not newer than the stream's
    bad_packets: int = 0  # CRC, length or framing errors
    ignored_foreign: int = 0  # commands from a system other than gcs_system_id
    ignored_not_for_us: int = 0  # commands addressed to another system/component
    commands: int = 0  # requests handed to the loop
    commands_failed: int = 0  # answered FAILED (loop did not answer / dropped / raised)
    commands_invalid: int = 0  # a field NaN, inf or out of range: refused before use
    gcs_losses: int = 0
    rx_dropped: int = 0  # datagrams dropped unread: their source was over its budget
    peers_refused: int = 0  # valid packets from a new source while the peer table was full
    tlog_dropped: int = 0  # packets not logged (the tlog reached its size limit or failed)
    snapshot_misses: int = 0  # the snapshot lock was not had in time (a copy was reused)

    def copy(self) -> BridgeCounters:
        return BridgeCounters(**{f.name: getattr(self, f.name) for f in fields(self)})

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_wrong_key + self.rejected_replay


_COUNTER_NAMES = tuple(f.name for f in fields(BridgeCounters))
#: status block slots after the counters
_EXTRA = ("gcs_connected", "local_port", "alive_ms", "peers")
_SLOTS = (*_COUNTER_NAMES, *_EXTRA)
_FMT = f"<{len(_SLOTS)}q"


class StatusBlock:
    """The bridge's counters and state as int64 slots in shared memory.

    The bridge writes it (:meth:`publish`, a few times a second); the service's side
    reads it (:attr:`counters`, :attr:`gcs_connected`) without a lock: each slot is one
    aligned 8-byte word, and a reader never needs two slots to agree.
    """

    SIZE = struct.calcsize(_FMT)

    def __init__(self, shm: shared_memory.SharedMemory, owner: bool) -> None:
        self.shm = shm
        self.owner = owner

    @classmethod
    def create(cls) -> StatusBlock:
        shm = shared_memory.SharedMemory(create=True, size=cls.SIZE)
        block = cls(shm, owner=True)
        struct.pack_into(_FMT, block._buf, 0, *([0] * len(_SLOTS)))
        return block

    @property
    def _buf(self) -> memoryview:
        buf = self.shm.buf
        if buf is None:
            raise ValueError("the status block is closed")
        return buf

    @property
    def name(self) -> str:
        return self.shm.name

    @classmethod
    def attach(cls, name: str) -> StatusBlock:
        return cls(attach_shared_memory(name), owner=False)

    def publish(
        self, c: BridgeCounters, gcs_connected: bool, local_port: int, alive_ms: int, peers: int
    ) -> None:
        values = [getattr(c, n) for n in _COUNTER_NAMES]
        struct.pack_into(_FMT, self._buf, 0, *values, int(gcs_connected), local_port,
                         alive_ms, peers)  # fmt: skip

    def _read(self) -> dict[str, int]:
        return dict(zip(_SLOTS, struct.unpack_from(_FMT, self._buf, 0), strict=True))

    @property
    def counters(self) -> BridgeCounters:
        d = self._read()
        return BridgeCounters(**{n: d[n] for n in _COUNTER_NAMES})

    def value(self, slot: str) -> int:
        return self._read()[slot]

    def close(self) -> None:
        with contextlib.suppress(BufferError):
            self.shm.close()
        if self.owner:
            with contextlib.suppress(FileNotFoundError):
                self.shm.unlink()
            self.owner = False
