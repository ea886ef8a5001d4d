"""Run records for the control loop: a CSV of numeric rows and a CAN traffic log.

The control loop (200–1000 Hz) must never wait on a disk. Both recorders split into a
*hot-path side*, called by the loop, that only copies into memory that was allocated at
construction and never blocks, and a *writer side*, a daemon thread that wakes every
``flush_period_s`` (s) and does the formatting and the I/O.

:class:`RunRecorder`
    ``record(row)`` copies one float64 row into a preallocated ring of ``ring_rows`` rows.
    The ring is a single-producer/single-consumer queue without a lock: the loop alone
    advances the head index, the writer alone advances the tail index (plain ``int``
    attributes, whose stores are atomic under CPython's GIL). A full ring (writer behind)
    drops the row: ``record`` returns False and ``dropped_rows`` counts it.

    The file is a CSV readable by ``numpy.genfromtxt(path, delimiter=',', names=True,
    comments='#')`` (and ``pandas.read_csv(path, comment='#')``): a header line of column
    names, then, if units were given, one comment line ``# units: depth=m,yaw=rad``, then one
    line per row. Floats are written with ``repr`` (the shortest text that reads back to the
    same float64), NaN as ``nan`` (its sign and payload are not kept) and infinities as
    ``inf`` / ``-inf``.

:class:`CanTrafficLog`
    ``log(msg)`` appends a snapshot of a :class:`can.Message` (its fields, with the data
    copied) to a bounded deque; the writer feeds them, in order, to python-can's own
    writer, ``can.Logger(path)``: Vector ASC for ``.asc``, candump (``canutils``) for
    ``.log``.

Errors
    A wrong row length (or a row that is not an array) is a programming error and raises
    in ``record`` (ValueError / TypeError): it is caught in the first test run, not at
    sea. Everything that can go wrong at run time — disk full, no permission, a missing
    directory — is caught in the writer, counted in ``write_errors`` and logged once
    (module logger, with the traceback). After the first write error a recorder stops
    writing (the file keeps exactly the ``rows_written`` rows it held before the error,
    best effort) and its hot path keeps running: every later row or frame is dropped and
    counted. Nothing raises into the loop.

Threads
    ``record`` has a single producer: call it from one thread (the control loop).
    ``log`` may be called from several threads (e.g. a receive thread), ``flush`` and
    ``close`` from any thread but the loop (they do I/O). Call ``close`` after the loop
    has stopped producing: a row recorded concurrently with ``close`` may be lost
    uncounted.

GIL note: a writer thread holds the GIL while it formats, and a loop thread that wakes up
meanwhile waits for it up to the interpreter's switch interval (5 ms). So the writers work
in chunks (:data:`CHUNK_VALUES` numbers, :data:`CAN_CHUNK_FRAMES` frames, each well under
0.1 ms) and sleep :data:`GIL_YIELD_S` between chunks, releasing the GIL.
``python -m controller.service.records`` measures the costs and the loop's wake-up lateness with
and without the writers.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import fcntl
import json
import keyword
import logging
import math
import os
import select
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Final, Self

import can
import numpy as np
import numpy.typing as npt
from can.io.generic import FileIOMessageWriter, MessageWriter

from controller.config import RecordWriter
from controller.service import record_writer as _record_writer
from controller.service.record_writer import row_format
from firmware_iface.pair_bus import (
    FLAG_BRS,
    FLAG_ERROR,
    FLAG_ESI,
    FLAG_EXTENDED,
    FLAG_FD,
    FLAG_REMOTE,
)

__all__ = [
    "CAN_CHUNK_FRAMES",
    "CAN_LOG_SUFFIXES",
    "CHUNK_VALUES",
    "GIL_YIELD_S",
    "CanTrafficLog",
    "ProcessRunRecorder",
    "RunRecorder",
    "make_run_recorder",
    "new_run_dir",
]

_log = logging.getLogger("rov.records")

_F_SETPIPE_SZ: Final = getattr(fcntl, "F_SETPIPE_SZ", 1031)  # Linux's, if Python lacks it

FloatArray = npt.NDArray[np.float64]

CHUNK_VALUES: Final = 128
"""Numbers formatted per chunk (≈ 0.5 µs each, so ≈ 65 µs of GIL held per chunk)."""

CAN_CHUNK_FRAMES: Final = 16
"""Frames handed to python-can between two GIL yields (≈ 2 µs each)."""


GIL_YIELD_S: Final = 30e-6
"""Writer pause between chunks (s): a real sleep, so a loop thread woken meanwhile surely
gets the GIL (``sleep(0)`` often hands it straight back to the writer)."""


def new_run_dir(parent: Path, now: datetime | None = None) -> Path:
    """A new folder ``parent/<UTC time>`` for one run's record and CAN log.

    Never an existing one: a run restarted within the same second (systemd's
    ``Restart=on-failure``) gets ``<UTC time>-2``, ``-3`` … so no record is overwritten.
    """
    stamp = (now or datetime.now(UTC)).strftime("%Y%m%dT%H%M%SZ")
    parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        d = parent / (stamp if k == 1 else f"{stamp}-{k}")
        try:
            d.mkdir()
        except FileExistsError:
            continue
        return d
    raise FileExistsError(f"{parent}: no free run folder name for {stamp}")


def _refuse_existing_file(path: Path) -> None:
    """A record is never overwritten: an existing regular file is an error (counted by the
    writer); a device or a pipe (``/dev/null``) is written to."""
    if path.is_file():
        raise FileExistsError(errno.EEXIST, "a record is never overwritten", str(path))


def _yield_gil() -> None:
    """Let a thread waiting for the GIL (the loop, just woken) run now rather than after
    the 5 ms switch interval. Measured here, 1 kHz loop, both writers, 8000 cycles, wake-ups
    later than 0.3 ms: never yielding ≈ 180, yielding 40–90, no writers 20–50 (a shared,
    noisy machine: compare runs, not single numbers)."""
    time.sleep(GIL_YIELD_S)  # releases the GIL


CAN_LOG_SUFFIXES: Final = (".asc", ".log")
"""Extensions accepted by :class:`CanTrafficLog` (ASC and candump, via ``can.Logger``)."""

# numpy.genfromtxt(names=True) renames these (NameValidator.defaultexcludelist).
_NUMPY_RENAMED: Final = frozenset({"return", "file", "print"})


def _check_columns(columns: Sequence[str]) -> tuple[str, ...]:
    cols = tuple(columns)
    if not cols:
        raise ValueError("RunRecorder needs at least one column")
    seen: set[str] = set()
    for name in cols:
        if not isinstance(name, str) or not (name.isascii() and name.isidentifier()):
            raise ValueError(
                f"column name {name!r} must be an ASCII identifier (letters, digits, '_') "
                "so that numpy.genfromtxt(names=True) reads it back unchanged"
            )
        if keyword.iskeyword(name) or name in _NUMPY_RENAMED:
            raise ValueError(f"column name {name!r} is renamed by numpy.genfromtxt; choose another")
        if name in seen:
            raise ValueError(f"column name {name!r} appears twice")
        seen.add(name)
    return cols


def _units_line(columns: tuple[str, ...], units: Mapping[str, str] | None) -> str:
    if units is None:
        return ""
    unknown = sorted(set(units) - set(columns))
    if unknown:
        raise ValueError(f"units given for unknown column(s) {unknown}; columns are {columns}")
    for name, unit in units.items():
        if not isinstance(unit, str) or any(c in unit for c in ",=#\r\n"):
            raise ValueError(
                f"unit {unit!r} of column {name!r} must be a str without , = # or a newline"
            )
    return "# units: " + ",".join(f"{c}={units[c]}" for c in columns if c in units) + "\n"


class _PeriodicWriter:
    """What both writers share: a context manager around start()/close(), and the writer
    thread's loop that drains every ``flush_period_s`` under ``_io_lock``."""

    flush_period_s: float
    _stop: threading.Event
    _io_lock: threading.Lock

    def start(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def _drain(self, yield_gil: bool = True) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _run(self) -> None:
        period_s = min(self.flush_period_s, threading.TIMEOUT_MAX)
        while not self._stop.wait(period_s):
            with self._io_lock:
                self._drain()


class RunRecorder(_PeriodicWriter):
    """Record float64 rows from the control loop into a CSV file without blocking it.

    :param path: CSV file, created by :meth:`start` or the first :meth:`flush`; it must not
        exist (a record is never overwritten: an existing file is a counted write error).
        Its directory must exist.
    :param columns: column names, ASCII identifiers, unique; a row has ``len(columns)``
        values in this order.
    :param units: optional unit per column (e.g. ``{"t": "s", "depth": "m"}``), written as a
        ``# units:`` comment line; keys must be columns.
    :param ring_rows: rows the ring holds (preallocated: ``ring_rows * len(columns) * 8``
        bytes). At rate f (Hz) the writer may fall ``ring_rows / f`` s behind before rows
        drop; the default 8192 is 8 s at 1 kHz, 16× the default flush period.
    :param flush_period_s: writer wake-up period (s).
    """

    def __init__(
        self,
        path: Path,
        columns: Sequence[str],
        *,
        units: Mapping[str, str] | None = None,
        ring_rows: int = 8192,
        flush_period_s: float = 0.5,
    ) -> None:
        self._columns = _check_columns(columns)
        units_line = _units_line(self._columns, units)
        if ring_rows < 1:
            raise ValueError(f"ring_rows must be >= 1, got {ring_rows}")
        if not flush_period_s > 0.0:
            raise ValueError(f"flush_period_s must be > 0 s, got {flush_period_s}")
        self.path = Path(path)
        self.units: dict[str, str] = dict(units or {})
        self.ring_rows: Final = int(ring_rows)
        self.flush_period_s = float(flush_period_s)
        n_cols = len(self._columns)
        self._header = (",".join(self._columns) + "\n" + units_line).encode("utf-8")
        self._row_shape: Final = (n_cols,)
        self._buf: FloatArray = np.zeros((self.ring_rows, n_cols), dtype=np.float64)
        self._chunk_rows: Final = max(1, CHUNK_VALUES // n_cols)
        self._row_fmt: Final = row_format(n_cols)
        # Hot-path state: _head is written only by the producer, _tail only by the consumer.
        self._head = 0  # rows ever accepted
        self._tail = 0  # rows ever taken by the writer
        self._accepting = True  # False once closed or failed; read by the producer
        self._dropped_full = 0  # producer only
        # Writer-side state, guarded by _io_lock (never taken by record()).
        self._io_lock = threading.Lock()
        self._file: BinaryIO | None = None
        self._opened = False
        self._failed = False
        self._good_size = 0  # bytes of the file known written
        self._rows_written = 0
        self._dropped_io = 0
        self._write_errors = 0
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- hot path -------------------------------------------------------------------------

    def record(self, row: FloatArray) -> bool:
        """Copy one row (``len(columns)`` values, converted to float64) into the ring.

        Never blocks and never does I/O (≈ 1 µs with warm caches, 32 columns). Returns
        False, and counts the row in :attr:`dropped_rows`, when the ring is full, the
        recorder is closed or the file failed. Raises ValueError if ``row.shape !=
        (len(columns),)``, TypeError if ``row`` is not an array: those are bugs in the
        caller, not run-time conditions.
        """
        try:
            shape = row.shape
        except AttributeError:
            raise TypeError(f"row must be a numpy array, got {type(row).__name__}") from None
        if shape != self._row_shape:
            raise ValueError(f"row has shape {shape}, expected {self._row_shape}")
        head = self._head
        if not self._accepting or head - self._tail >= self.ring_rows:
            self._dropped_full += 1
            return False
        self._buf[head % self.ring_rows] = row
        self._head = head + 1  # publish after the copy
        return True

    # -- counters -------------------------------------------------------------------------

    @property
    def columns(self) -> tuple[str, ...]:
        return self._columns

    @property
    def rows_written(self) -> int:
        """Rows handed to the OS (in the file, barring a crash of the machine)."""
        return self._rows_written

    @property
    def dropped_rows(self) -> int:
        """Rows refused by :meth:`record` plus rows lost to a write error."""
        return self._dropped_full + self._dropped_io

    @property
    def write_errors(self) -> int:
        return self._write_errors

    @property
    def pending_rows(self) -> int:
        """Rows in the ring, not yet taken by the writer."""
        return self._head - self._tail

    @property
    def failed(self) -> bool:
        """True after a write error: nothing more is written, every row is dropped."""
        return self._failed

    # -- lifecycle ------------------------------------------------------------------------

    def start(self) -> None:
        """Create the file, write the header (errors counted, not raised) and start the
        writer thread. Rows recorded before ``start`` wait in the ring. Once only."""
        if self._closed:
            raise RuntimeError(f"RunRecorder({self.path}) is closed")
        if self._thread is not None:
            return
        with self._io_lock:
            self._open()
        self._thread = threading.Thread(
            target=self._run, name=f"RunRecorder({self.path.name})", daemon=True
        )
        self._thread.start()

    def flush(self) -> None:
        """Write every row in the ring now, from the calling thread (not the loop): no
        pauses to yield the GIL, the caller is the one waiting."""
        with self._io_lock:
            self._drain(yield_gil=False)

    def hand_over(self) -> None:
        """Empty the ring now (a lockstep run's loop, which outruns the writer thread):
        here the rows are formatted and written by the caller, as :meth:`flush`."""
        self.flush()

    def close(self) -> None:
        """Stop the writer, write every row still buffered, close the file. Idempotent.

        The rest is written without the writer's pauses for the GIL: the loop has stopped
        (see the class notes) and the caller is the one waiting. A lockstep run leaves its
        whole record to this call, thousands of chunks: paused, each cost a sleep of
        ≈ 0.1 ms here (0.45 s of a 20-s lockstep demo's 3.7 s)."""
        if not self._stop_writer():
            return
        with self._io_lock:
            self._drain(yield_gil=False)
            self._accepting = False
            self._close_file()

    def _stop_writer(self) -> bool:
        """Mark the recorder closed and stop its writer thread; False if it already was."""
        if self._closed:
            return False
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        return True

    def _close_file(self) -> None:
        if self._file is not None:
            try:
                self._file.close()
            except OSError as exc:  # pragma: no cover - raw files have no buffer
                self._fail(exc)
            self._file = None

    # -- writer side (holds _io_lock) -------------------------------------------------------

    def _open(self) -> None:
        if self._opened:
            return
        self._opened = True
        try:
            # Unbuffered: one write() per chunk, nothing hidden in a buffer, exact truncation.
            _refuse_existing_file(self.path)
            self._file = open(self.path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
            self._write_all(self._header)
        except OSError as exc:
            self._fail(exc)

    def _write_all(self, data: bytes) -> None:
        assert self._file is not None
        view = memoryview(data)
        while view:
            n = self._file.write(view)
            if n is None:  # pragma: no cover - only non-blocking files return None
                raise BlockingIOError(f"{self.path}: write would block")
            view = view[n:]
        self._good_size += len(data)

    def _drain(self, yield_gil: bool = True) -> None:
        self._open()
        head = self._head  # snapshot; rows recorded after it wait for the next drain
        tail = self._tail
        n_ring = self.ring_rows
        while tail < head:
            start = tail % n_ring
            n = min(head - tail, n_ring - start, self._chunk_rows)
            if self._file is None:  # failed, or closed
                self._dropped_io += n
                tail += n
                self._tail = tail
                continue
            # tolist() gives Python floats, whose repr is the shortest exact text.
            values = self._buf[start : start + n].ravel().tolist()
            text = (self._row_fmt * n) % tuple(values)
            tail += n
            self._tail = tail  # the slots are free once formatted
            try:
                self._write_all(text.encode("ascii"))
            except OSError as exc:
                self._fail(exc)
                self._dropped_io += n
                continue
            self._rows_written += n
            if yield_gil:
                _yield_gil()

    def _fail(self, exc: OSError) -> None:
        self._write_errors += 1
        if not self._failed:
            self._failed = True
            self._accepting = False
            _log.error(
                "run record %s: write failed; dropping every further row (%d written)",
                self.path,
                self._rows_written,
                exc_info=exc,
            )
        if self._file is not None:
            file, self._file = self._file, None
            with contextlib.suppress(OSError):  # best effort: leave only whole rows
                os.ftruncate(file.fileno(), self._good_size)
            with contextlib.suppress(OSError):
                file.close()


class ProcessRunRecorder(RunRecorder):
    """A :class:`RunRecorder` whose rows are formatted in a process of their own
    (:mod:`controller.service.record_writer`), not on the loop's GIL.

    The loop's side is the same ring (``record`` copies a row, never blocks). The writer
    thread wakes every ``flush_period_s`` and hands the ring's new rows to the writer
    process as bytes down a pipe: ``os.write`` copies them with the GIL released, so the
    thread holds the GIL only for its bookkeeping (≈ 10 µs a wake-up), where the
    in-process writer holds it ≈ 26 µs a row to format 88 floats. The process writes the
    file (the parent opens it and writes the header: an unwritable path is counted at
    :meth:`start`, as before), and reports what it wrote; a write error there is logged
    here once, counted, and the recorder then drops every row, as the in-process one does.
    If the process cannot be started, or dies, the rows are counted as dropped and the
    error is logged (the loop never sees it). The process is started in a session of its
    own and ignores SIGINT and SIGTERM: a Ctrl-C or systemd's stop reaches the service,
    whose :meth:`close` then hands over the last rows and lets the process finish.

    The pipe is written without blocking; while it is full the writer waits for room and
    reads the process's reports meanwhile (so neither side can wait on the other).
    :meth:`flush` returns once the process has written every row recorded before it (or
    after 10 s); :meth:`hand_over` only passes them on (a lockstep run's loop, which
    formats nothing itself while the process works on the other core); :meth:`close` gives
    the process 30 s in all to take and write the rest, then kills it and counts what it
    did not write as dropped.
    """

    #: F_SETPIPE_SZ (Linux): the pipe to the writer is made this large (bytes) if allowed
    PIPE_BYTES: Final = 1 << 20
    FLUSH_WAIT_S: Final = 10.0
    CLOSE_WAIT_S: Final = 30.0

    def __init__(self, path: Path, columns: Sequence[str], **kwargs: Any) -> None:
        super().__init__(path, columns, **kwargs)
        self._proc: subprocess.Popen[bytes] | None = None
        self._data_w = -1
        self._status_r = -1
        self._status_buf = b""
        self._sent_rows = 0  # rows handed to the process (a row cut short counts)
        self._row_bytes: Final = 8 * len(self._columns)
        self._child = {"rows": 0, "dropped": 0, "errors": 0, "size": self._good_size}
        self._child_error = ""
        self._child_lost = False  # the process died or could not start (counted once)
        self._status_lock = threading.Lock()  # the status pipe: the writer and any reader

    # -- counters: the process's and ours ---------------------------------------------------

    @property
    def rows_written(self) -> int:
        self._read_status()
        return self._child["rows"]

    @property
    def dropped_rows(self) -> int:
        self._read_status()
        return self._dropped_full + self._dropped_io + self._child["dropped"]

    @property
    def write_errors(self) -> int:
        self._read_status()
        return self._write_errors + self._child["errors"]

    @property
    def failed(self) -> bool:
        self._read_status()
        return self._failed

    # -- lifecycle --------------------------------------------------------------------------

    def _open(self) -> None:
        if self._opened:
            return
        super()._open()  # the file and its header, here (an error is counted here)
        if self._file is None:
            return
        try:
            self._spawn()
        except OSError as exc:
            self._lost(f"the record writer process did not start: {exc}")

    def _spawn(self) -> None:
        assert self._file is not None
        self._child["size"] = self._good_size  # the header: the file's bytes before any row
        data_r, data_w = os.pipe()
        status_r, status_w = os.pipe()
        try:
            with contextlib.suppress(OSError):
                fcntl.fcntl(data_w, _F_SETPIPE_SZ, self.PIPE_BYTES)
            file_fd = self._file.fileno()
            spec = {"n_cols": len(self._columns), "data_fd": data_r, "file_fd": file_fd,
                    "status_fd": status_w, "good_size": self._good_size}  # fmt: skip
            # the module's own file, standard library only (-I: no environment, no user
            # site): the child runs exactly this file, whatever its sys.path would find
            self._proc = subprocess.Popen(
                [sys.executable, "-I", os.path.abspath(_record_writer.__file__),
                 json.dumps(spec)],
                pass_fds=(data_r, file_fd, status_w), stdin=subprocess.DEVNULL,
                close_fds=True, start_new_session=True,
            )  # fmt: skip
        except BaseException:
            for fd in (data_r, data_w, status_r, status_w):
                with contextlib.suppress(OSError):
                    os.close(fd)
            raise
        os.close(data_r)
        os.close(status_w)
        os.set_blocking(status_r, False)
        os.set_blocking(data_w, False)
        self._data_w, self._status_r = data_w, status_r

    def _lost(self, why: str) -> None:
        """The process is gone (or never came): everything not written is dropped."""
        if self._child_lost:
            return
        self._child_lost = True
        self._write_errors += 1
        self._failed = True
        self._accepting = False
        _log.error("run record %s: %s; dropping every further row (%d written)", self.path,
                   why, self._child["rows"])  # fmt: skip
        if self._data_w >= 0:
            with contextlib.suppress(OSError):
                os.close(self._data_w)
            self._data_w = -1

    def _read_status(self, block_s: float = 0.0) -> None:
        """Take the process's newest report (waiting up to ``block_s`` s for one)."""
        with self._status_lock:
            self._read_status_locked(block_s)

    def _read_status_locked(self, block_s: float) -> None:
        fd = self._status_r
        if fd < 0:
            return
        if block_s > 0.0:
            p = select.poll()
            p.register(fd, select.POLLIN)
            p.poll(block_s * 1e3)
        while True:
            try:
                chunk = os.read(fd, 65536)
            except BlockingIOError:
                break
            except OSError:
                chunk = b""
            if not chunk:  # the process closed its end: it has exited
                with contextlib.suppress(OSError):
                    os.close(fd)
                self._status_r = -1
                break
            self._status_buf += chunk
        *lines, self._status_buf = self._status_buf.split(b"\n")
        if not lines:
            return
        try:
            last = json.loads(lines[-1])
            self._child = {k: int(last[k]) for k in ("rows", "dropped", "errors", "size")}
        except (ValueError, KeyError, TypeError):  # not the writer's line: keep the last one
            return
        if last["error"] and not self._child_error:
            self._child_error = str(last["error"])
            self._failed = True
            self._accepting = False
            _log.error("run record %s: write failed in the writer process (%s); dropping "
                       "every further row (%d written)", self.path, self._child_error,
                       self._child["rows"])  # fmt: skip

    def _send(self, view: memoryview, deadline: float) -> tuple[int, OSError | None]:
        """Write ``view`` to the pipe; while it is full, wait for room (reading the
        process's reports meanwhile) until ``deadline`` (monotonic s, inf: no limit; the
        writer thread also gives up once the recorder is closing). Returns the bytes
        written and the error that stopped it (the process is gone), if one did."""
        fd = self._data_w
        done = 0
        total = view.nbytes
        poller: select.poll | None = None
        while done < total:
            try:
                done += os.write(fd, view[done:])
                continue
            except BlockingIOError:
                pass
            except OSError as exc:  # BrokenPipeError: the process died
                return done, exc
            left = deadline - time.monotonic()
            if left <= 0.0 or (math.isinf(deadline) and self._stop.is_set()):
                return done, None
            if poller is None:
                poller = select.poll()
                poller.register(fd, select.POLLOUT)
                if self._status_r >= 0:
                    poller.register(self._status_r, select.POLLIN)
            poller.poll(min(left, 0.1) * 1e3)
            self._read_status()  # the process may wait for room for its report
        return done, None

    def _drain(self, yield_gil: bool = True, deadline: float = math.inf) -> None:
        """Hand the ring's new rows to the process (``os.write`` of the ring's own bytes,
        with the GIL released while the kernel copies them), until ``deadline``
        (monotonic s): rows not handed over by then stay in the ring."""
        self._open()
        self._read_status()
        head = self._head
        tail = self._tail
        n_ring = self.ring_rows
        rb = self._row_bytes
        while tail < head:
            start = tail % n_ring
            n = min(head - tail, n_ring - start)
            if self._data_w < 0 or self._failed:  # failed, lost, or closed
                self._dropped_io += n
                tail += n
                self._tail = tail
                continue
            view = self._buf[start : start + n].data.cast("B")  # the ring's own bytes
            done, err = self._send(view, deadline)
            # whole rows that went out are the process's, a row cut short too (it counts
            # it dropped at the end of the data); the rest stays in the ring (a deadline)
            # or is dropped on the next turn (the process is gone)
            whole, part = divmod(done, rb)
            sent = whole + (1 if part else 0)
            tail += sent
            self._tail = tail
            self._sent_rows += sent
            if err is not None:
                code = self._proc.poll() if self._proc is not None else None
                self._lost(f"the record writer process is gone (exit status {code}): {err}")
                continue
            if sent < n:
                return

    def hand_over(self) -> None:
        """Pass every row in the ring to the process now, without waiting for it to write
        them (it works on them while the caller goes on)."""
        with self._io_lock:
            self._drain(yield_gil=False)

    def flush(self) -> None:
        """Pass every row in the ring to the process and wait until it has written them
        (at most :data:`FLUSH_WAIT_S` in all)."""
        deadline = time.monotonic() + self.FLUSH_WAIT_S
        with self._io_lock:
            self._drain(yield_gil=False, deadline=deadline)
            while (self._status_r >= 0 and not self._failed
                   and self._child["rows"] + self._child["dropped"] < self._sent_rows
                   and time.monotonic() < deadline):  # fmt: skip
                self._read_status(block_s=0.05)

    def close(self) -> None:
        """Stop the writer thread, hand over every row, let the process write them and
        exit: :data:`CLOSE_WAIT_S` in all, then it is killed and what it did not report
        written is counted as dropped."""
        if not self._stop_writer():
            return
        deadline = time.monotonic() + self.CLOSE_WAIT_S
        with self._io_lock:
            self._drain(yield_gil=False, deadline=deadline)
            self._accepting = False
            left = self._head - self._tail  # not handed over in time
            if left > 0:
                self._dropped_io += left
                self._tail = self._head
            if self._data_w >= 0:
                with contextlib.suppress(OSError):
                    os.close(self._data_w)  # the end of the data: the process finishes
                self._data_w = -1
            proc = self._proc
            if proc is not None:
                try:
                    code = proc.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    code = proc.wait()
                while self._status_r >= 0:  # its last report, then the end of the pipe
                    self._read_status(block_s=0.1)
                if code != 0 and not self._child_lost:
                    self._lost(f"the record writer process exited with status {code}")
                if code != 0 and self._file is not None:
                    # it may have died between writing rows and reporting them: the file
                    # keeps exactly the rows it reported (the rest are counted dropped below)
                    with contextlib.suppress(OSError):
                        os.ftruncate(self._file.fileno(), self._child["size"])
                lost = self._sent_rows - self._child["rows"] - self._child["dropped"]
                if lost > 0:  # handed over, never reported written: dropped
                    self._dropped_io += lost
            self._close_file()


def make_run_recorder(writer: RecordWriter, path: Path, columns: Sequence[str],
                      **kwargs: Any) -> RunRecorder:
    """The run recorder ``[records] writer`` asks for: :class:`ProcessRunRecorder`
    ("process") or :class:`RunRecorder` ("thread"); ``kwargs`` as theirs."""
    cls = ProcessRunRecorder if writer is RecordWriter.PROCESS else RunRecorder
    return cls(path, columns, **kwargs)


# A CAN frame as logged: the fields of can.Message, with the data copied.
_Frame = tuple[
    float,
    int,
    bool,
    bool,
    bool,
    int,
    bytes,
    "int | str | Sequence[int] | None",
    bool,
    bool,
    bool,
    bool,
]


class CanTrafficLog(_PeriodicWriter):
    """Log CAN frames from the control loop to an ASC (``.asc``) or candump (``.log``)
    file through python-can's ``can.Logger``, without blocking the loop.

    :param path: log file; its extension picks the format (``.asc`` or ``.log``, any other
        is a ValueError here). Created (truncated) by :meth:`start`.
    :param max_pending: frames that may wait for the writer; more are dropped and counted.
    :param flush_period_s: writer wake-up period (s).

    Timestamps are written as the caller set them (``msg.timestamp``, s, its clock). Both
    python-can writers expect them non-decreasing: ASC writes times relative to the first
    frame, and candump ``.log`` clamps a time earlier than the first frame's to it.
    """

    def __init__(
        self, path: Path, *, max_pending: int = 65536, flush_period_s: float = 0.5
    ) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in CAN_LOG_SUFFIXES:
            raise ValueError(
                f"CAN log {self.path}: unknown extension {self.path.suffix!r}; "
                f"use one of {', '.join(CAN_LOG_SUFFIXES)}"
            )
        if max_pending < 1:
            raise ValueError(f"max_pending must be >= 1, got {max_pending}")
        if not flush_period_s > 0.0:
            raise ValueError(f"flush_period_s must be > 0 s, got {flush_period_s}")
        self.max_pending: Final = int(max_pending)
        self.flush_period_s = float(flush_period_s)
        self._pending: collections.deque[_Frame] = collections.deque()
        self._accepting = True
        self._dropped = 0
        self._drop_lock = threading.Lock()  # taken only on the (rare) drop path
        self._io_lock = threading.Lock()
        self._writer: MessageWriter | None = None
        self._opened = False
        self._failed = False
        self._written = 0
        self._write_errors = 0
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- hot path -------------------------------------------------------------------------

    def log(self, msg: can.Message) -> bool:
        """Queue a snapshot of ``msg`` (≈ 0.5 µs, no I/O, never blocks); the caller may
        reuse or change ``msg`` afterwards. Returns False, counted in :attr:`dropped`, when
        ``max_pending`` frames are waiting, the log is closed or the file failed."""
        if not self._accepting or len(self._pending) >= self.max_pending:
            with self._drop_lock:
                self._dropped += 1
            return False
        self._pending.append(
            (
                msg.timestamp,
                msg.arbitration_id,
                msg.is_extended_id,
                msg.is_remote_frame,
                msg.is_error_frame,
                msg.dlc,
                bytes(msg.data),
                msg.channel,
                msg.is_rx,
                msg.is_fd,
                msg.bitrate_switch,
                msg.error_state_indicator,
            )
        )
        return True

    def log_frame(self, timestamp: float, arbitration_id: int, flags: int, dlc: int,
                  data: bytes, channel: int | None, is_rx: bool) -> bool:  # fmt: skip
        """:meth:`log` of a frame without a Message: ``flags`` the socket pair's ``FLAG_*``
        bits (:data:`firmware_iface.pair_bus.RawFrame`); the same snapshot, the same
        refusals."""
        if not self._accepting or len(self._pending) >= self.max_pending:
            with self._drop_lock:
                self._dropped += 1
            return False
        self._pending.append(
            (
                timestamp,
                arbitration_id,
                bool(flags & FLAG_EXTENDED),
                bool(flags & FLAG_REMOTE),
                bool(flags & FLAG_ERROR),
                dlc,
                data,
                channel,
                is_rx,
                bool(flags & FLAG_FD),
                bool(flags & FLAG_BRS),
                bool(flags & FLAG_ESI),
            )
        )
        return True

    # -- counters -------------------------------------------------------------------------

    @property
    def messages_written(self) -> int:
        """Frames written by the python-can writer and flushed to the OS."""
        return self._written

    @property
    def dropped(self) -> int:
        """Frames refused by :meth:`log` plus frames lost to a write error."""
        return self._dropped

    @property
    def write_errors(self) -> int:
        return self._write_errors

    @property
    def pending(self) -> int:
        return len(self._pending)

    @property
    def failed(self) -> bool:
        return self._failed

    # -- lifecycle ------------------------------------------------------------------------

    def start(self) -> None:
        """Open the file (errors counted, not raised) and start the writer. Once only."""
        if self._closed:
            raise RuntimeError(f"CanTrafficLog({self.path}) is closed")
        if self._thread is not None:
            return
        with self._io_lock:
            self._open()
        self._thread = threading.Thread(
            target=self._run, name=f"CanTrafficLog({self.path.name})", daemon=True
        )
        self._thread.start()

    def flush(self) -> None:
        """Hand every waiting frame to the writer now, from the calling thread."""
        with self._io_lock:
            self._drain()

    def close(self) -> None:
        """Stop the writer thread, write every waiting frame, ``stop()`` the python-can
        writer (flushes and closes the file). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._io_lock:
            self._drain(yield_gil=False)  # the loop has stopped: no pauses (RunRecorder.close)
            self._accepting = False
            self._drain(yield_gil=False)  # frames that raced with the flag
            if self._writer is not None:
                try:
                    self._writer.stop()
                except Exception as exc:  # third-party code
                    self._fail(exc, lost=0)
                self._writer = None

    # -- writer side (holds _io_lock) -------------------------------------------------------

    def _open(self) -> None:
        if self._opened:
            return
        self._opened = True
        try:
            _refuse_existing_file(self.path)
            self._writer = can.Logger(self.path)
        except Exception as exc:  # third-party code: OSError, or anything else
            self._fail(exc, lost=0)

    def _drain(self, yield_gil: bool = True) -> None:
        self._open()
        pending = self._pending
        staged = 0  # handed to the python-can writer, not yet flushed to the OS
        for _ in range(len(pending)):  # bounded: frames logged meanwhile wait for next time
            f = pending.popleft()
            if self._writer is None:  # failed, or closed
                with self._drop_lock:
                    self._dropped += 1
                continue
            msg = can.Message(
                timestamp=f[0],
                arbitration_id=f[1],
                is_extended_id=f[2],
                is_remote_frame=f[3],
                is_error_frame=f[4],
                dlc=f[5],
                data=f[6],
                channel=f[7],
                is_rx=f[8],
                is_fd=f[9],
                bitrate_switch=f[10],
                error_state_indicator=f[11],
            )
            try:
                self._writer.on_message_received(msg)
            except Exception as exc:  # third-party code: OSError, or anything else
                self._fail(exc, lost=staged + 1)
                staged = 0
                continue
            staged += 1
            if staged % CAN_CHUNK_FRAMES == 0:
                _yield_gil()
        if staged and self._writer is not None:
            try:
                if isinstance(self._writer, FileIOMessageWriter):
                    self._writer.file.flush()
            except Exception as exc:
                self._fail(exc, lost=staged)
                return
            self._written += staged

    def _fail(self, exc: Exception, *, lost: int) -> None:
        self._write_errors += 1
        if lost:
            with self._drop_lock:
                self._dropped += lost
        if not self._failed:
            self._failed = True
            self._accepting = False
            _log.error(
                "CAN log %s: write failed; dropping every further frame (%d written)",
                self.path,
                self._written,
                exc_info=exc,
            )
        if self._writer is not None:
            writer, self._writer = self._writer, None
            with contextlib.suppress(Exception):  # already failing; first error logged
                writer.stop()


def _bench(seconds: float = 3.0, rate_hz: float = 1000.0, n_cols: int = 88) -> None:
    """Cost of record() and log() in a paced loop while the writers run, and the loop's
    wake-up lateness with and without them (GIL contention from the writer threads), the
    rows formatted by a thread (RunRecorder) or by a process (ProcessRunRecorder)."""
    import tempfile
    import time

    def pct(ns: list[int]) -> str:
        a = np.sort(np.asarray(ns, dtype=np.float64)) / 1e3
        return (
            f"p50 {a[len(a) // 2]:6.2f}  p99 {a[int(len(a) * 0.99)]:6.2f}  "
            f"p99.9 {a[int(len(a) * 0.999)]:7.2f}  max {a[-1]:8.2f} µs"
        )

    def run(with_writers: bool, d: Path, rec_cls: type[RunRecorder] = RunRecorder) -> None:
        d.mkdir()
        cols = [f"c{i}" for i in range(n_cols)]
        rec = rec_cls(d / "run.csv", cols, flush_period_s=0.1)
        can_log = CanTrafficLog(d / "can.log", flush_period_s=0.1)
        if with_writers:
            rec.start()
            can_log.start()
        row = np.arange(n_cols, dtype=np.float64) * 0.1
        msg = can.Message(arbitration_id=0x123, data=bytes(range(8)), is_extended_id=False)
        t_rec: list[int] = []
        t_log: list[int] = []
        late: list[int] = []
        period_ns = int(1e9 / rate_hz)
        n = int(seconds * rate_hz)
        clock = time.perf_counter_ns
        deadline = clock() + period_ns
        for k in range(n):
            time.sleep(max(0.0, (deadline - clock()) / 1e9))
            now = clock()
            late.append(now - deadline)
            deadline += period_ns
            if not with_writers:
                continue
            row[0] = k
            t0 = clock()
            rec.record(row)
            t1 = clock()
            for _ in range(4):  # a few frames per cycle, like the thruster bus
                msg.timestamp = now / 1e9
                can_log.log(msg)
            t2 = clock()
            t_rec.append(t1 - t0)
            t_log.append((t2 - t1) // 4)
        rec.close()
        can_log.close()
        label = f"with writers ({rec_cls.__name__})" if with_writers else "no writers  "
        print(f"{label} wake-up lateness: {pct(late)}")
        if with_writers:
            print(f"record() ({n_cols} columns):     {pct(t_rec)}")
            print(f"log() (8-byte frame):        {pct(t_log)}")
            print(
                f"rows written {rec.rows_written}/{n}, dropped {rec.dropped_rows}; "
                f"frames written {can_log.messages_written}/{4 * n}, dropped {can_log.dropped}"
            )

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        n_warm = 100_000
        rec = RunRecorder(d / "warm.csv", [f"c{i}" for i in range(n_cols)], ring_rows=n_warm)
        can_log = CanTrafficLog(d / "warm.log", max_pending=n_warm)
        row = np.zeros(n_cols)
        msg = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
        t0 = time.perf_counter_ns()
        for _ in range(n_warm):
            rec.record(row)
        t1 = time.perf_counter_ns()
        for _ in range(n_warm):
            can_log.log(msg)
        t2 = time.perf_counter_ns()
        rec.close()
        can_log.close()
        print(
            f"back-to-back (warm caches): record() {(t1 - t0) / n_warm / 1e3:.2f} µs, "
            f"log() {(t2 - t1) / n_warm / 1e3:.2f} µs"
        )
        print(f"{rate_hz:.0f} Hz loop for {seconds:.0f} s, writers flushing every 0.1 s")
        run(False, d / "none")
        run(True, d / "thread", RunRecorder)
        run(True, d / "process", ProcessRunRecorder)


if __name__ == "__main__":
    _bench()
