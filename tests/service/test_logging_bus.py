"""The wrappers around the HIL's socket pair keep its path without a Message: the CAN
traffic log writes the same lines from it, the HIL's fault injection still fails sends on
it, and a filter on a wrapper sends the link back through python-can."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest

from controller.service.logging_bus import LoggingBus
from controller.service.records import CanTrafficLog
from firmware_iface.can_link import CanFault, CanLink, SendResult
from firmware_iface.pair_bus import SocketPairBus
from firmware_iface.thruster_protocol import CMD_A_ID, CMD_B_ID
from hil_sim.simulator import FaultyBus

TIMEOUT = 2.0
OUT = [(0x101, bytes(range(8))), (0x102, b""), (0x103, b"\x01\x02\x03")]
IN = [
    can.Message(arbitration_id=0x181, data=bytes(range(10, 18)), is_extended_id=False),
    can.Message(arbitration_id=0x182, data=b"", is_extended_id=False),
    can.Message(arbitration_id=0x183, is_remote_frame=True, dlc=5, is_extended_id=False),
    can.Message(arbitration_id=0x12345, data=b"\xaa\xbb", is_extended_id=True),
    can.Message(arbitration_id=0x184, data=bytes(20), is_fd=True, bitrate_switch=True,
                is_extended_id=False),
    can.Message(arbitration_id=0x20000080, data=bytes(8), is_error_frame=True,
                is_extended_id=True),
]  # fmt: skip


def _lines_without_time(path: Path) -> list[str]:
    """The log's lines, each without its ``(timestamp)`` field (a received frame carries the
    sender's clock)."""
    return [line.split(" ", 1)[1] for line in path.read_text().splitlines()]


def _log_through(a: SocketPairBus, b: SocketPairBus, path: Path, raw: bool,
                 keep: list[LoggingBus], pair: bool = False) -> list[float]:  # fmt: skip
    """Send OUT from ``a`` and IN from ``b`` through a LoggingBus on ``a``; the received
    frames' timestamps. (The wrapper goes to ``keep``: a bus collected shuts its inner
    bus down.)"""
    stamps: list[float] = []
    with CanTrafficLog(path) as log:
        bus = LoggingBus(a, log, lambda: 1000.0)
        keep.append(bus)
        assert bus.raw_frames
        out = OUT
        if pair:  # the first two in one call (the command frames' path)
            (ia, da), (ib, db) = OUT[:2]
            assert bus.send_classic_pair(ia, da, ib, db) == (None, None)
            out = OUT[2:]
        for arb, data in out:
            if raw:
                bus.send_classic(arb, data)
            else:
                bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        for msg in IN:
            b.send(msg)
        t0 = time.monotonic()
        while len(stamps) < len(IN):
            assert time.monotonic() - t0 < TIMEOUT
            if raw:
                frame = bus.recv_raw()
                if frame is not None:
                    stamps.append(frame[0])
            else:
                got = bus.recv(0.05)
                if got is not None:
                    stamps.append(got.timestamp)
        for _ in OUT:  # (what a sent, b drains)
            assert b.recv(TIMEOUT) is not None
    return stamps


def test_the_log_writes_the_same_lines_from_either_path(tmp_path: Path) -> None:
    a, b = SocketPairBus.pair()
    keep: list[LoggingBus] = []
    try:
        t0 = time.time()
        _log_through(a, b, tmp_path / "message.log", raw=False, keep=keep)
        stamps = _log_through(a, b, tmp_path / "raw.log", raw=True, keep=keep)
        _log_through(a, b, tmp_path / "pair.log", raw=True, keep=keep, pair=True)
        t1 = time.time()
    finally:
        a.shutdown()
        b.shutdown()
    via_message = _lines_without_time(tmp_path / "message.log")
    via_raw = _lines_without_time(tmp_path / "raw.log")
    assert len(via_message) == len(OUT) + len(IN)
    assert via_raw == via_message
    assert _lines_without_time(tmp_path / "pair.log") == via_message
    # the times: the clock's for a frame sent, the frame's own for one received
    logged = [float(line[1:].split(")")[0]) for line in (tmp_path / "raw.log").read_text()
              .splitlines()]  # fmt: skip
    assert logged[: len(OUT)] == [1000.0] * len(OUT)
    assert all(t0 <= t <= t1 for t in stamps)


def test_own_frames_keep_the_message_path() -> None:
    """A pair that hands its own frames back: they would be logged as received (a raw frame
    has no is_rx), so the log takes python-can's path."""
    a, b = SocketPairBus.pair(receive_own_messages=True)
    try:
        assert a.raw_frames
        assert not LoggingBus(a, _NoSink(), time.time).raw_frames
    finally:
        a.shutdown()
        b.shutdown()


class _NoSink:
    def log(self, msg: can.Message) -> bool:
        return True

    def log_frame(self, timestamp: float, arbitration_id: int, flags: int, dlc: int,
                  data: bytes, channel: int | None, is_rx: bool) -> bool:  # fmt: skip
        return True


@pytest.mark.parametrize("logged", [False, True], ids=["pair", "logged pair"])
def test_injected_send_errors_hold_on_the_raw_path(logged: bool) -> None:
    a, b = SocketPairBus.pair()
    failing = threading.Event()
    inner: can.BusABC = LoggingBus(a, _NoSink(), time.time) if logged else a
    bus = FaultyBus(inner, failing.is_set)
    link = CanLink(bus=bus)
    try:
        assert bus.raw_frames and link._pair is bus
        assert link.send_command(np.full(8, 5.0), True) is SendResult.OK
        ids = [b.recv(TIMEOUT), b.recv(TIMEOUT)]
        assert [m.arbitration_id for m in ids if m is not None] == [CMD_A_ID, CMD_B_ID]
        failing.set()
        assert link.send_command(np.full(8, 5.0), True) is SendResult.ERROR
        assert link.fault is CanFault.SEND_ERROR and bus.injected == 2
        assert b.recv(0.05) is None  # nothing reached the bus
        failing.clear()
        # a filter on the wrapper: python-can's path, which applies it, and still fails
        bus.set_filters([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
        assert not bus.raw_frames
        failing.set()
        assert link.send_command(np.zeros(8), False) is SendResult.ERROR
        assert bus.injected == 4
        failing.clear()
        assert link.send_command(np.zeros(8), False) is SendResult.OK
        assert b.recv(TIMEOUT) is not None
        for arb in (0x181, 0x182):
            b.send(can.Message(arbitration_id=arb, data=bytes(8), is_extended_id=False))
        time.sleep(0.05)
        link.poll(0.0)
        link.poll(0.0)
        assert link.stats.rx_frames == 1  # 0x182 filtered out
    finally:
        link.shutdown()
        b.shutdown()
