"""The socket-pair CAN bus against python-can's bus contract (as python-can's own
back-to-back tests check a backend), and across processes."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import can
import pytest

from firmware_iface.can_link import CanLink, SendResult
from firmware_iface.pair_bus import SocketPairBus, socket_pair

TIMEOUT = 1.0


@pytest.fixture
def buses() -> Iterator[tuple[SocketPairBus, SocketPairBus]]:
    a, b = SocketPairBus.pair()
    yield a, b
    a.shutdown()
    b.shutdown()


def _same(got: can.Message | None, sent: can.Message) -> None:
    assert got is not None, "no message received"
    assert got.arbitration_id == sent.arbitration_id
    assert got.is_extended_id == sent.is_extended_id
    assert got.is_remote_frame == sent.is_remote_frame
    assert got.is_error_frame == sent.is_error_frame
    assert got.is_fd == sent.is_fd
    assert got.bitrate_switch == sent.bitrate_switch
    assert got.error_state_indicator == sent.error_state_indicator
    assert got.dlc == sent.dlc
    if not sent.is_remote_frame:
        assert bytes(got.data) == bytes(sent.data)
    assert got.is_rx


def _both_ways(a: can.BusABC, b: can.BusABC, msg: can.Message) -> None:
    a.send(msg)
    _same(b.recv(TIMEOUT), msg)
    assert a.recv(0) is None  # nothing comes back to the sender
    msg.arbitration_id += 1
    b.send(msg)
    _same(a.recv(TIMEOUT), msg)


def test_no_message(buses: tuple[SocketPairBus, SocketPairBus]) -> None:
    a, _ = buses
    assert a.recv(0) is None
    t0 = time.monotonic()
    assert a.recv(0.05) is None
    assert time.monotonic() - t0 >= 0.04


@pytest.mark.parametrize("msg", [
    can.Message(is_extended_id=False, arbitration_id=0x100, data=[1, 2, 3, 4, 5, 6, 7, 8]),
    can.Message(is_extended_id=True, arbitration_id=0x123456, data=[10, 11, 12, 13, 14, 15]),
    can.Message(is_extended_id=False, arbitration_id=0x200, is_remote_frame=True, dlc=4),
    can.Message(is_extended_id=False, arbitration_id=0x300, data=[4, 5, 6]),
    can.Message(is_extended_id=False, arbitration_id=0x301, data=[]),
    can.Message(is_fd=True, is_extended_id=True, arbitration_id=0x56789, data=[0xFF] * 64),
    can.Message(is_fd=True, bitrate_switch=True, error_state_indicator=True,
                is_extended_id=True, arbitration_id=0x98765, data=[0xFF] * 48),
    can.Message(is_error_frame=True, arbitration_id=0x20000080, is_extended_id=True,
                data=[0] * 8),
], ids=["standard", "extended", "remote", "dlc3", "dlc0", "fd", "fd_brs", "error"])  # fmt: skip
def test_frames_cross_unchanged(buses: tuple[SocketPairBus, SocketPairBus],
                                msg: can.Message) -> None:  # fmt: skip
    _both_ways(*buses, msg)


def test_order_and_timestamps(buses: tuple[SocketPairBus, SocketPairBus]) -> None:
    a, b = buses
    t0 = time.time()
    n = 150  # within the queue (≈ 170 classic frames): send(timeout=None) would block
    for i in range(n):
        a.send(can.Message(arbitration_id=i, data=[i & 0xFF], is_extended_id=False))
    got = [b.recv(TIMEOUT) for _ in range(n)]
    assert [m.arbitration_id for m in got if m] == list(range(n))
    ts = [m.timestamp for m in got if m]
    assert ts == sorted(ts) and t0 - 1.0 <= ts[0] <= time.time() + 1.0


def test_receive_own_messages() -> None:
    a, b = SocketPairBus.pair(receive_own_messages=True)
    try:
        msg = can.Message(arbitration_id=0x10, data=[1], is_extended_id=False)
        a.send(msg)
        own = a.recv(TIMEOUT)
        assert own is not None and own.arbitration_id == 0x10 and not own.is_rx
        _same(b.recv(TIMEOUT), msg)
    finally:
        a.shutdown()
        b.shutdown()


def test_filters(buses: tuple[SocketPairBus, SocketPairBus]) -> None:
    a, b = buses
    b.set_filters([{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}])
    a.send(can.Message(arbitration_id=0x02, data=[1], is_extended_id=False))
    a.send(can.Message(arbitration_id=0x123, data=[2], is_extended_id=False))
    got = b.recv(TIMEOUT)
    assert got is not None and got.arbitration_id == 0x123
    assert b.recv(0.05) is None


def test_full_queue_times_out_and_never_blocks(buses: tuple[SocketPairBus, SocketPairBus]
                                               ) -> None:  # fmt: skip
    a, b = buses
    msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
    sent = 0
    with pytest.raises(can.CanTimeoutError):
        for _ in range(100_000):
            a.send(msg, timeout=0.0)
            sent += 1
    assert sent > 100  # the queue holds ≈ 170 classic frames
    t0 = time.monotonic()
    with pytest.raises(can.CanTimeoutError):
        a.send(msg, timeout=0.05)
    assert 0.04 <= time.monotonic() - t0 < 1.0
    assert b.recv(0) is not None  # room again
    a.send(msg, timeout=0.0)


def test_peer_gone_is_an_operation_error() -> None:
    a, b = SocketPairBus.pair()
    b.shutdown()
    with pytest.raises(can.CanOperationError):
        a.recv(0.1)
    with pytest.raises(can.CanOperationError):
        a.send(can.Message(arbitration_id=1, data=[1], is_extended_id=False), timeout=0.1)
    a.shutdown()


def test_shutdown_twice_context_manager_and_use_after() -> None:
    a, b = SocketPairBus.pair()
    with a:
        pass
    a.shutdown()
    with pytest.raises(can.CanOperationError):
        a.send(can.Message(arbitration_id=1, is_extended_id=False))
    b.shutdown()
    b.shutdown()


def test_bad_channel_is_an_initialization_error() -> None:
    with pytest.raises(can.CanInitializationError):
        SocketPairBus()
    with pytest.raises(can.CanInitializationError):
        SocketPairBus("not-a-number")
    import socket

    s1, s2 = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    with pytest.raises(can.CanInitializationError, match="SOCK_SEQPACKET"):
        SocketPairBus(s1)
    s1.close()
    s2.close()


def test_through_python_can_and_a_notifier() -> None:
    sa, sb = socket_pair()
    a = can.Bus(interface="socketpair", channel=sa.detach())
    b = SocketPairBus(sb)
    got: list[can.Message] = []
    done = threading.Event()

    def on(msg: can.Message) -> None:
        got.append(msg)
        if len(got) == 5:
            done.set()

    notifier = can.Notifier(b, [on], timeout=0.05)
    try:
        for i in range(5):
            a.send(can.Message(arbitration_id=0x180 + i, data=[i] * 8, is_extended_id=False))
        assert done.wait(2.0)
        assert [m.arbitration_id for m in got] == [0x180 + i for i in range(5)]
    finally:
        notifier.stop()
        a.shutdown()
        b.shutdown()


_CHILD = """
import sys, can
bus = can.Bus(interface="socketpair", channel=int(sys.argv[1]))
for _ in range(int(sys.argv[2])):
    m = bus.recv(5.0)
    bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=m.data,
                         is_extended_id=m.is_extended_id), timeout=1.0)
bus.shutdown()
"""


def test_across_processes_and_under_can_link() -> None:
    """A child process at the other end echoes each frame; CanLink runs on this end."""
    sa, sb = socket_pair()
    fd = sb.fileno()
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(fd), "20"], pass_fds=(fd,))
    sb.close()
    link = CanLink(bus=SocketPairBus(sa), send_timeout_s=0.01)
    try:
        for k in range(10):
            assert link.send_command([float(k)] * 8, True) is SendResult.OK
        seen = 0
        t_end = time.monotonic() + 10.0
        while seen < 20 and time.monotonic() < t_end:
            seen += len(link.poll(time.monotonic())) + link.stats.undecoded
            link.stats.undecoded = 0
            time.sleep(0.001)
        # the echoes come back under id + 1 (0x101, 0x102): decoded or counted
        assert link.stats.rx_frames == 20
        assert child.wait(10.0) == 0
    finally:
        link.shutdown()
        if child.poll() is None:
            child.kill()


def test_kernel_timestamps_stamp_when_the_frame_was_queued() -> None:
    """kernel_timestamps: a frame's timestamp is the kernel's (queued), not the sender's;
    the sender's stamp stays the default. Frames sent before and after a sleep are
    stamped that far apart though both are read later, together."""
    sa, sb = socket_pair()
    a, b = SocketPairBus(sa), SocketPairBus(sb, kernel_timestamps=True)
    try:
        t0 = time.time()
        a.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        time.sleep(0.05)
        t1 = time.time()
        a.send(can.Message(arbitration_id=0x11, data=b"\x02", is_extended_id=False))
        time.sleep(0.05)
        first, second = b.recv(TIMEOUT), b.recv(TIMEOUT)
        assert first is not None and second is not None
        assert [first.arbitration_id, second.arbitration_id] == [0x10, 0x11]
        assert t0 <= first.timestamp < t0 + 0.02, (first.timestamp - t0)
        assert t1 <= second.timestamp < t1 + 0.02, (second.timestamp - t1)
        assert bytes(second.data) == b"\x02"
        b.send(can.Message(arbitration_id=0x12, data=b"", is_extended_id=False))
        t2 = time.time()
        back = a.recv(TIMEOUT)  # the default end: the sender's time.time() before it sent
        assert back is not None and back.timestamp <= t2
    finally:
        a.shutdown()
        b.shutdown()
