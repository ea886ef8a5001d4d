"""Nothing a ground station (or anything on its network) sends can hurt the vehicle:
NaN and out-of-range commands, floods, junk from thousands of source ports, a signed
stream stamped in the future. Each is refused and counted, the loop runs on, the real
ground station keeps its telemetry and its commands."""

from __future__ import annotations

import contextlib
import math
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from controller.config.gcs import MavlinkConfig, load_signing_key
from controller.gcs.bridge import MavlinkBridge
from controller.supervision.modes import VehicleMode
from hil_sim.harness import Harness
from tests.mavlink.conftest import TEST_RATES, Rig
from tests.mavlink.gcs import GcsClient, Injector, M, Pacer

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM


def bad_commands(mav: Any) -> list[Any]:
    nan, inf = math.nan, math.inf
    return [
        mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, nan, 2, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, inf, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, -3, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, nan, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 1e12, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, ARM, 0, nan, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, ARM, 0, 1, nan, 0, 0, 0, 0, 0),
        mav.command_int_encode(1, 1, 0, M.MAV_CMD_DO_SET_MODE, 0, 0, 1, nan, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -inf, 0, 0, 0,
                                0, 0),
    ]  # fmt: skip


def test_nan_and_out_of_range_commands_are_denied_counted_and_harmless(rig: Rig) -> None:
    """At 15/s for 2 s (the issue's case): each answered DENIED, counted; telemetry and
    the loop go on; a genuine DISARM in the middle is acked and runs."""
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    bad = bad_commands(rig.gcs.mav)
    since = time.monotonic()
    cycles0 = rig.h.cycles
    sent = 0
    t_end = time.monotonic() + 2.0
    disarm_sent = 0.0
    while time.monotonic() < t_end:
        rig.gcs.send(bad[sent % len(bad)])
        sent += 1
        if sent == 15:  # after a second of it
            disarm_sent = time.monotonic()
            rig.gcs.send(rig.gcs.mav.command_long_encode(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0))
        rig.run(1.0 / 15)
    rig.until(lambda: [a for a in rig.gcs.messages("COMMAND_ACK", disarm_sent)
                       if a.command == ARM and a.result == M.MAV_RESULT_ACCEPTED], 3.0,
              "the DISARM acked")  # fmt: skip
    assert not rig.svc.modes.armed

    def denied() -> list[Any]:
        return [a for a in rig.gcs.messages("COMMAND_ACK", since)
                if a.result == M.MAV_RESULT_DENIED]  # fmt: skip

    # every refusal answered and counted (waited for: a loaded machine is slower), then
    # a while longer so that one too many would show
    rig.until(lambda: len(denied()) >= sent and rig.bridge.counters.commands_invalid >= sent,
              5.0, "every refusal acked and counted")  # fmt: skip
    rig.run(0.3)
    assert len(denied()) == sent, (len(denied()), sent)
    assert rig.bridge.counters.commands_invalid == sent
    # the loop ran throughout: stepped at 200 Hz for over 2 s of wall time, 400 cycles when
    # the machine keeps up; the pacer drops cycles on a loaded one (CI ran at ~0.7, 0.45 seen)
    assert rig.h.cycles > cycles0 + 150
    assert len(rig.gcs.messages("ATTITUDE", since)) > 0
    assert any("refused" in t and " is nan" in t for t in rig.gcs.texts(since))
    assert rig.svc.modes.mode is VehicleMode.DISARMED


def test_a_nan_target_is_refused(rig: Rig) -> None:
    assert rig.set_mode(4).result == M.MAV_RESULT_ACCEPTED
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    target = rig.svc.reference.target.copy()
    since = time.monotonic()
    mask = sum(getattr(M, f"POSITION_TARGET_TYPEMASK_{a}_IGNORE") for a in (
        "X", "Y", "VX", "VY", "VZ", "AX", "AY", "AZ", "YAW", "YAW_RATE"))  # z only
    rig.gcs.send(rig.gcs.mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, math.nan, 0, 0, 0, 0, 0, 0, 0, 0))
    rig.wait_text("target refused: z is nan", since)
    assert (rig.svc.reference.target == target).all()
    rig.until(lambda: rig.bridge.counters.commands_invalid == 1, 3.0, "the refusal counted")


def test_a_flood_is_bounded_and_the_gcs_still_commands(rig: Rig) -> None:
    """5,000 PARAM_REQUEST_LIST from one source as fast as they go: that source's budget
    is spent and the rest dropped unparsed; one list goes out at a time; the real GCS's
    DISARM is acked."""
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED
    inj = rig.injector()
    pkt = inj.pack(inj.mav.param_request_list_encode(1, 1))
    inj.send(inj.mav.heartbeat_encode(6, 8, 0, 0, 4))  # a valid packet: a peer
    since = time.monotonic()
    for i in range(5000):
        inj.send(pkt)
        if i % 500 == 0:
            rig.run(0.01)
    assert rig.command(ARM, 0, timeout=3.0).result == M.MAV_RESULT_ACCEPTED
    rig.run(1.0)
    c = rig.bridge.counters
    assert c.rx_dropped > 1000, c
    n = len(rig.bridge.gains) + 39
    values = len(rig.gcs.messages("PARAM_VALUE", since))
    elapsed = time.monotonic() - since
    # paced: a list goes out at param_rate_per_s, one at a time (a request while one is
    # going out adds only what it already sent). Not a fixed count: each request the
    # source's budget lets through after a parameter went out sends it again, and on a
    # loaded machine the flood lasts longer (CI saw 296 against the 228 once asserted)
    rate = rig.bridge.cfg.param_rate_per_s
    assert values <= rate * elapsed + n, (values, elapsed)
    assert values < 5000 * n / 100, values  # not a list a request: 285,000
    inj.close()


# ---------------------------------------------------------------------------- udpin


@pytest.fixture
def listening() -> Iterator[Callable[..., tuple[Harness, MavlinkBridge, Pacer]]]:
    made: list[tuple[Harness, MavlinkBridge]] = []

    def make(**kw: Any) -> tuple[Harness, MavlinkBridge, Pacer]:
        h = Harness()
        h.settle(0.5)
        cfg = MavlinkConfig(enabled=True, address="udpin:127.0.0.1:0", separate_process=False,
                            **{**TEST_RATES, **kw})  # fmt: skip
        b = MavlinkBridge(h.service, cfg)
        b.start()
        made.append((h, b))
        return h, b, Pacer(h)

    yield make
    for h, b in made:
        b.close()
        h.close()


def test_junk_from_new_ports_makes_no_destination(
    listening: Callable[..., tuple[Harness, MavlinkBridge, Pacer]],
) -> None:
    _h, b, pacer = listening(peer_timeout_s=0.6)
    addr = b.local_address
    assert addr is not None
    junk = [Injector(addr) for _ in range(200)]  # 200 new source ports
    for inj in junk:
        for _ in range(5):
            inj.send(b"\x01")
    pacer.run(0.5)
    assert b.peer_count == 0  # none became a destination
    got: list[Any] = []
    for inj in junk[:20]:
        inj.sock.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            got.append(inj.sock.recv(300))
    assert got == []  # and none got telemetry
    gcs = GcsClient(address=f"udpout:{addr[0]}:{addr[1]}")  # a real GCS: its heartbeat
    try:
        pacer.until(lambda: gcs.messages("ATTITUDE"), 3.0, "telemetry to the real GCS")
        assert b.peer_count == 1 and b.gcs_connected
        gcs.heartbeat = False  # silent: it expires after peer_timeout_s
        pacer.until(lambda: b.peer_count == 0, 3.0, "the silent peer expired")
    finally:
        gcs.close()
        for inj in junk:
            inj.close()
    assert b.counters.bad_packets + b.counters.rx_dropped >= 1000


# ---------------------------------------------------------------------------- signing


def signing_ts(m: Any) -> int:
    buf = bytes(m.get_msgbuf())
    lo, hi = struct.unpack("<IH", buf[-12:-6])
    return int(lo + (hi << 32))


def test_a_stream_stamped_a_day_ahead_locks_no_one_out(signed_rig: Rig, key_file: Path) -> None:
    rig = signed_rig
    inj = rig.injector(key=load_signing_key(key_file), compid=191, link_id=5)
    inj.mav.signing.timestamp += 86400 * 100_000  # a day ahead, correctly signed
    inj.send(inj.mav.heartbeat_encode(6, 8, 0, 0, 4))
    rig.run(0.3)
    assert rig.bridge.counters.rejected_replay == 0
    assert rig.arm().result == M.MAV_RESULT_ACCEPTED  # the GCS's own stream is unaffected
    assert rig.command(ARM, 0).result == M.MAV_RESULT_ACCEPTED
    # our timestamp follows our clock, not the stream a day ahead
    since = time.monotonic()
    hb = rig.wait_for("HEARTBEAT", since)
    now_ts = int((time.time() - 1420070400) * 1e5)
    assert abs(signing_ts(hb) - now_ts) < 60 * 100_000
    inj.close()


# ---------------------------------------------------------------------------- process


def test_the_bridge_in_its_own_process(tmp_path: Path) -> None:
    """The default: the bridge parses in another process; the service's process has only
    the hooks and the port thread. Commands, counters and shutdown work as in a thread."""
    import os

    def segments() -> set[str]:  # SharedMemory's (semaphores go with their objects)
        return set(os.listdir("/dev/shm"))

    h = Harness()
    h.settle(0.5)
    gcs = GcsClient()
    cfg = MavlinkConfig(enabled=True, address=gcs.address, **TEST_RATES)
    assert cfg.separate_process
    b = MavlinkBridge(h.service, cfg)
    b.start()
    # this bridge's own segments (another test session on the machine may make its own)
    mine = {b._shared.shm.name.lstrip("/"), b._status.shm.name.lstrip("/")}
    assert mine <= segments()
    try:
        pacer = Pacer(h)
        pacer.until(lambda: b.gcs_connected and gcs.messages("ATTITUDE"), 30.0, "connected")
        since = time.monotonic()
        gcs.send(gcs.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
        pacer.until(lambda: [a for a in gcs.messages("COMMAND_ACK", since)
                             if a.command == ARM], 5.0, "ARM acked")  # fmt: skip
        assert h.service.modes.armed
        assert b.alive and b.counters.commands == 1
        gcs.send(gcs.mav.command_long_encode(1, 1, ARM, 0, math.nan, 0, 0, 0, 0, 0, 0))
        pacer.until(lambda: b.counters.commands_invalid == 1, 5.0, "NaN counted")
    finally:
        b.close()
        gcs.close()
        h.close()
    assert not b.alive and not b.hooked
    assert not mine & segments()  # shared memory released


def test_a_bridge_process_that_dies_is_the_gcs_link_failsafe() -> None:
    """Killed (or crashed), the bridge can no longer hear the ground station: while a GCS
    was connected, the port reports the gcs_link failsafe and its action runs."""
    import os
    import signal as sig

    from controller.supervision.failsafes import Failsafe

    h = Harness()
    h.truth.depth_m = 2.0
    h.settle(0.5)
    gcs = GcsClient()
    b = MavlinkBridge(h.service, MavlinkConfig(enabled=True, address=gcs.address, **TEST_RATES))
    b.start()
    try:
        pacer = Pacer(h)
        pacer.until(lambda: b.gcs_connected, 30.0, "connected")
        h.arm("manual")
        pacer.run(0.3)
        pid = b.pid
        assert pid is not None
        os.kill(pid, sig.SIGKILL)
        pacer.until(lambda: Failsafe.GCS_LINK in h.service.failsafes.active, 5.0,
                    "gcs_link failsafe after the bridge died")  # fmt: skip
        pacer.run(0.2)
        assert h.service.modes.mode is VehicleMode.DEPTH_HOLD  # the default action: hold
    finally:
        b.close()
        gcs.close()
        h.close()
