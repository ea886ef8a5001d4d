"""Regression tests for the findings of the reliability campaign (docs/reliability.md,
"Findings"): each failed before its fix."""

from __future__ import annotations

from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import VehicleMode
from hil_sim.harness import Harness
from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M


def test_f2_a_truncated_datagram_does_not_swallow_the_next_command(rig: Rig) -> None:
    inj = rig.injector()
    arm = inj.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    inj.send(inj.pack(arm)[:6])  # a datagram cut short (a lossy radio, or anyone)
    rig.run(0.1)
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0).result == (
        M.MAV_RESULT_ACCEPTED
    )
    inj.close()


def test_f4_a_driver_fault_that_clears_is_recovered_while_armed() -> None:
    from firmware_iface.thruster_protocol import DriverFault

    h = Harness()
    try:
        h.truth.depth_m = 2.0
        h.settle(1.0)
        h.arm("depth_hold")
        h.truth.depth_m = 1.8
        h.settle(0.3)
        h.drivers.faults.hardware[7] = DriverFault.OVERTEMPERATURE
        h.settle(0.2)
        assert h.service.failsafes.is_active(Failsafe.DRIVER)
        del h.drivers.faults.hardware[7]  # it cooled down
        h.drivers.gates[7].clear_fault(DriverFault.OVERTEMPERATURE)
        h.settle(2.0)
        # docs/service.md: the driver failsafe clears when the "status / fault [is] gone"
        assert not h.service.failsafes.is_active(Failsafe.DRIVER)
        assert abs(h.last_speeds()[0][6]) > 0  # T7 back in the allocation
    finally:
        h.close()


def test_f5_arming_track_at_the_surface_with_a_slightly_negative_depth() -> None:
    h = Harness()
    try:
        h.truth.depth_m = -0.002  # 2 mm above the captured surface: pressure noise at 0 m
        h.settle(1.0)
        fut = h.service.request_arm(VehicleMode.TRACK)
        h.step()
        assert fut.result(timeout=1.0).accepted  # raised SetpointOutOfBoundsError instead
    finally:
        h.close()
