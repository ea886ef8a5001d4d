"""MAVLink 2 signing and the command whitelist: only the configured GCS, only signed with our
key, never twice the same packet; every refusal is counted and the vehicle does not move."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controller.config.gcs import load_signing_key, passphrase_to_key
from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM


def arm_msg(mav: object) -> object:
    return mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)  # type: ignore[attr-defined]


def no_ack_and_disarmed(rig: Rig, since: float, seconds: float = 0.6) -> None:
    rig.run(seconds)
    assert not [a for a in rig.gcs.messages("COMMAND_ACK", since) if a.command == ARM]
    assert not rig.svc.modes.armed
    speeds, armed = rig.h.last_speeds()
    assert not armed and (speeds == 0.0).all()


def counted(rig: Rig, pred: Callable[[Any], bool], what: str) -> None:
    """Wait (at most 3 s) until the bridge's counters satisfy ``pred``: they are updated on
    the bridge's own schedule, which a loaded machine stretches."""
    rig.until(lambda: pred(rig.bridge.counters), 3.0, what)


def test_signed_gcs_commands_and_our_messages_are_signed(signed_rig: Rig) -> None:
    rig = signed_rig
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED  # the GCS signs with the same key
    # the GCS accepts only signed packets, so everything it got was signed with our key
    sg = rig.gcs.mav.signing
    assert sg.goodsig_count > 10 and sg.badsig_count == 0 and sg.unsigned_count == 0
    assert all(m.get_signed() for _, m in rig.gcs.received)
    assert rig.bridge.counters.rejected == 0


def test_unsigned_commands_are_refused_and_counted(signed_rig: Rig) -> None:
    rig = signed_rig
    inj = rig.injector()  # same system id as the GCS, no key
    since = time.monotonic()
    for _ in range(3):
        inj.send(arm_msg(inj.mav))
    no_ack_and_disarmed(rig, since)
    counted(rig, lambda c: c.rejected_unsigned >= 3, "3 unsigned refused")
    assert rig.bridge.counters.rejected_unsigned >= 3
    inj.close()


def test_wrong_key_commands_are_refused_and_counted(signed_rig: Rig) -> None:
    rig = signed_rig
    inj = rig.injector(key=passphrase_to_key("not-the-key"))
    since = time.monotonic()
    for _ in range(3):
        inj.send(arm_msg(inj.mav))
    no_ack_and_disarmed(rig, since)
    counted(rig, lambda c: c.rejected_wrong_key >= 3, "3 wrong-key refused")
    assert rig.bridge.counters.rejected_wrong_key >= 3
    rig.wait_text("wrong-key", since)
    inj.close()


def test_a_replayed_signed_packet_is_refused(signed_rig: Rig, key_file: Path) -> None:
    rig = signed_rig
    key = load_signing_key(key_file)
    inj = rig.injector(key=key, compid=191, link_id=7)
    captured = inj.send(arm_msg(inj.mav))  # a genuine signed ARM...
    rig.until(lambda: rig.svc.modes.armed, 5.0, "armed by the signed packet")
    assert rig.command(ARM, 0).result == M.MAV_RESULT_ACCEPTED
    since = time.monotonic()
    inj.send(captured)  # ...recorded and sent again
    no_ack_and_disarmed(rig, since)
    counted(rig, lambda c: c.rejected_replay >= 1, "the replay refused")
    assert rig.bridge.counters.rejected_replay == 1
    inj.close()


def test_a_forged_packet_cannot_lock_the_gcs_out(signed_rig: Rig) -> None:
    """pymavlink stores a stream's timestamp before checking the signature; the bridge
    checks the signature first, so a forged far-future timestamp on the GCS's own stream
    does not make the GCS's next packets look like replays."""
    rig = signed_rig
    gcs_link = rig.gcs.mav.signing.link_id
    inj = rig.injector(key=passphrase_to_key("attacker"), compid=190, link_id=gcs_link)
    inj.mav.signing.timestamp = rig.gcs.mav.signing.timestamp + 10**9  # hours ahead
    inj.send(arm_msg(inj.mav))
    counted(rig, lambda c: c.rejected_wrong_key >= 1, "the forgery refused")
    rig.run(0.2)
    assert rig.bridge.counters.rejected_wrong_key == 1
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED


def test_commands_from_another_system_are_ignored(rig: Rig) -> None:
    inj = rig.injector(sysid=200)
    since = time.monotonic()
    inj.send(arm_msg(inj.mav))
    inj.send(inj.mav.param_set_encode(1, 1, b"RAFSMC_K_Z", 150.0, M.MAV_PARAM_TYPE_REAL32))
    inj.send(inj.mav.manual_control_encode(1, 1000, 0, 500, 0, 0))
    no_ack_and_disarmed(rig, since)
    counted(rig, lambda c: c.ignored_foreign >= 3, "3 foreign ignored")
    assert rig.bridge.counters.ignored_foreign == 3
    assert rig.svc.pipeline.law.k[2] == rig.svc.cfg.controller.rafsmc.k[2]
    inj.close()


def test_commands_for_another_vehicle_are_ignored(rig: Rig) -> None:
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.command_long_encode(2, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
    no_ack_and_disarmed(rig, since)
    counted(rig, lambda c: c.ignored_not_for_us >= 1, "not for us ignored")
    assert rig.bridge.counters.ignored_not_for_us == 1


def test_telemetry_only_without_a_key_when_unsigned_is_not_allowed(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig(allow_unsigned_when_no_key=False)
    since = time.monotonic()
    rig.gcs.send(arm_msg(rig.gcs.mav))
    no_ack_and_disarmed(rig, since)
    counted(rig, lambda c: c.rejected_unsigned >= 1, "unsigned refused")
    assert rig.bridge.counters.rejected_unsigned == 1
    assert rig.gcs.messages("ATTITUDE", since)  # telemetry still flows


def test_setup_signing_from_the_link_is_ignored(signed_rig: Rig) -> None:
    rig = signed_rig
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.setup_signing_encode(1, 1, [0] * 32, 0))
    rig.wait_text("SETUP_SIGNING ignored", since)
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED  # still the same key
