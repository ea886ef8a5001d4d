"""RunRecorder and CanTrafficLog: order, completeness, overflow, errors, formats."""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import threading
import time
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controller.service.records import CanTrafficLog, ProcessRunRecorder, RunRecorder

COLS = ("t", "depth", "yaw", "tau_z")
UNITS = {"t": "s", "depth": "m", "yaw": "rad", "tau_z": "N"}
NEVER_S = 1e9  # a flush period the writer never reaches during a test
#: both writers: a thread in this process, and a process of its own (the same file, byte
#: for byte: every test below marked with it holds both to the same contract)
RECORDERS = pytest.mark.parametrize("Rec", [RunRecorder, ProcessRunRecorder],
                                    ids=["thread", "process"])  # fmt: skip


def load(path: Path) -> np.ndarray:
    """The CSV as a 2-D float array, via numpy's own loader with the header names."""
    data: Any = np.genfromtxt(path, delimiter=",", names=True, comments="#", dtype=np.float64)
    data = np.atleast_1d(data)
    return np.column_stack([data[name] for name in data.dtype.names]).reshape(len(data), -1)


@pytest.fixture(autouse=True)
def no_thread_leak() -> Any:
    before = set(threading.enumerate())
    yield
    leaked = [t for t in set(threading.enumerate()) - before if t.is_alive()]
    assert not leaked, f"writer threads left running: {leaked}"


# -- RunRecorder ------------------------------------------------------------------------


@RECORDERS
def test_rows_recorded_fast_arrive_complete_and_in_order(
    Rec: type[RunRecorder], tmp_path: Path
) -> None:
    path = tmp_path / "run.csv"
    n = 20_000
    rng = np.random.default_rng(7)
    expected = rng.normal(scale=1e3, size=(n, len(COLS)))
    expected[:, 0] = np.arange(n) * 1e-3
    refused = 0
    # A small ring that wraps hundreds of times; the producer backs off when it is full,
    # so every row must arrive once, in order, and every refusal must be counted.
    with Rec(path, COLS, units=UNITS, ring_rows=64, flush_period_s=0.001) as rec:
        for row in expected:
            while not rec.record(row):
                refused += 1
                time.sleep(1e-4)
    assert rec.rows_written == n
    assert rec.dropped_rows == refused
    assert rec.write_errors == 0
    np.testing.assert_array_equal(load(path), expected)  # exact: repr round-trips


@RECORDERS
def test_ring_wraps_in_order_without_a_thread(Rec: type[RunRecorder], tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    rec = Rec(path, ("a", "b"), ring_rows=4)
    got = []
    for k in range(7):
        for j in range(3):
            assert rec.record(np.array([k, j], dtype=np.float64))
            got.append((k, j))
        assert rec.pending_rows == 3
        rec.flush()
        assert rec.pending_rows == 0
    rec.close()
    np.testing.assert_array_equal(load(path), np.array(got, dtype=np.float64))
    assert rec.rows_written == 21


@RECORDERS
def test_full_ring_drops_and_counts_without_blocking(
    Rec: type[RunRecorder], tmp_path: Path
) -> None:
    path = tmp_path / "run.csv"
    ring = 100
    n = 10_000
    rec = Rec(path, COLS, ring_rows=ring, flush_period_s=NEVER_S)
    rec.start()  # the writer sleeps for NEVER_S: it is "behind" for the whole test
    row = np.zeros(len(COLS))
    accepted = []
    t0 = time.perf_counter()
    for k in range(n):
        row[0] = k
        accepted.append(rec.record(row))
    elapsed_s = time.perf_counter() - t0
    assert accepted == [True] * ring + [False] * (n - ring)
    assert rec.dropped_rows == n - ring
    assert elapsed_s < 1.0, f"{n} record() calls took {elapsed_s:.3f} s"
    rec.close()
    assert rec.rows_written == ring
    np.testing.assert_array_equal(load(path)[:, 0], np.arange(ring, dtype=np.float64))


@RECORDERS
def test_close_flushes_everything_and_is_idempotent(Rec: type[RunRecorder], tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    rec = Rec(path, COLS, flush_period_s=NEVER_S)
    rec.start()
    rows = np.arange(40, dtype=np.float64).reshape(10, 4)
    for row in rows:
        assert rec.record(row)
    assert rec.rows_written == 0  # nothing yet: the writer has not woken
    rec.close()
    np.testing.assert_array_equal(load(path), rows)
    assert rec.rows_written == 10
    rec.close()  # again: nothing happens
    rec.close()
    assert rec.rows_written == 10
    assert not rec.record(rows[0])  # closed: refused and counted, not raised
    assert rec.dropped_rows == 1
    with pytest.raises(RuntimeError, match="closed"):
        rec.start()


@RECORDERS
def test_context_manager_closes_when_the_block_raises(
    Rec: type[RunRecorder], tmp_path: Path
) -> None:
    path = tmp_path / "run.csv"
    with pytest.raises(ValueError), Rec(path, COLS) as rec:
        rec.record(np.ones(4))
        rec.record(np.ones(3))  # a bug in the caller
    np.testing.assert_array_equal(load(path), np.ones((1, 4)))
    assert rec.rows_written == 1


@RECORDERS
def test_close_without_start_writes_the_file(Rec: type[RunRecorder], tmp_path: Path) -> None:
    path = tmp_path / "never_started.csv"
    rec = Rec(path, ("a",))
    rec.record(np.array([2.5]))
    rec.close()
    np.testing.assert_array_equal(load(path), [[2.5]])


@pytest.mark.parametrize(
    "bad", [np.zeros(3), np.zeros(5), np.zeros((1, 4)), np.zeros((4, 1)), np.float64(1.0)]
)
def test_wrong_row_shape_is_a_value_error(tmp_path: Path, bad: np.ndarray) -> None:
    rec = RunRecorder(tmp_path / "run.csv", COLS)
    with pytest.raises(ValueError, match=r"expected \(4,\)"):
        rec.record(bad)
    assert rec.dropped_rows == 0
    rec.close()


def test_a_row_that_is_not_an_array_is_a_type_error(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "run.csv", COLS)
    with pytest.raises(TypeError, match="numpy array"):
        rec.record([0.0, 1.0, 2.0, 3.0])  # type: ignore[arg-type]
    rec.close()


@RECORDERS
def test_other_dtypes_are_converted_to_float64(Rec: type[RunRecorder], tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with Rec(path, ("a", "b")) as rec:
        rec.record(np.array([1, 2], dtype=np.int32))
        rec.record(np.array([0.1, 0.5], dtype=np.float32))
    np.testing.assert_array_equal(load(path), [[1.0, 2.0], [np.float32(0.1), 0.5]])


@RECORDERS
def test_special_floats_round_trip(Rec: type[RunRecorder], tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    row = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, 1.7976931348623157e308, 0.1, 1 / 3])
    cols = [f"c{i}" for i in range(len(row))]
    with Rec(path, cols) as rec:
        rec.record(row)
    back = load(path)[0]
    np.testing.assert_array_equal(back, row)  # NaN == NaN here
    assert np.signbit(back[3])
    assert (
        path.read_text().splitlines()[1]
        == "nan,inf,-inf,-0.0,5e-324,1.7976931348623157e+308,0.1,0.3333333333333333"
    )


@RECORDERS
@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (5, 3), elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_any_float64_round_trips_exactly(
    Rec: type[RunRecorder],
    tmp_path_factory: pytest.TempPathFactory, rows: np.ndarray
) -> None:
    path = tmp_path_factory.mktemp("rt") / "run.csv"
    rec = Rec(path, ("a", "b", "c"))
    for row in rows:
        rec.record(row)
    rec.close()
    back = load(path)
    assert np.array_equal(back, rows, equal_nan=True)
    real = ~np.isnan(rows)  # a NaN is written as "nan": its sign and payload are not kept
    assert np.array_equal(np.signbit(back[real]), np.signbit(rows[real]))


@RECORDERS
def test_header_names_and_units_line(Rec: type[RunRecorder], tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with Rec(path, COLS, units={"depth": "m", "t": "s"}) as rec:
        rec.record(np.array([0.0, 1.5, 0.25, -3.0]))
    lines = path.read_text().splitlines()
    assert lines[0] == "t,depth,yaw,tau_z"
    assert lines[1] == "# units: t=s,depth=m"  # column order, only the given ones
    data = np.genfromtxt(path, delimiter=",", names=True, comments="#")
    assert data.dtype.names == COLS
    assert float(data["depth"]) == 1.5


@RECORDERS
def test_no_units_no_comment_line(Rec: type[RunRecorder], tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with Rec(path, ("a",)) as rec:
        rec.record(np.array([1.0]))
    assert path.read_text() == "a\n1.0\n"


@pytest.mark.parametrize(
    ("columns", "units", "words"),
    [
        ((), None, "at least one"),
        (("a", "a"), None, "twice"),
        (("a", "b c"), None, "identifier"),
        (("a", "x#"), None, "identifier"),
        (("a", "é"), None, "identifier"),
        (("a", "return"), None, "renamed"),
        (("a", "file"), None, "renamed"),
        (("a",), {"b": "m"}, "unknown column"),
        (("a",), {"a": "m,s"}, "without"),
        (("a",), {"a": "m\n"}, "without"),
    ],
)
def test_bad_columns_and_units_are_rejected(
    tmp_path: Path, columns: tuple[str, ...], units: dict[str, str] | None, words: str
) -> None:
    with pytest.raises(ValueError, match=words):
        RunRecorder(tmp_path / "run.csv", columns, units=units)


@pytest.mark.parametrize(("kw", "value"), [("ring_rows", 0), ("flush_period_s", 0.0)])
def test_bad_sizes_are_rejected(tmp_path: Path, kw: str, value: float) -> None:
    kwargs: dict[str, Any] = {kw: value}
    with pytest.raises(ValueError, match=kw):
        RunRecorder(tmp_path / "run.csv", COLS, **kwargs)


@RECORDERS
def test_unwritable_path_counts_an_error_and_never_raises(
    Rec: type[RunRecorder],
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "no_such_dir" / "run.csv"
    caplog.set_level(logging.ERROR, logger="rov.records")
    with Rec(path, COLS, flush_period_s=0.001) as rec:
        assert rec.write_errors == 1  # known right after start()
        assert rec.failed
        for _ in range(50):
            assert not rec.record(np.zeros(4))
        time.sleep(0.01)  # let the writer wake a few times: still one error
    assert rec.dropped_rows == 50
    assert rec.rows_written == 0
    assert rec.write_errors == 1
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert len(errors) == 1
    assert str(path) in errors[0].getMessage()
    assert not path.exists()


@RECORDERS
@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_disk_full_counts_an_error(
    Rec: type[RunRecorder], caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR, logger="rov.records")
    rec = Rec(Path("/dev/full"), COLS)  # every write: ENOSPC
    rec.start()
    assert rec.write_errors == 1
    assert not rec.record(np.zeros(4))
    rec.close()
    assert rec.dropped_rows == 1
    assert len(caplog.records) == 1


class _FullAfterHalf:
    """Stands in for the recorder's file: writes half of the next chunk, then ENOSPC."""

    def __init__(self, real: Any) -> None:
        self.real = real

    def write(self, data: memoryview) -> int:
        self.real.write(bytes(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, "No space left on device")

    def fileno(self) -> int:
        return int(self.real.fileno())

    def close(self) -> None:
        self.real.close()


def test_error_mid_run_keeps_whole_rows_and_drops_the_rest(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "run.csv"
    caplog.set_level(logging.ERROR, logger="rov.records")
    rec = RunRecorder(path, COLS, units=UNITS)
    good = np.arange(20, dtype=np.float64).reshape(5, 4) + 0.125
    for row in good:
        rec.record(row)
    rec.flush()
    assert rec.rows_written == 5
    rec._file = _FullAfterHalf(rec._file)  # type: ignore[assignment]  # the disk fills up
    for _ in range(7):
        rec.record(np.full(4, 9.0))
    rec.flush()  # fails: the 7 rows are lost, counted
    assert rec.write_errors == 1
    assert rec.failed
    for _ in range(3):
        assert not rec.record(np.full(4, 9.0))
        rec.flush()
    rec.close()
    assert rec.rows_written == 5
    assert rec.dropped_rows == 10
    assert rec.write_errors == 1
    assert len(caplog.records) == 1
    np.testing.assert_array_equal(load(path), good)  # the half-written line was cut off


# -- CanTrafficLog ------------------------------------------------------------------------


def frames() -> list[can.Message]:
    return [
        can.Message(timestamp=100.0, arbitration_id=0x101, data=b"\x01\x02", is_extended_id=False),
        can.Message(timestamp=100.001, arbitration_id=0x1ABCDE, data=bytes(range(8))),
        can.Message(timestamp=100.0015, arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(
            timestamp=100.25,
            arbitration_id=0x0,
            data=b"\xff" * 8,
            is_extended_id=False,
            is_rx=False,
        ),
        can.Message(timestamp=101.0, arbitration_id=0x1FFFFFFF, data=b"\x00\x80"),
    ]


def check_read_back(path: Path, sent: list[can.Message], *, relative_time: bool) -> None:
    got = list(can.LogReader(path))
    assert len(got) == len(sent)
    t0 = sent[0].timestamp
    for g, s in zip(got, sent, strict=True):
        assert g.arbitration_id == s.arbitration_id
        assert g.is_extended_id == s.is_extended_id
        assert bytes(g.data) == bytes(s.data)
        assert g.dlc == s.dlc
        assert g.is_rx == s.is_rx
        want_t = s.timestamp - t0 if relative_time else s.timestamp
        assert g.timestamp == pytest.approx(want_t, abs=1e-6)


@pytest.mark.parametrize(("suffix", "relative_time"), [(".asc", True), (".log", False)])
def test_frames_read_back_with_can_logreader(
    tmp_path: Path, suffix: str, relative_time: bool
) -> None:
    path = tmp_path / f"traffic{suffix}"
    sent = frames() * 40  # 200 frames, some written by the thread, the rest by close()
    with CanTrafficLog(path, flush_period_s=0.001) as log:
        for k, msg in enumerate(sent):
            assert log.log(msg)
            if k % 50 == 0:
                time.sleep(0.005)
    assert log.messages_written == len(sent)
    assert log.dropped == 0
    # ASC times are relative to the first frame; 40 repeats make them non-monotonic, so
    # check a monotonic set for time and the repeats for ids/data/order.
    ids = [m.arbitration_id for m in can.LogReader(path)]
    assert ids == [m.arbitration_id for m in sent]
    path2 = tmp_path / f"once{suffix}"
    with CanTrafficLog(path2) as log2:
        for msg in frames():
            log2.log(msg)
    check_read_back(path2, frames(), relative_time=relative_time)


def test_a_reused_message_is_logged_as_it_was(tmp_path: Path) -> None:
    path = tmp_path / "traffic.log"
    msg = can.Message(arbitration_id=0x200, data=bytearray(2), is_extended_id=False)
    with CanTrafficLog(path) as log:
        for k in range(5):  # the loop updates one preallocated frame in place
            msg.timestamp = 10.0 + k
            msg.data[0] = k
            log.log(msg)
    got = list(can.LogReader(path))
    assert [g.data[0] for g in got] == [0, 1, 2, 3, 4]
    assert [g.timestamp for g in got] == [10.0, 11.0, 12.0, 13.0, 14.0]


@pytest.mark.parametrize("name", ["traffic.blf", "traffic.csv", "traffic", "traffic.asc.gz"])
def test_unknown_extension_is_rejected_naming_the_path(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    with pytest.raises(ValueError, match=r"\.asc, \.log") as info:
        CanTrafficLog(path)
    assert str(path) in str(info.value)
    assert not path.exists()


def test_upper_case_extension_is_accepted(tmp_path: Path) -> None:
    with CanTrafficLog(tmp_path / "TRAFFIC.ASC") as log:
        log.log(frames()[0])
    assert len(list(can.LogReader(tmp_path / "TRAFFIC.ASC"))) == 1


def test_can_overflow_is_counted_without_blocking(tmp_path: Path) -> None:
    path = tmp_path / "traffic.log"
    log = CanTrafficLog(path, max_pending=10, flush_period_s=NEVER_S)
    log.start()
    msg = frames()[0]
    t0 = time.perf_counter()
    accepted = [log.log(msg) for _ in range(10_000)]
    elapsed_s = time.perf_counter() - t0
    assert accepted == [True] * 10 + [False] * 9_990
    assert log.dropped == 9_990
    assert elapsed_s < 1.0
    log.close()
    assert log.messages_written == 10
    assert len(list(can.LogReader(path))) == 10


def test_can_close_is_idempotent_and_refuses_later_frames(tmp_path: Path) -> None:
    path = tmp_path / "traffic.asc"
    log = CanTrafficLog(path, flush_period_s=NEVER_S)
    log.start()
    for msg in frames():
        log.log(msg)
    log.close()
    log.close()
    assert log.messages_written == 5
    assert not log.log(frames()[0])
    assert log.dropped == 1
    check_read_back(path, frames(), relative_time=True)


def test_can_unwritable_path_counts_an_error(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.ERROR, logger="rov.records")
    path = tmp_path / "no_such_dir" / "traffic.log"
    with CanTrafficLog(path, flush_period_s=0.001) as log:
        assert log.write_errors == 1
        assert log.failed
        assert not log.log(frames()[0])
    assert log.dropped == 1
    assert log.messages_written == 0
    assert len(caplog.records) == 1


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_can_disk_full_is_counted(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR, logger="rov.records")
    path = tmp_path / "full.log"
    path.symlink_to("/dev/full")  # opens fine; every flush: ENOSPC
    with CanTrafficLog(path, flush_period_s=NEVER_S) as log:
        assert log.write_errors == 0
        for msg in frames():
            assert log.log(msg)
        log.flush()  # the python-can writer buffers; our flush surfaces the error
        assert log.write_errors == 1
        assert log.failed
        assert not log.log(frames()[0])
    assert log.messages_written == 0
    assert log.dropped == 6
    assert len(caplog.records) == 1


def test_can_frames_from_a_virtual_bus(tmp_path: Path) -> None:
    """The loop's use: log each frame it sends and each it receives, stamped by its clock."""
    path = tmp_path / "traffic.log"
    clock_s = 0.0
    with (
        can.Bus(interface="virtual", channel="rec_test", receive_own_messages=False) as tx,
        can.Bus(interface="virtual", channel="rec_test") as rx,
        CanTrafficLog(path) as log,
    ):
        for k in range(20):
            clock_s += 0.005
            out = can.Message(arbitration_id=0x300 + k, data=[k], is_extended_id=False)
            tx.send(out)
            out.timestamp = clock_s
            out.is_rx = False
            log.log(out)
            got = rx.recv(timeout=1.0)
            assert got is not None
            got.timestamp = clock_s
            log.log(got)
    back = list(can.LogReader(path))
    assert [(m.arbitration_id, m.is_rx) for m in back] == [
        (0x300 + k, rx_) for k in range(20) for rx_ in (False, True)
    ]


def test_an_existing_record_is_never_overwritten(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.ERROR, logger="rov.records")
    for path, make in ((tmp_path / "run.csv", lambda p: RunRecorder(p, COLS)),
                       (tmp_path / "can.log", lambda p: CanTrafficLog(p))):  # fmt: skip
        path.write_text("the previous run\n")
        with make(path) as rec:
            assert rec.failed and rec.write_errors == 1
        assert path.read_text() == "the previous run\n"
    assert len(caplog.records) == 2


# -- ProcessRunRecorder: what only a writer process can do ---------------------------------


def test_the_writer_process_formats_and_exits(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    rec = ProcessRunRecorder(path, COLS, units=UNITS, flush_period_s=0.005)
    rec.start()
    proc = rec._proc
    assert proc is not None and proc.poll() is None
    assert proc.pid != os.getpid()
    rows = np.arange(400, dtype=np.float64).reshape(100, 4) / 7.0
    for row in rows:
        assert rec.record(row)
    rec.flush()  # returns once the process has written them
    assert rec.rows_written == 100
    rec.close()
    assert proc.poll() == 0  # gone, cleanly
    np.testing.assert_array_equal(load(path), rows)
    assert rec.dropped_rows == 0 and rec.write_errors == 0


def test_a_writer_process_that_dies_is_counted_and_never_raises(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "run.csv"
    caplog.set_level(logging.ERROR, logger="rov.records")
    rec = ProcessRunRecorder(path, COLS, flush_period_s=0.002)
    rec.start()
    good = np.arange(40, dtype=np.float64).reshape(10, 4)
    for row in good:
        rec.record(row)
    rec.flush()
    assert rec._proc is not None
    rec._proc.kill()
    rec._proc.wait()
    accepted = sum(rec.record(np.full(4, 9.0)) for _ in range(50))
    deadline = time.monotonic() + 5.0
    while not rec.failed and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.failed
    refused = sum(not rec.record(np.full(4, 9.0)) for _ in range(5))
    rec.close()
    assert refused == 5
    assert rec.rows_written == 10
    assert accepted + refused > 0 and rec.dropped_rows == 50 + 5  # every later row, counted
    assert rec.write_errors == 1
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert len(errors) == 1 and "writer process" in errors[0].getMessage()
    np.testing.assert_array_equal(load(path), good)


def test_a_write_error_in_the_writer_process_is_logged_here_once(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """The record goes to a FIFO (a pipe is written to, not refused) whose reader leaves
    after the first rows: the process's next write fails (EPIPE), it reports it, and this
    side logs it once, counts it, and drops every later row."""
    caplog.set_level(logging.ERROR, logger="rov.records")
    path = tmp_path / "run.fifo"
    os.mkfifo(path)
    got: list[bytes] = []
    reader_fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # so the writer's open returns
    rec = ProcessRunRecorder(path, COLS, flush_period_s=0.002)
    rec.start()
    rec.record(np.ones(4))
    rec.flush()
    deadline = time.monotonic() + 5.0
    while b"\n1.0,1.0,1.0,1.0\n" not in b"".join(got) and time.monotonic() < deadline:
        with contextlib.suppress(BlockingIOError):
            got.append(os.read(reader_fd, 4096))
        time.sleep(0.005)
    os.close(reader_fd)  # the reader leaves
    for _ in range(20):
        rec.record(np.full(4, 2.0))
        time.sleep(0.002)
    deadline = time.monotonic() + 5.0
    while not rec.failed and time.monotonic() < deadline:
        time.sleep(0.01)
    rec.close()
    assert b"".join(got).startswith(b"t,depth,yaw,tau_z\n")
    assert rec.failed and rec.write_errors == 1
    assert rec.rows_written == 1
    assert rec.dropped_rows == 20
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert len(errors) == 1 and "Broken pipe" in errors[0].getMessage()


def test_a_writer_process_that_cannot_start_is_counted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import controller.service.records as records

    def no_process(*a: object, **k: object) -> None:
        raise OSError(errno.EAGAIN, "Resource temporarily unavailable")

    caplog.set_level(logging.ERROR, logger="rov.records")
    monkeypatch.setattr(records.subprocess, "Popen", no_process)
    rec = ProcessRunRecorder(tmp_path / "run.csv", COLS)
    rec.start()
    assert rec.failed and rec.write_errors == 1
    assert not rec.record(np.zeros(4))  # never raises
    rec.close()
    assert rec.dropped_rows == 1 and rec.rows_written == 0
    assert "did not start" in caplog.records[0].getMessage()


def _wait_ignoring(pid: int, sigs: tuple[int, ...], timeout_s: float = 10.0) -> None:
    """Until the process ignores ``sigs`` (its SigIgn mask in /proc)."""
    want = sum(1 << (int(s) - 1) for s in sigs)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigIgn:") and int(line.split()[1], 16) & want == want:
                return
        time.sleep(0.005)
    raise AssertionError(f"process {pid} does not ignore {sigs}")


def test_a_stop_signal_does_not_take_the_writer_process_down(tmp_path: Path) -> None:
    """systemd stops a service by SIGTERM to its whole control group, a Ctrl-C reaches the
    whole foreground group: the writer process ignores both and finishes at the end of
    the data, so the record keeps every row up to the service's own close (review: the
    last 0.3-0.5 s of every run were lost)."""
    import signal

    path = tmp_path / "run.csv"
    rec = ProcessRunRecorder(path, COLS, flush_period_s=0.002)
    rec.start()
    assert rec._proc is not None
    rows = np.arange(800, dtype=np.float64).reshape(200, 4)
    for row in rows[:100]:
        assert rec.record(row)
    _wait_ignoring(rec._proc.pid, (signal.SIGINT, signal.SIGTERM))  # its start-up is done
    os.kill(rec._proc.pid, signal.SIGTERM)
    os.kill(rec._proc.pid, signal.SIGINT)
    time.sleep(0.05)
    assert rec._proc.poll() is None  # still there
    for row in rows[100:]:  # the service's shutdown cycles
        assert rec.record(row)
    rec.close()
    assert rec.rows_written == 200 and rec.dropped_rows == 0 and rec.write_errors == 0
    np.testing.assert_array_equal(load(path), rows)


def test_close_is_bounded_when_the_writer_process_makes_no_progress(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A writer process that is stopped (or stuck on a dead disk) with the pipe full: close()
    gives it CLOSE_WAIT_S in all, then kills it and counts every row it did not write."""
    import signal

    caplog.set_level(logging.ERROR, logger="rov.records")
    monkeypatch.setattr(ProcessRunRecorder, "CLOSE_WAIT_S", 1.0)
    rec = ProcessRunRecorder(tmp_path / "run.csv", [f"c{i}" for i in range(88)],
                             flush_period_s=NEVER_S)  # fmt: skip
    rec.start()
    assert rec._proc is not None
    os.kill(rec._proc.pid, signal.SIGSTOP)
    n = 3000  # 2 MB: more than the pipe holds
    for k in range(n):
        rec.record(np.full(88, float(k)))
    t0 = time.monotonic()
    rec.close()
    assert time.monotonic() - t0 < 10.0
    assert rec._proc.poll() is not None
    assert rec.rows_written == 0 and rec.dropped_rows == n
    assert rec.write_errors == 1 and rec.failed
    assert "exited with status" in caplog.records[0].getMessage()


def test_rows_are_never_counted_twice_when_the_writer_process_dies(tmp_path: Path) -> None:
    """Killed while the pipe holds rows: every recorded row is either in the file (and in
    rows_written) or in dropped_rows, never both (review: a write cut short by the death was
    counted dropped as a whole)."""
    import signal

    path = tmp_path / "run.csv"
    rec = ProcessRunRecorder(path, [f"c{i}" for i in range(88)], flush_period_s=NEVER_S)
    rec.start()
    assert rec._proc is not None
    _wait_ignoring(rec._proc.pid, (signal.SIGINT, signal.SIGTERM))  # started
    os.kill(rec._proc.pid, signal.SIGSTOP)  # it falls behind (a slow disk, a busy core)
    n = 6000  # 4 MB: four times the pipe
    for k in range(n):
        assert rec.record(np.full(88, float(k)))
    flusher = threading.Thread(target=rec.flush)  # fills the pipe, then waits for room
    flusher.start()
    time.sleep(0.3)
    os.kill(rec._proc.pid, signal.SIGCONT)
    time.sleep(0.02)  # it writes some of them …
    rec._proc.kill()  # … and dies
    flusher.join(15.0)
    rec.close()
    in_file = len(path.read_text().splitlines()) - 1  # the header
    assert in_file == rec.rows_written
    assert rec.rows_written + rec.dropped_rows == n
