"""The service against drivers written from docs/protocol.md alone (tests/reliability/
doc_drivers.py, not hil_sim): the arming race and the driver reboot rows of the fault
matrix, with the same deadlines."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import VehicleMode
from hil_sim.harness import Harness
from tests.reliability.doc_drivers import ARMED, BOOT, DocDrivers
from tests.reliability.test_fault_matrix import (
    CYCLE,
    active,
    assert_bus_clean,
    figure,
    texts,
    until,
)


@pytest.fixture
def h() -> Iterator[Harness]:
    harness = Harness()
    harness.doc = DocDrivers(harness.driver_bus)  # type: ignore[attr-defined]
    harness.drivers = harness.doc  # type: ignore[assignment, attr-defined]  # steps these instead
    yield harness
    assert_bus_clean(harness)
    harness.close()


def _doc(h: Harness) -> DocDrivers:
    return h.doc  # type: ignore[attr-defined, no-any-return]


def test_arm_request_in_the_first_cycles_against_the_document(h: Harness) -> None:
    h.truth.depth_m = 2.0
    fut = h.service.request_arm(VehicleMode.MANUAL)
    h.step()
    assert fut.result(timeout=1.0).accepted
    assert _doc(h).states() == [BOOT] * 8
    took = until(h, lambda: _doc(h).states() == [ARMED] * 8, 1.0)
    assert took <= 1.0
    figure("document drivers, arm in the first cycles: every driver ARMED", took, "after armed")
    until(h, lambda: h.service.drivers.all_armed(), 0.05 + 2 * CYCLE)
    assert not h.service.failsafes.counts[Failsafe.DRIVER]
    h.service.set_pilot((0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
    h.step(20)
    assert all(n.speed > 1.0 for n in _doc(h).nodes[4:])  # and they turn


def test_driver_reboot_while_armed_against_the_document(h: Harness) -> None:
    h.truth.depth_m = 2.0
    h.settle(1.0)
    h.arm("depth_hold")
    h.truth.depth_m = 1.8
    h.settle(0.5)
    doc = _doc(h)
    assert doc.states() == [ARMED] * 8
    doc.power(6, False, h.clock.t)
    took = until(h, lambda: active(h, Failsafe.DRIVER), 1.0)
    assert took <= 0.25 + 0.05 + CYCLE
    assert any("FAILSAFE driver: T6 silent" in t for t in texts(h))
    h.step()
    speeds, _ = h.last_speeds()
    assert speeds[5] == 0.0 and (np.abs(speeds[[4, 6, 7]]) > 0).all()  # reallocated
    h.settle(0.3 - took)
    doc.power(6, True, h.clock.t)  # back, in BOOT
    others = [i for i in range(8) if i != 5]

    def back() -> bool:
        assert all(doc.states()[i] == ARMED for i in others)  # the others never stop
        return doc.states()[5] == ARMED and bool(h.last_arm()[5]) and h.last_speeds()[0][5] != 0
    took = until(h, back, 1.0)
    assert took <= 1.0, took
    figure("document drivers, reboot: T6 ARMED and commanded again", took,
           "after its power returned")  # fmt: skip
    assert any("T6 BOOT while armed (reset)" in t for t in texts(h))
    until(h, lambda: not active(h, Failsafe.DRIVER), 1.0)


def test_the_document_drivers_read_the_documents_example_and_are_strict() -> None:
    """The page's worked example decodes as the page says; one disarmed frame after power-up
    is only the sync (the issue's arming race); STANDBY stops an armed driver."""
    from tests.reliability.doc_drivers import DISARMED, WATCHDOG, Node, checksum

    frame = bytes.fromhex("14c0fe2880fd0ff2")  # §2.4: T1..T4 = 1, -1, 2, -2 rev/s, armed
    assert checksum(0x100, frame) == 0xF2
    hb_active = bytes.fromhex("0202000000000054")  # §2.4: ACTIVE, version 2, counter 0
    hb_standby = bytearray(hb_active)
    hb_standby[0] = 1
    hb_standby[7] = checksum(0x010, bytes(hb_standby))

    def cmd(counter: int, arm: bool) -> bytes:
        d = bytearray(frame)
        d[6] = (counter << 4) | (0x0F if arm else 0)
        if not arm:
            d[:6] = bytes(6)
        d[7] = checksum(0x100, bytes(d))
        return bytes(d)

    n = Node(1)
    n.reset(0.0)
    n.tick(0.2)
    n.heartbeat(hb_active, 0.2)
    n.command(0x100, cmd(0, False), 0.21)  # the sync
    n.command(0x100, cmd(1, True), 0.22)
    assert n.state == DISARMED  # one disarmed frame was not enough
    n.command(0x100, cmd(2, False), 0.23)
    n.command(0x100, cmd(3, True), 0.24)
    assert n.state == ARMED and n.setpoint == pytest.approx(1.0)
    n.heartbeat(bytes(hb_standby), 0.25)
    assert n.state == WATCHDOG
