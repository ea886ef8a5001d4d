"""The run record's writer process: it formats the rows the loop recorded, off the loop's GIL.

:class:`~controller.service.records.ProcessRunRecorder` starts it as
``python -I <this file> SPEC`` (the file itself, whatever the child's ``sys.path`` would
find) and passes it three descriptors:

* ``data_fd``: the read end of a pipe carrying the rows, ``n_cols`` native float64 each,
  back to back (a read may end inside a row: the rest is kept for the next read);
* ``file_fd``: the record file, opened by the parent (it refuses an existing file and
  writes the header itself, so an unwritable path is known at ``start()``), at its end;
* ``status_fd``: the write end of a pipe back, one JSON line after each batch and at the
  end: ``{"rows": rows written, "dropped": rows lost to a write error, "errors": write
  errors, "error": the first error's text or ""}``.

A row is written as the in-process writer writes it (``repr`` of each float: the shortest
text that reads back to the same float64). After the first write error the file is cut
back to its last whole row, nothing more is written and every later row is counted as
dropped; the process keeps reading so the parent never blocks. It exits at the end of the
data (the parent closed its end), or when the parent is gone: it ignores SIGINT and SIGTERM
(a Ctrl-C, or systemd stopping the service's whole control group, reaches it as well as
the service; the service then closes the pipe, and the rows still in it are written). Its
reports are sent without blocking (a report the pipe has no room for is skipped: the next
one carries the newest counts); the last one, at the end, waits for room.

It imports only the standard library (no numpy: a start-up of ≈ 30 ms).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
from array import array


def row_format(n_cols: int) -> str:
    """The ``%`` format of one row: ``repr`` of each float, comma-separated (the in-process
    writer, :class:`~controller.service.records.RunRecorder`, uses it too)."""
    return ",".join(["%r"] * n_cols) + "\n"


def _write_all(fd: int, data: bytes) -> None:
    # (RunRecorder has its own: this module imports nothing of the package)
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _status(fd: int, rows: int, dropped: int, errors: int, error: str, size: int) -> bool:
    """One report (a line well under PIPE_BUF: written whole or not at all); ``size``: the
    file's bytes that hold the ``rows`` rows. False if the parent is gone."""
    line = json.dumps({"rows": rows, "dropped": dropped, "errors": errors, "error": error[:500],
                       "size": size})  # fmt: skip
    try:
        os.write(fd, (line + "\n").encode("utf-8"))
    except BlockingIOError:  # the parent is busy: the next report carries the counts
        return True
    except OSError:  # the parent is gone: nobody to write for
        return False
    return True


def run(spec: dict[str, int]) -> int:
    for sig in (signal.SIGINT, signal.SIGTERM):  # the service's stop is the end of the data
        signal.signal(sig, signal.SIG_IGN)
    n_cols = int(spec["n_cols"])
    data_fd, file_fd, status_fd = int(spec["data_fd"]), int(spec["file_fd"]), int(spec["status_fd"])
    os.set_blocking(status_fd, False)
    good = int(spec["good_size"])  # bytes of the file known written (the header)
    row_bytes = 8 * n_cols
    row_fmt = row_format(n_cols)
    read_size = row_bytes * max(1, (256 * 1024) // row_bytes)
    pending = b""
    rows = dropped = errors = 0
    error = ""
    while True:
        try:
            chunk = os.read(data_fd, read_size)
        except OSError as exc:  # cannot happen on a pipe we hold; stop cleanly
            error = error or f"reading the rows: {exc}"
            break
        if not chunk:
            break  # the parent closed its end: the run is over
        data = pending + chunk if pending else chunk
        k = len(data) // row_bytes
        pending = data[k * row_bytes:]
        if not k:
            continue
        if error:
            dropped += k
        else:
            values = array("d")
            values.frombytes(data[: k * row_bytes])
            text = (row_fmt * k) % tuple(values.tolist())
            try:
                _write_all(file_fd, text.encode("ascii"))
                good += len(text)
                rows += k
            except OSError as exc:
                errors += 1
                error = f"{type(exc).__name__}: {exc}"
                dropped += k
                with contextlib.suppress(OSError):  # best effort: leave only whole rows
                    os.ftruncate(file_fd, good)
        if not _status(status_fd, rows, dropped, errors, error, good):
            return 1
    if pending:  # a row cut short: the parent stopped mid-row (it never does)
        dropped += 1
    try:
        os.close(file_fd)
    except OSError as exc:
        errors += 1
        error = error or f"closing the file: {exc}"
    os.set_blocking(status_fd, True)  # the last report: the parent reads until the end
    _status(status_fd, rows, dropped, errors, error, good)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: record_writer.py SPEC_JSON (started by ProcessRunRecorder, not by "
              "hand)", file=sys.stderr)  # fmt: skip
        return 2
    return run(json.loads(args[0]))


if __name__ == "__main__":
    sys.exit(main())
