"""What the ground-station link knows of one control cycle: a flat float64 record.

The loop's cycle hook (:class:`controller.gcs.port.LoopPort`) writes a :class:`Snapshot`
into a :class:`SharedSnapshot` at twice the fastest telemetry rate; the bridge (in its own
process or thread) copies it out and encodes its telemetry from the copy. The record is
numbers only, so it lives in shared memory: the header holds the cycle time, the copy's
monotonic time, the mode, arming, the cycle status, the active failsafes (a bit field),
the six source states and the surface pressure, each as a float code; then the arrays of
:meth:`Snapshot.array_fields`.

The writer never waits: it takes the lock with ``acquire(False)`` and skips that cycle's
copy when the reader holds it (the reader holds it for one ``np.copyto`` of ~2 KiB). The
lock is a :mod:`multiprocessing` lock, so it works between processes and orders the
memory accesses on any architecture.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import struct
from multiprocessing import shared_memory
from multiprocessing.synchronize import Lock as MpLock
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.estimation import Source, SourceStatus
from controller.service.pipeline import CycleStatus
from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import VehicleMode

__all__ = [
    "CYCLE_CODE",
    "FAILSAFE_BIT",
    "HEADER",
    "LAW_SIGNALS",
    "MODE_CODE",
    "SOURCE_CODE",
    "SharedSnapshot",
    "Snapshot",
    "attach_shared_memory",
    "pack_header",
]

FloatArray = npt.NDArray[np.float64]

#: The law signals carried by the snapshot (6 each), with their NAMED_VALUE_FLOAT prefix.
LAW_SIGNALS: tuple[tuple[str, str], ...] = (
    ("s", "s"), ("f_hat", "fhat"), ("g_hat", "ghat"), ("sigma", "sig"), ("i_term", "int"),
    ("tau_bar", "tau"),
)  # fmt: skip

_MODES = tuple(VehicleMode)
_CYCLES = tuple(CycleStatus)
_STATES = tuple(SourceStatus)
_FAILSAFES = tuple(Failsafe)
#: Enum → float code in the header (its index in the enum).
MODE_CODE: dict[VehicleMode, float] = {m: float(i) for i, m in enumerate(_MODES)}
CYCLE_CODE: dict[CycleStatus, float] = {c: float(i) for i, c in enumerate(_CYCLES)}
SOURCE_CODE: dict[SourceStatus, float] = {s: float(i) for i, s in enumerate(_STATES)}
FAILSAFE_BIT: dict[Failsafe, int] = {f: 1 << i for i, f in enumerate(_FAILSAFES)}

# header slots: t, mono, mode, armed, cycle, failsafes, 6 sources, surface pressure
H_T, H_MONO, H_MODE, H_ARMED, H_CYCLE, H_FAILSAFES = range(6)
H_SOURCES = 6
H_SURFACE = H_SOURCES + len(Source)
HEADER = H_SURFACE + 1
_HEADER_FMT = f"<{HEADER}d"


def pack_header(buf: Any, values: tuple[float, ...]) -> None:
    """Write the header's ``HEADER`` floats at the start of ``buf`` (a writable buffer)."""
    struct.pack_into(_HEADER_FMT, buf, 0, *values)


class Snapshot:
    """One cycle as numbers: ``buf`` = header + arrays (float64), optionally shared.

    Args:
        n_thrusters: the thruster count (length of the per-thruster arrays).
        buffer: a writable buffer of at least :meth:`nbytes` bytes to live in (shared
            memory); a private one is allocated when None.
    """

    @staticmethod
    def array_fields(n: int) -> tuple[tuple[str, int], ...]:
        """(name, length) of the arrays after the header; ``n`` is the thruster count."""
        return (
            ("eta", 6), ("eta_dot", 6), ("valid", 6), ("eta_d", 6), ("eta_d_dot", 6),
            ("pressure", 2),  # last accepted [P (Pa), T (°C)]
            *((name, 6) for name, _ in LAW_SIGNALS),
            ("speeds", n), ("driver_V", n), ("driver_A", n),
        )  # fmt: skip

    @classmethod
    def size(cls, n: int) -> int:
        """Floats in the record for ``n`` thrusters."""
        return HEADER + sum(k for _, k in cls.array_fields(n))

    @classmethod
    def nbytes(cls, n: int) -> int:
        return 8 * cls.size(n)

    def __init__(self, n_thrusters: int, buffer: Any = None, clear: bool = True) -> None:
        self.n = n_thrusters
        size = self.size(n_thrusters)
        if buffer is None:
            self.buf: FloatArray = np.full(size, math.nan)
        else:
            self.buf = np.ndarray((size,), dtype=np.float64, buffer=buffer)
            if clear:
                self.buf[:] = math.nan
        self.head = self.buf[:HEADER]
        self.arrays = self.buf[HEADER:]
        self._views: dict[str, FloatArray] = {}
        o = HEADER
        for name, k in self.array_fields(n_thrusters):
            self._views[name] = self.buf[o : o + k]
            o += k
        v = self._views
        self.eta, self.eta_dot, self.valid_f = v["eta"], v["eta_dot"], v["valid"]
        self.eta_d, self.eta_d_dot, self.pressure = v["eta_d"], v["eta_d_dot"], v["pressure"]
        self.speeds, self.driver_V, self.driver_A = v["speeds"], v["driver_V"], v["driver_A"]

    def signal(self, name: str) -> FloatArray:
        """A law signal's 6 values (see :data:`LAW_SIGNALS`)."""
        return self._views[name]

    def copy_from(self, other: Snapshot) -> None:
        np.copyto(self.buf, other.buf)

    def set_header(
        self,
        t: float,
        mono: float,
        mode: VehicleMode,
        armed: bool,
        cycle: CycleStatus,
        failsafes: frozenset[Failsafe] | tuple[Failsafe, ...] = (),
        sources: tuple[SourceStatus, ...] = (SourceStatus.NEVER_SEEN,) * len(Source),
        surface_Pa: float = math.nan,
    ) -> None:
        """Fill the header from typed values (tests and tools; the hook packs floats)."""
        bits = 0
        for f in failsafes:
            bits |= FAILSAFE_BIT[f]
        pack_header(self.buf, (t, mono, MODE_CODE[mode], 1.0 if armed else 0.0,
                               CYCLE_CODE[cycle], float(bits),
                               *(SOURCE_CODE[s] for s in sources), surface_Pa))  # fmt: skip

    # ---- header, decoded

    @property
    def t(self) -> float:
        """The cycle's time (s, the service's clock)."""
        return float(self.head[H_T])

    @property
    def mono(self) -> float:
        """``time.monotonic()`` (the bridge's clock) when the cycle was copied (s)."""
        return float(self.head[H_MONO])

    @property
    def filled(self) -> bool:
        """A cycle has been copied in."""
        return math.isfinite(self.head[H_MONO])

    @property
    def mode(self) -> VehicleMode:
        c = self.head[H_MODE]
        return _MODES[int(c)] if math.isfinite(c) else VehicleMode.DISARMED

    @property
    def armed(self) -> bool:
        return bool(self.head[H_ARMED] == 1.0)

    @property
    def cycle_status(self) -> CycleStatus:
        c = self.head[H_CYCLE]
        return _CYCLES[int(c)] if math.isfinite(c) else CycleStatus.DISARMED

    @property
    def failsafes(self) -> frozenset[Failsafe]:
        c = self.head[H_FAILSAFES]
        bits = int(c) if math.isfinite(c) else 0
        return frozenset(f for f, b in FAILSAFE_BIT.items() if bits & b)

    @property
    def surface_pressure_Pa(self) -> float:
        return float(self.head[H_SURFACE])

    def source(self, s: Source) -> SourceStatus:
        c = self.head[H_SOURCES + int(s)]
        return _STATES[int(c)] if math.isfinite(c) else SourceStatus.NEVER_SEEN

    @property
    def valid(self) -> npt.NDArray[np.bool_]:
        return self.valid_f > 0.5


class SharedSnapshot:
    """A :class:`Snapshot` in shared memory with the lock that guards it.

    Created by the service's side (:meth:`create`); the bridge's side attaches by name
    (:meth:`attach`, in its own process) or uses the same object (thread). Picklable
    through :meth:`handle` (name, thruster count, lock) for a child process.
    """

    def __init__(self, shm: shared_memory.SharedMemory, n: int, lock: MpLock, owner: bool):
        self.shm = shm
        self.lock = lock
        self.owner = owner
        # attached (not owner): do not clear what the owner wrote
        self.snap = Snapshot(n, shm.buf, clear=owner)

    @classmethod
    def create(cls, n_thrusters: int, ctx: Any = None) -> SharedSnapshot:
        ctx = ctx or mp.get_context("spawn")
        shm = shared_memory.SharedMemory(create=True, size=Snapshot.nbytes(n_thrusters))
        return cls(shm, n_thrusters, ctx.Lock(), owner=True)

    def handle(self) -> tuple[str, int, MpLock]:
        return self.shm.name, self.snap.n, self.lock

    @classmethod
    def attach(cls, handle: tuple[str, int, MpLock]) -> SharedSnapshot:
        name, n, lock = handle
        return cls(attach_shared_memory(name), n, lock, owner=False)

    def read_into(self, out: Snapshot, timeout_s: float = 0.005) -> bool:
        """Copy the shared record into ``out``; False if the lock was not had in time."""
        if not self.lock.acquire(timeout=timeout_s):
            return False
        try:
            np.copyto(out.buf, self.snap.buf)
        finally:
            self.lock.release()
        return True

    def close(self) -> None:
        """Release the mapping (and the segment, on the creating side); idempotent."""
        # the numpy views into shm.buf must go before the buffer can be released
        self.snap = Snapshot(self.snap.n)
        # a view still alive (a hook mid-call) keeps the mapping until it goes: the name
        # is removed all the same, so nothing is left in /dev/shm
        with contextlib.suppress(BufferError):
            self.shm.close()
        if self.owner:
            with contextlib.suppress(FileNotFoundError):
                self.shm.unlink()
            self.owner = False



def attach_shared_memory(name: str) -> shared_memory.SharedMemory:
    """Attach to a segment that the creating process owns (and unlinks).

    A :mod:`multiprocessing` child shares its parent's resource tracker, whose record of
    the segment is a set: attaching registers the name again (no effect) and the owner's
    ``unlink`` removes it once, so nothing is reported as leaked.
    """
    return shared_memory.SharedMemory(name=name, create=False)
