"""The ground-station heartbeat failsafe: raised within its deadline after the GCS falls
silent (once one was seen), its action taken, cleared when heartbeats return."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

from controller.config import FailsafeAction
from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import VehicleMode
from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import GcsClient, M

TIMEOUT_S = 0.5
GCS = Failsafe.GCS_LINK


def active(rig: Rig) -> bool:
    return GCS in rig.svc.failsafes.active


def lose_gcs(rig: Rig) -> float:
    """Stop the GCS heartbeat; returns how long after the last one the failsafe rose."""
    rig.gcs.heartbeat = False
    rig.until(lambda: active(rig), TIMEOUT_S + 5.0, "gcs_link failsafe")
    # read after the wait: a heartbeat the GCS's thread was already sending still counts
    return time.monotonic() - rig.gcs.last_heartbeat_sent


@pytest.mark.parametrize(
    ("action", "mode_after"),
    [
        (FailsafeAction.HOLD, VehicleMode.DEPTH_HOLD),
        (FailsafeAction.SURFACE, VehicleMode.SURFACE),  # as ArduSub's
        (FailsafeAction.DISARM, VehicleMode.DISARMED),
        (FailsafeAction.WARN, VehicleMode.MANUAL),
        (FailsafeAction.NEUTRAL, VehicleMode.MANUAL),
    ],
)
def test_gcs_loss_raises_the_failsafe_in_time_and_acts(
    make_rig: Callable[..., Rig], action: FailsafeAction, mode_after: VehicleMode
) -> None:
    rig = make_rig(gcs_timeout_s=TIMEOUT_S, gcs_action=action)
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    since = time.monotonic()
    late = lose_gcs(rig)
    # timeout + the GCS's heartbeat period slack is not in it: measured from the last one
    # sent; + the bridge's 10 ms poll + a cycle + the pacer's scheduling on a loaded machine
    # (a burst of cycles late: up to 0.5 s of slack, the timeout itself is the lower bound)
    assert TIMEOUT_S <= late <= TIMEOUT_S + 0.5, late
    rig.run(0.1)
    assert rig.svc.modes.mode is mode_after
    assert rig.bridge.counters.gcs_losses == 1
    if action is FailsafeAction.SURFACE:
        # the minimum-jerk move takes ~1 s of the service's time to go 1 cm: waited for (at
        # most 10 s of wall time: the pacer drops simulated cycles on a loaded machine)
        rig.until(lambda: rig.svc.eta_d[2] < 2.0 - 0.01, 10.0, "heading up")
        assert rig.svc.reference.target[2] == 0.0
    # sent while lost: the GCS still listens in this test
    rig.wait_text("FAILSAFE gcs_link", since, timeout=5.0)
    # heartbeats return: the failsafe clears after the service's hold-off (counted on the
    # service's clock, which runs slower than wall time on a loaded machine)
    since = time.monotonic()
    t_sim = rig.h.clock.t
    rig.gcs.heartbeat = True
    rig.until(lambda: not active(rig), 10.0, "gcs_link cleared")
    assert rig.h.clock.t - t_sim >= rig.svc.cfg.failsafe.clear_after_s - 1e-6
    rig.wait_text("failsafe gcs_link cleared", since)
    assert rig.svc.modes.mode is mode_after  # the mode is not restored (as ArduSub)


def test_an_active_gcs_failsafe_refuses_arming_until_cleared(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig(gcs_timeout_s=TIMEOUT_S)
    lose_gcs(rig)
    assert not rig.svc.modes.armed
    rig.gcs.heartbeat = True
    since = time.monotonic()
    # the first ARM may come before the hold-off ends: refused, the reason says why
    ack = rig.arm()
    if ack.result != M.MAV_RESULT_ACCEPTED:
        assert "gcs_link" in rig.wait_text("arming refused", since)
        rig.until(lambda: not active(rig), 3.0, "gcs_link cleared")
        assert rig.arm().result == M.MAV_RESULT_ACCEPTED


def test_no_failsafe_before_a_gcs_was_ever_seen(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(gcs_timeout_s=TIMEOUT_S)
    other = GcsClient(heartbeat_hz=2.0)
    other.heartbeat = False  # a GCS that never sends a heartbeat
    rig.bridge.close()
    from controller.gcs.bridge import MavlinkBridge

    cfg = rig.cfg.__class__(**{**rig.cfg.__dict__, "address": other.address})
    bridge = MavlinkBridge(rig.svc, cfg)
    bridge.start()
    try:
        rig.run(TIMEOUT_S * 3)
        assert other.messages("HEARTBEAT")  # telemetry flows
        assert not active(rig) and bridge.counters.gcs_losses == 0
    finally:
        bridge.close()
        other.close()


def test_a_closed_bridge_leaves_no_failsafe_behind(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(gcs_timeout_s=TIMEOUT_S)
    lose_gcs(rig)
    rig.bridge.close()
    rig.until(lambda: not active(rig), 3.0, "gcs_link cleared after close")
    rig.run(0.1)
    assert not rig.bridge.hooked
