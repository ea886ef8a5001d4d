"""SerialLink over a real pseudo-terminal, pyserial's loop://, and a port that vanishes."""

from __future__ import annotations

import contextlib
import os
import socket
import termios
import time
import tty
from collections.abc import Iterator

import pytest
import serial

from firmware_iface import board_protocol as bp
from firmware_iface.errors import LinkClosedError, LinkError
from firmware_iface.serial_link import LinkState, SerialLink, TimestampedFrame


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    os.close(slave)
    with contextlib.suppress(OSError):  # a test may have closed it to make the port vanish
        os.close(master)


def poll_until(link: SerialLink, n: int, timeout_s: float = 2.0) -> list[TimestampedFrame]:
    """Poll (with the real clock as host time) until ``n`` frames or ``timeout_s`` s."""
    out: list[TimestampedFrame] = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out += link.poll(time.monotonic())
        if len(out) < n:
            time.sleep(0.002)
    return out


MESSAGES: list[bp.BoardMessage] = [
    bp.Heading(1.0),
    bp.Attitude(0.1, -0.2),
    bp.Accel(0.0, 0.1, -9.81),
    bp.Pressure(150_000.0, 10.0),
]


def test_pty_frames_arrive_decoded(pty_pair: tuple[int, str]) -> None:
    master, path = pty_pair
    with SerialLink(path, baudrate=921_600) as link:
        assert link.state is LinkState.UP
        stream = b"".join(bp.encode(m, k, 1000 * k) for k, m in enumerate(MESSAGES * 50))
        os.write(master, b"\x00" + stream)
        got = poll_until(link, len(MESSAGES) * 50)
        assert [f.frame.seq for f in got] == list(range(200))
        assert [type(f.frame.message) for f in got[:4]] == [type(m) for m in MESSAGES]
        assert all(isinstance(f.host_time_s, float) for f in got)
        assert link.decoder.stats.ok == 200
        assert link.stats.bytes_read == len(stream) + 1


def test_poll_attaches_given_host_time_and_is_bounded() -> None:
    with SerialLink("loop://", baudrate=115_200, max_read_bytes=64) as link:
        frame = bp.encode(bp.Heading(0.5), 0, 0)  # 16 bytes
        assert link.write(frame * 10)
        first = link.poll(now_s=12.5)
        assert len(first) == 4  # 64 bytes read = 4 frames
        assert all(f.host_time_s == 12.5 for f in first)
        rest: list[TimestampedFrame] = []
        for i in range(5):
            rest += link.poll(now_s=13.0 + i)
        assert len(first) + len(rest) == 10
        assert link.poll(now_s=20.0) == []


def test_vanishing_port_reports_link_down(pty_pair: tuple[int, str]) -> None:
    master, path = pty_pair
    link = SerialLink(path)
    try:
        os.write(master, bp.encode(bp.Heading(0.5), 0, 0))
        assert len(poll_until(link, 1)) == 1
        os.close(master)  # the other end disappears, like an unplugged USB adapter
        assert link.poll(1.0) == []  # caught, not raised
        assert link.state is LinkState.DOWN
        assert not link.link_up
        assert link.stats.read_errors == 1
        assert link.stats.link_down_events == 1
        assert link.last_error
        assert link.poll(2.0) == []  # still down, quietly
        assert link.write(b"x") is False
        assert link.stats.read_errors == 1
    finally:
        link.close()


def test_bytes_arriving_after_an_empty_read_are_no_hang_up(
    pty_pair: tuple[int, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """With VMIN = 0 (pyserial's own setting, back if anything reconfigures the port) a
    POSIX port reads 0 bytes when empty and when hung up alike; the link then asks
    select(). A frame landing between the empty read and select() makes the port readable
    without a hang-up: it is read, and the link stays up (review finding: it went DOWN)."""
    import firmware_iface.serial_link as sl

    master, path = pty_pair
    link = SerialLink(path)
    _set_vmin(link, 0)
    real_select = sl.select.select
    frame = bp.encode(bp.Attitude(0.1, 0.0), 0, 0)

    class SpuriousWake:  # the link's poll(2) says readable, as a signal's wake-up can
        def poll(self, _timeout: float) -> list[tuple[int, int]]:
            return [(link._fd, sl.select.POLLIN)]

    monkeypatch.setattr(link, "_poller", SpuriousWake())

    def select_after_arrival(*a: object) -> object:
        os.write(master, frame)  # just after the empty read(2)
        time.sleep(0.005)  # the pty hands it over
        return real_select(*a)  # type: ignore[arg-type]

    try:
        monkeypatch.setattr(sl.select, "select", select_after_arrival)
        got = link.poll(1.0)
        monkeypatch.setattr(sl.select, "select", real_select)
        assert link.state is LinkState.UP and link.stats.read_errors == 0, link.last_error
        got += poll_until(link, 1 - len(got)) if not got else []
        assert [f.frame for f in got] == bp.BoardDecoder().feed(frame)
    finally:
        link.close()


def _set_vmin(link: SerialLink, vmin: int) -> None:
    fd = link._fd
    attrs = termios.tcgetattr(fd)
    attrs[6][termios.VMIN] = vmin
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def test_an_empty_port_is_one_poll_and_a_hang_up_is_still_seen(
    pty_pair: tuple[int, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """An empty port is one poll(2): no read(2) (its EAGAIN is a Python exception) and no
    select(); the link sets VMIN = 1, so a read that finds nothing after all is EAGAIN too;
    a hang-up still takes the link DOWN."""
    import firmware_iface.serial_link as sl

    master, path = pty_pair
    link = SerialLink(path)
    assert termios.tcgetattr(link._fd)[6][termios.VMIN] == 1
    calls: list[object] = []
    reads: list[int] = []
    real_select = sl.select.select
    real_read = sl.os.read

    def counted(*a: object) -> object:
        calls.append(a)
        return real_select(*a)  # type: ignore[arg-type]

    def counted_read(fd: int, n: int) -> bytes:
        reads.append(fd)
        return real_read(fd, n)

    monkeypatch.setattr(sl.select, "select", counted)
    monkeypatch.setattr(sl.os, "read", counted_read)
    try:
        assert link.poll(0.0) == [] and link.poll_arrays() == 0
        assert calls == [] and reads == [] and link.state is LinkState.UP
        frame = bp.encode(bp.Attitude(0.1, 0.0), 0, 0)
        os.write(master, frame)
        got = poll_until(link, 1)
        assert [f.frame for f in got] == bp.BoardDecoder().feed(frame)
        os.close(master)  # the other end goes: a hang-up
        deadline = time.monotonic() + 2.0
        while link.state is LinkState.UP and time.monotonic() < deadline:
            link.poll(0.0)
            time.sleep(0.01)
        assert link.state is LinkState.DOWN and link.stats.link_down_events == 1
    finally:
        link.close()


class _FlakyPort:
    """Stands in for a pyserial port whose device fails on read."""

    in_waiting = 5

    def read(self, n: int) -> bytes:
        raise serial.SerialException("device disconnected")

    def write(self, data: bytes) -> int:
        raise OSError(5, "Input/output error")

    def close(self) -> None:
        pass


def test_reopen_after_failure() -> None:
    with SerialLink("loop://") as link:
        link._port = _FlakyPort()
        assert link.poll(0.0) == []
        assert link.state is LinkState.DOWN
        assert link.reopen() is True
        assert link.state is LinkState.UP
        assert link.write(bp.encode(bp.Heading(0.5), 0, 0))
        assert len(link.poll(1.0)) == 1
        assert link.stats.reopen_attempts == 1


def test_write_failure_is_link_down() -> None:
    with SerialLink("loop://") as link:
        link._port = _FlakyPort()
        assert link.write(b"abc") is False
        assert link.state is LinkState.DOWN
        assert link.stats.write_errors == 1


def test_reopen_failure_stays_down(tmp_path: os.PathLike[str]) -> None:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    link = SerialLink(path)
    try:
        os.close(master)
        os.close(slave)
        link.poll(0.0)
        link.url = os.path.join(str(tmp_path), "no-such-tty")
        assert link.reopen() is False
        assert link.state is LinkState.DOWN
    finally:
        link.close()


def test_open_failure_is_loud() -> None:
    with pytest.raises(LinkError):
        SerialLink("/dev/does-not-exist-ttyUSB9")


def test_close_is_idempotent_and_use_after_close_raises() -> None:
    link = SerialLink("loop://")
    link.close()
    link.close()
    assert link.state is LinkState.CLOSED
    with pytest.raises(LinkClosedError):
        link.poll(0.0)
    with pytest.raises(LinkClosedError):
        link.write(b"")


def test_socket_url_transport() -> None:
    """socket://host:port works unchanged (loopback only)."""
    server = socket.create_server(("127.0.0.1", 0))
    try:
        port = server.getsockname()[1]
        with SerialLink(f"socket://127.0.0.1:{port}") as link:
            conn, _ = server.accept()
            with conn:
                stream = b"".join(bp.encode(bp.Heading(0.25), k, k) for k in range(100))
                conn.sendall(stream)
                got = poll_until(link, 100)
            assert [f.frame.seq for f in got] == list(range(100))
    finally:
        server.close()
