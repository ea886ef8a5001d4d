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


# ---------------------------------------------------------------------------- no Message
# CanLink's hot path: send_classic and recv_raw, the same datagrams as send and recv


def _datagram(sock_end: SocketPairBus) -> bytes:
    """The next raw datagram at ``sock_end``, its 8-byte timestamp zeroed."""
    data = sock_end._sock.recv(100)
    return bytes(8) + data[8:]


@pytest.mark.parametrize("n", [0, 1, 3, 8])
def test_send_classic_is_send_byte_for_byte(buses: tuple[SocketPairBus, SocketPairBus],
                                            n: int) -> None:  # fmt: skip
    a, b = buses
    payload = bytes(range(0xA0, 0xA0 + n))
    a.send(can.Message(arbitration_id=0x101, data=payload, is_extended_id=False))
    a.send_classic(0x101, payload)
    first, second = _datagram(b), _datagram(b)
    assert second == first and len(second) == 16 + n
    # and a receiver with a Message sees the frame sent without one as it was sent
    t0 = time.time()
    a.send_classic(0x7FF, payload)
    got = b.recv(TIMEOUT)
    _same(got, can.Message(arbitration_id=0x7FF, data=payload, is_extended_id=False))
    assert got is not None and t0 <= got.timestamp <= time.time()


def test_send_classic_refuses_what_is_no_classic_frame(buses: tuple[SocketPairBus, SocketPairBus]
                                                       ) -> None:  # fmt: skip
    a, b = buses
    with pytest.raises(can.CanOperationError, match="9 data bytes"):
        a.send_classic(0x100, bytes(9))
    assert b.recv(0) is None
    with pytest.raises(can.CanTimeoutError):  # a full queue: the same timeout as send's
        for _ in range(100_000):
            a.send_classic(0x100, bytes(8), timeout=0.0)
    a.shutdown()
    with pytest.raises(can.CanOperationError, match="shut down"):
        a.send_classic(0x100, b"")


@pytest.mark.parametrize("msg", [
    can.Message(is_extended_id=False, arbitration_id=0x100, data=[1, 2, 3, 4, 5, 6, 7, 8]),
    can.Message(is_extended_id=True, arbitration_id=0x123456, data=[10, 11, 12]),
    can.Message(is_extended_id=False, arbitration_id=0x200, is_remote_frame=True, dlc=4),
    can.Message(is_extended_id=False, arbitration_id=0x301, data=[]),
    can.Message(is_fd=True, is_extended_id=True, arbitration_id=0x56789, data=[0xFF] * 64),
    can.Message(is_error_frame=True, arbitration_id=0x20000080, is_extended_id=True,
                data=[0] * 8),
], ids=["standard", "extended", "remote", "dlc0", "fd", "error"])  # fmt: skip
def test_recv_raw_is_recv_without_a_message(buses: tuple[SocketPairBus, SocketPairBus],
                                            msg: can.Message) -> None:  # fmt: skip
    from firmware_iface.pair_bus import FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE

    a, b = buses
    assert b.recv_raw() is None  # nothing waits: None at once
    a.send(msg)
    a.send(msg)
    via_recv = b.recv(TIMEOUT)
    t0 = time.monotonic()
    while (raw := b.recv_raw()) is None:
        assert time.monotonic() - t0 < TIMEOUT
    ts, arb, flags, dlc, data = raw
    assert via_recv is not None
    assert arb == via_recv.arbitration_id and dlc == via_recv.dlc
    assert bool(flags & FLAG_EXTENDED) == via_recv.is_extended_id
    assert bool(flags & FLAG_REMOTE) == via_recv.is_remote_frame
    assert bool(flags & FLAG_ERROR) == via_recv.is_error_frame
    assert bool(flags & FLAG_FD) == via_recv.is_fd
    assert data == (b"" if msg.is_remote_frame else bytes(via_recv.data))
    assert via_recv.timestamp <= ts <= time.time()
    assert b.recv_raw() is None


def test_recv_raw_hands_own_frames_and_raises_as_recv() -> None:
    a, b = SocketPairBus.pair(receive_own_messages=True)
    try:
        a.send_classic(0x10, b"\x01\x02")
        own = a.recv_raw()
        assert own is not None and own[1:] == (0x10, 0, 2, b"\x01\x02")
        assert b.recv_raw() is not None
        b.shutdown()
        with pytest.raises(can.CanOperationError, match="other end is closed"):
            a.recv_raw()
    finally:
        a.shutdown()
        b.shutdown()
    with pytest.raises(can.CanOperationError, match="shut down"):
        a.recv_raw()


@pytest.mark.parametrize(("na", "nb"), [(8, 8), (0, 3), (8, 1)])
def test_send_classic_pair_is_two_send_classic_byte_for_byte(
        buses: tuple[SocketPairBus, SocketPairBus], na: int, nb: int) -> None:  # fmt: skip
    a, b = buses
    pa, pb = bytes(range(0x10, 0x10 + na)), bytes(range(0xE0, 0xE0 + nb))
    a.send_classic(0x100, pa)
    a.send_classic(0x101, pb)
    assert a.send_classic_pair(0x100, pa, 0x101, pb) == (None, None)
    one = [_datagram(b), _datagram(b)]
    two = [_datagram(b), _datagram(b)]
    assert two == one and [len(d) for d in two] == [16 + na, 16 + nb]
    assert b.recv(0) is None


def test_send_classic_pair_sends_the_second_whatever_the_first_did() -> None:
    a, b = SocketPairBus.pair()
    try:
        ea, eb = a.send_classic_pair(0x100, bytes(9), 0x101, b"\x05")  # the first no frame
        assert isinstance(ea, can.CanOperationError) and "9 data bytes" in str(ea)
        assert eb is None
        raw = b.recv_raw()
        assert raw is not None and raw[1:] == (0x101, 0, 1, b"\x05")
        while a.send_classic_pair(0x100, bytes(8), 0x101, bytes(8), timeout=0.0) == (None,
                                                                                     None):
            pass  # fill the queue
        ea, eb = a.send_classic_pair(0x100, bytes(8), 0x101, bytes(8), timeout=0.0)
        assert isinstance(ea, can.CanTimeoutError) and isinstance(eb, can.CanTimeoutError)
        a.shutdown()
        ea, eb = a.send_classic_pair(0x100, b"", 0x101, b"")
        assert "shut down" in str(ea) and "shut down" in str(eb)
    finally:
        a.shutdown()
        b.shutdown()
    own, peer = SocketPairBus.pair(receive_own_messages=True)
    try:  # its own frames come back, in order, as send_classic's
        assert own.send_classic_pair(0x100, b"\x01", 0x101, b"\x02") == (None, None)
        got = [own.recv_raw(), own.recv_raw()]
        assert [g[1:] if g else None for g in got] == [(0x100, 0, 1, b"\x01"),
                                                       (0x101, 0, 1, b"\x02")]
    finally:
        own.shutdown()
        peer.shutdown()


def test_waiting_says_when_recv_raw_has_something_to_say() -> None:
    """waiting(): False only when recv_raw would return None; a frame, an own frame, the
    peer gone and the bus shut down are all True (recv_raw then hands or raises)."""
    a, b = SocketPairBus.pair()
    try:
        assert not b.waiting() and b.recv_raw() is None
        a.send_classic(0x10, b"\x01")
        t0 = time.monotonic()
        while not b.waiting():
            assert time.monotonic() - t0 < TIMEOUT
        assert b.recv_raw() is not None and not b.waiting()
        a.shutdown()  # the peer gone: an event, and recv_raw raises
        assert b.waiting()
        with pytest.raises(can.CanOperationError, match="other end is closed"):
            b.recv_raw()
    finally:
        a.shutdown()
        b.shutdown()
    assert b.waiting()  # shut down: recv_raw raises
    own, peer = SocketPairBus.pair(receive_own_messages=True)
    try:
        own.send_classic(0x11, b"")
        assert own.waiting() and own.recv_raw() is not None
    finally:
        own.shutdown()
        peer.shutdown()


def test_can_link_empty_poll_does_not_receive(monkeypatch: pytest.MonkeyPatch) -> None:
    """CanLink.poll on a quiet socket pair: one waiting(), no recv_raw; a status that then
    comes is decoded as before, and the peer gone is a counted receive error."""
    from firmware_iface.can_link import CanLink
    from firmware_iface.thruster_protocol import (
        DriverFault,
        DriverState,
        DriverStatus,
        DriverStatusEncoder,
    )

    a, b = SocketPairBus.pair()
    link = CanLink(bus=b)
    try:
        calls: list[int] = []
        real = b.recv_raw

        def counted() -> object:
            calls.append(1)
            return real()

        monkeypatch.setattr(b, "recv_raw", counted)
        assert link.poll(0.0) == [] and calls == []
        st = DriverStatus(3, 12.5, 1.25, 24.0, 30.0, DriverFault(0), DriverState.ARMED, 7)
        frame = DriverStatusEncoder().encode(st)
        a.send_classic(frame.arbitration_id, frame.data)
        t0 = time.monotonic()
        got: list[object] = []
        while not got:
            assert time.monotonic() - t0 < TIMEOUT
            got = [m for _t, m in link.poll(1.5)]
        (m,) = got
        assert isinstance(m, DriverStatus) and m.node == 3 and m.counter == 7
        assert m.state is DriverState.ARMED and m.speed_rps == pytest.approx(12.5, abs=0.1)
        a.shutdown()
        assert link.poll(2.0) == [] and link.stats.rx_errors == 1
    finally:
        link.shutdown()
        a.shutdown()


def test_a_filter_sends_can_link_through_python_can(buses: tuple[SocketPairBus, SocketPairBus]
                                                    ) -> None:  # fmt: skip
    """recv_raw applies no filter: with one set, CanLink reads through recv, which does."""
    from firmware_iface.thruster_protocol import (
        DriverFault,
        DriverState,
        DriverStatus,
        DriverStatusEncoder,
    )

    a, b = buses
    link = CanLink(bus=a)
    enc = DriverStatusEncoder()
    st = [DriverStatus(n, 10.0, 1.0, 24.0, 30.0, DriverFault.NONE, DriverState.ARMED, n)
          for n in (1, 2)]  # fmt: skip
    for s in st:
        f = enc.encode(s)
        b.send(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))
    assert a.raw_frames
    t0 = time.monotonic()
    got: list[object] = []
    while len(got) < 2 and time.monotonic() - t0 < TIMEOUT:
        got += [m.message for m in link.poll(0.0)]
    assert [m.node for m in got] == [1, 2]  # type: ignore[attr-defined]
    one = enc.encode(st[0]).arbitration_id
    a.set_filters([{"can_id": one, "can_mask": 0x7FF, "extended": False}])
    assert not a.raw_frames
    for s in st:
        f = enc.encode(s)
        b.send(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))
    time.sleep(0.05)
    assert [m.message.node for m in link.poll(0.0)] == [1]  # type: ignore[attr-defined]
