"""CanLink on python-can's ``virtual`` interface: round trips, failing sends, unknown ids.

Every test gets its own channel name (``virtual_channel`` fixture, which also fails the test
if a bus is left open).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import can
import numpy as np
import pytest

from firmware_iface import thruster_protocol as tp
from firmware_iface.can_link import CanFault, CanLink, SendResult
from firmware_iface.driver_gate import DriverCommandGate
from firmware_iface.errors import CommandRangeError, LinkClosedError, LinkError
from firmware_iface.thruster_protocol import (
    DriverFault,
    DriverState,
    DriverStatus,
    ThrusterCommand,
    TopsideHeartbeat,
    TopsideState,
)

_DB = tp.load_database()


@pytest.fixture
def pair(virtual_channel: str) -> Iterator[tuple[CanLink, can.BusABC]]:
    """(topside link, a raw bus standing for the drivers) on one virtual channel."""
    link = CanLink("virtual", virtual_channel, 500_000, db=_DB)
    drivers = can.Bus(interface="virtual", channel=virtual_channel)
    try:
        yield link, drivers
    finally:
        link.shutdown()
        drivers.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append(m)
    return out


def test_command_round_trip_over_virtual_bus(pair: tuple[CanLink, can.BusABC]) -> None:
    link, drivers = pair
    speeds = np.array([10.0, -10.0, 5.5, -5.5, 60.0, -60.0, 0.05, 0.0])
    assert link.send_command(speeds, armed=True) is SendResult.OK
    assert link.fault is CanFault.NONE
    msgs = drain(drivers)
    assert [m.arbitration_id for m in msgs] == [0x100, 0x101]
    assert all(m.dlc == 8 and not m.is_extended_id for m in msgs)
    dec = tp.ThrusterBusDecoder(_DB)
    cmds = [dec.decode(m.arbitration_id, bytes(m.data)) for m in msgs]
    got = [s for c in cmds if isinstance(c, ThrusterCommand) for s in c.speeds_rps]
    assert got == pytest.approx(speeds.tolist(), abs=0.025)
    assert all(isinstance(c, ThrusterCommand) and c.checksum_ok and c.armed for c in cmds)
    assert link.stats.tx_frames == 2


def test_status_round_trip_over_virtual_bus(pair: tuple[CanLink, can.BusABC]) -> None:
    link, drivers = pair
    enc = tp.DriverStatusEncoder(_DB)
    for n in range(1, 9):
        f = enc.encode(DriverStatus(n, 1.5 * n, 0.5 * n, 24.0, 20.0 + n, DriverFault.NONE,
                                    DriverState.ARMED, n))
        drivers.send(can.Message(arbitration_id=f.arbitration_id, data=f.data,
                                 is_extended_id=False), timeout=0.1)
    got = link.poll_statuses(now_s=42.0)
    assert [s.node for _, s in got] == list(range(1, 9))
    assert all(t == 42.0 for t, _ in got)
    assert [s.speed_rps for _, s in got] == pytest.approx([1.5 * n for n in range(1, 9)])
    assert [s.temperature_C for _, s in got] == pytest.approx([20.0 + n for n in range(1, 9)])
    assert link.decoder.stats.statuses == 8


def test_unknown_ids_and_error_frames_counted(pair: tuple[CanLink, can.BusABC]) -> None:
    link, drivers = pair
    drivers.send(can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False), 0.1)
    drivers.send(can.Message(arbitration_id=0x18FF0001, data=bytes(8), is_extended_id=True),
                 0.1)
    drivers.send(can.Message(is_error_frame=True), 0.1)
    hb = tp.TopsideHeartbeatEncoder(_DB).encode(TopsideState.STANDBY)
    drivers.send(can.Message(arbitration_id=hb.arbitration_id, data=hb.data,
                             is_extended_id=False), 0.1)
    got = link.poll(1.0)
    assert len(got) == 1 and isinstance(got[0].message, TopsideHeartbeat)
    assert link.decoder.stats.unknown_id == 2
    assert link.stats.undecoded == 2
    assert link.stats.error_frames == 1
    assert link.stats.rx_frames == 4


def test_poll_is_bounded_and_non_blocking(virtual_channel: str) -> None:
    with CanLink("virtual", virtual_channel, db=_DB, max_rx_per_poll=10) as link:
        drivers = can.Bus(interface="virtual", channel=virtual_channel)
        try:
            f = tp.DriverStatusEncoder(_DB).encode(
                DriverStatus(1, 0.0, 0.0, 24.0, 20.0, DriverFault.NONE, DriverState.DISARMED, 0))
            for _ in range(25):
                drivers.send(can.Message(arbitration_id=f.arbitration_id, data=f.data,
                                         is_extended_id=False), timeout=0.1)
            sizes = [len(link.poll(float(k))) for k in range(4)]
        finally:
            drivers.shutdown()
    assert sizes == [10, 10, 5, 0]


class _FailingBus(can.BusABC):
    """A bus whose send raises the given exception (like a full tx queue or bus-off)."""

    def __init__(self, exc: Exception | None, **kwargs: Any) -> None:
        self.exc = exc
        self.sent = 0
        self.shutdowns = 0
        super().__init__(channel="failing", **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        assert timeout is not None and timeout > 0, "sends must carry a timeout"
        if self.exc is not None:
            raise self.exc
        self.sent += 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False

    def shutdown(self) -> None:
        self.shutdowns += 1
        super().shutdown()


@pytest.mark.parametrize(
    ("exc", "result", "fault"),
    [
        (can.CanTimeoutError("tx timeout"), SendResult.TIMEOUT, CanFault.SEND_TIMEOUT),
        (can.CanOperationError("bus off"), SendResult.ERROR, CanFault.SEND_ERROR),
        (OSError(105, "No buffer space available"), SendResult.ERROR, CanFault.SEND_ERROR),
    ],
)
def test_send_failure_is_a_fault_not_a_crash(exc: Exception, result: SendResult,
                                             fault: CanFault) -> None:
    bus = _FailingBus(exc)
    with CanLink(bus=bus, db=_DB) as link:
        for k in range(3):
            assert link.send_command(np.zeros(8), armed=True) is result
            assert link.fault is fault
            assert link.consecutive_send_failures == 2 * (k + 1)
        assert link.stats.tx_timeouts + link.stats.tx_errors == 6
        assert link.last_error
        bus.exc = None  # the bus recovers
        assert link.send_command(np.zeros(8), armed=True) is SendResult.OK
        assert link.fault is CanFault.NONE
        assert link.consecutive_send_failures == 0
    assert bus.shutdowns == 1


def test_full_virtual_rx_queue_times_out_instead_of_blocking(virtual_channel: str) -> None:
    """The python-can trap: a slow receiver with a bounded queue. Must not hang."""
    slow = can.Bus(interface="virtual", channel=virtual_channel, rx_queue_size=2)
    try:
        with CanLink("virtual", virtual_channel, db=_DB, send_timeout_s=0.001) as link:
            results = [link.send_command(np.zeros(8), armed=True) for _ in range(3)]
            assert results[0] is SendResult.OK
            assert SendResult.ERROR in results  # virtual raises CanOperationError when full
            assert link.fault is CanFault.SEND_ERROR
    finally:
        slow.shutdown()


def test_receive_failure_is_reported(virtual_channel: str) -> None:
    class _BadRx(_FailingBus):
        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            raise can.CanOperationError("controller error")

    bus = _BadRx(None)
    with CanLink(bus=bus, db=_DB) as link:
        assert link.poll(0.0) == []
        assert link.fault is CanFault.RECEIVE_ERROR
        assert link.stats.rx_errors == 1


def test_nan_command_is_refused_before_the_bus(pair: tuple[CanLink, can.BusABC]) -> None:
    link, drivers = pair
    with pytest.raises(CommandRangeError):
        link.send_command(np.array([0, 0, 0, math.nan, 0, 0, 0, 0]), armed=True)
    assert drain(drivers) == []
    assert link.stats.tx_frames == 0


def test_the_loops_masked_send_is_send_command(pair: tuple[CanLink, can.BusABC]) -> None:
    """send_masked (the loop's path) puts send_command's frames on the bus for the speeds
    × ARM, and refuses a bad payload or a closed link before anything is sent."""
    link, drivers = pair
    speeds = np.array([10.0, -10.0, 5.5, -5.5, 60.0, -60.0, 0.05, 0.0])
    arm_cmd = np.array([True, False, True, True, False, True, True, True])
    sent, arms = np.zeros(8), np.zeros(8, dtype=bool)
    assert link.send_masked(speeds, arm_cmd, True, sent, arms) is SendResult.OK
    masked = [bytes(m.data) for m in drain(drivers)]
    link.encoder.counter = 0
    assert link.send_command(speeds * arm_cmd, arm_cmd) is SendResult.OK
    assert masked == [bytes(m.data) for m in drain(drivers)]
    assert arms.tolist() == arm_cmd.tolist() and sent.tolist() == (speeds * arm_cmd).tolist()
    with pytest.raises(ValueError, match="8 bytes"):
        link.send_payloads(bytes(8), bytes(3))
    assert drain(drivers) == []
    link.shutdown()
    counter = link.encoder.counter
    with pytest.raises(LinkClosedError):
        link.send_masked(speeds, arm_cmd, True, sent, arms)
    assert link.encoder.counter == counter


def test_heartbeat_and_driver_side_decoding(pair: tuple[CanLink, can.BusABC],
                                            virtual_channel: str) -> None:
    """The simulator side can use a CanLink too: it receives commands and heartbeats."""
    link, _ = pair
    with CanLink("virtual", virtual_channel, db=_DB) as sim:
        link.send_heartbeat(TopsideState.ACTIVE)
        link.send_command(np.full(8, 3.0), armed=False)
        got = [m.message for m in sim.poll(0.0)]
    assert isinstance(got[0], TopsideHeartbeat) and got[0].state is TopsideState.ACTIVE
    assert [type(m) for m in got[1:]] == [ThrusterCommand, ThrusterCommand]
    gate = DriverCommandGate(5)
    assert all(isinstance(m, ThrusterCommand) for m in got[1:])
    verdict = gate.on_command(got[2], 0.0)  # type: ignore[arg-type]
    assert verdict is tp.CommandVerdict.SYNC


def test_shutdown_idempotent_and_use_after_shutdown(virtual_channel: str) -> None:
    link = CanLink("virtual", virtual_channel, db=_DB)
    link.shutdown()
    link.shutdown()
    with pytest.raises(LinkClosedError):
        link.send_command(np.zeros(8), armed=False)
    with pytest.raises(LinkClosedError):
        link.poll(0.0)


def test_open_failure_is_loud() -> None:
    with pytest.raises(LinkError):
        CanLink("no-such-interface", "x", db=_DB)
    with pytest.raises(ValueError):
        CanLink(db=_DB)
    bus = _FailingBus(None)
    try:
        with pytest.raises(ValueError):
            CanLink(bus=bus, db=_DB, send_timeout_s=0)
    finally:
        bus.shutdown()
