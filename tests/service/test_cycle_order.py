"""The cycle's order: the drivers' frames are read after the commands are out (a status burst
never delays a command), and the next cycle acts on them (a driver's fault is one cycle
later, not lost)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import VehicleMode
from firmware_iface.thruster_protocol import DriverFault
from hil_sim.harness import Harness


@pytest.fixture
def h() -> Iterator[Harness]:
    """Service and emulated drivers on a socket pair, armed in TRACK."""
    harness = Harness(sniff=False, bus="socketpair")
    try:
        harness.settle(1.0)
        harness.arm("track")
        yield harness
    finally:
        harness.close()


def test_commands_go_out_before_the_statuses_are_read(h: Harness) -> None:
    svc = h.service
    calls: list[str] = []
    can = svc.can
    send, poll = can.send_masked, can.poll

    def sending(*a: Any) -> Any:
        calls.append("send")
        return send(*a)

    def polling(*a: Any) -> Any:
        out = poll(*a)
        calls.append(f"poll:{len(out)}")
        return out

    can.send_masked = sending  # type: ignore[method-assign]
    can.poll = polling  # type: ignore[method-assign]
    statuses = 0
    for _ in range(40):  # 0.2 s: four status bursts of the eight drivers
        calls.clear()
        h.step()
        assert calls[0] == "send" and calls[1].startswith("poll:"), calls
        statuses += int(calls[1].split(":")[1])
    assert statuses >= 3 * 8
    assert svc.modes.armed


def test_a_driver_fault_is_acted_on_in_the_next_cycle(h: Harness) -> None:
    svc = h.service
    cycle = [0]
    faulted_at: list[int] = []
    on_status = svc.drivers.on_status

    def seen(t: float, st: Any) -> None:
        if st.faults and not faulted_at:
            faulted_at.append(cycle[0])
        on_status(t, st)

    svc.drivers.on_status = seen  # type: ignore[method-assign]
    h.drivers.faults.hardware[7] = DriverFault.OVERTEMPERATURE
    for k in range(40):  # the fault's first status is ≤ 50 ms (10 cycles) away
        cycle[0] = k
        h.step()
        if Failsafe.DRIVER in svc.failsafes.active:
            break
    else:
        raise AssertionError("the driver's fault was never acted on")
    # read at the end of cycle faulted_at, acted on at the start of the next one
    assert faulted_at and k == faulted_at[0] + 1, (faulted_at, k)


def test_a_dof_lost_and_found_again_returns_to_closed_loop(h: Harness) -> None:
    """The neutral-DOF mask (redone only when the validity changes) follows the validity
    both ways: the compass lost takes yaw out of closed loop, its return puts it back."""
    svc = h.service
    h.step(20)
    assert svc.pipeline.closed.all()
    h.truth.send["heading"] = False
    h.step(200)  # 1 s: the heading goes stale
    assert not svc.estimator.output.valid[5]
    assert svc._neutral_dof.tolist() == [False] * 5 + [True]
    assert not svc.pipeline.closed[5] and svc.pipeline.closed[:5].all()
    h.truth.send["heading"] = True
    h.step(200)
    assert svc.modes.mode is VehicleMode.TRACK
    assert not svc._neutral_dof.any()
    assert svc.pipeline.closed.all()
