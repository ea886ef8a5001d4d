"""Fuzzing the three inputs a stranger can write to: the serial line, the CAN bus and the
ground-station UDP port (docs/reliability.md §1). The big campaigns are commands:

    python -m tests.reliability.fuzz_serial --bytes 10000000
    RELIABILITY_EXAMPLES=20000 python -m pytest tests/reliability/test_fuzz.py -k hypothesis
"""

from __future__ import annotations

import os
import random
import time

import can
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_iface import board_protocol as bp
from firmware_iface.can_link import CanLink
from firmware_iface.driver_gate import DriverCommandGate
from firmware_iface.thruster_protocol import (
    CMD_A_ID,
    CMD_B_ID,
    HEARTBEAT_ID,
    CommandValidator,
    CommandVerdict,
    DriverState,
    ThrusterBusDecoder,
    ThrusterCommand,
    ThrusterCommandEncoder,
    status_id,
)
from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M
from tests.reliability import fuzz_serial

#: CI budget; the benchmark-style figure is the module's command line.
FUZZ_BYTES = int(os.environ.get("RELIABILITY_FUZZ_BYTES", "10000000"))
EXAMPLES = int(os.environ.get("RELIABILITY_EXAMPLES", "300"))


def test_serial_fuzz_campaign() -> None:
    rep = fuzz_serial.run(FUZZ_BYTES, seed=1)
    assert rep.bytes_fed >= FUZZ_BYTES
    assert rep.exceptions == 0
    assert rep.corrupted_accepted == 0, rep
    assert rep.required_missed == 0, rep  # resynchronised within one frame, every time
    assert rep.max_buffered <= bp.MAX_FRAME_LEN
    assert rep.heap_growth_B < 256 * 1024, rep.heap_growth_B
    assert rep.frames_delivered > 0.5 * rep.frames_required
    # every mutation kind was exercised and each rejection path counted something
    assert all(n > 100 for n in rep.mutations.values()), rep.mutations
    s = rep.decoder_stats
    for key in ("length", "cobs", "crc", "version", "unknown_type", "sequence_gap"):
        assert s[key] > 0, key
    assert s["bytes_discarded"] > 0


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
@given(
    st.lists(st.sampled_from(fuzz_serial.KINDS), min_size=1, max_size=60),
    st.integers(0, 2**32),
    st.lists(st.integers(1, 300), min_size=1, max_size=8),
)
def test_hypothesis_serial_streams(kinds: list[str], seed: int, chunks: list[int]) -> None:
    rep = fuzz_serial.run_segments(kinds, seed, chunks)
    assert rep.corrupted_accepted == 0
    assert rep.required_missed == 0
    assert rep.max_buffered <= bp.MAX_FRAME_LEN


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.binary(max_size=2000), st.lists(st.integers(1, 257), min_size=1, max_size=5))
def test_hypothesis_any_bytes_never_raise_and_buffer_stays_bounded(
    data: bytes, chunks: list[int]
) -> None:
    dec = bp.BoardDecoder()
    i = c = 0
    while i < len(data):
        n = chunks[c % len(chunks)]
        for f in dec.feed(data[i : i + n]):  # whatever comes out is a well-formed frame
            assert bp.encode(f.message, f.seq, f.board_time_us)
        assert dec.buffered <= bp.MAX_FRAME_LEN
        i, c = i + n, c + 1
    # after any garbage, two clean frames: the second is always delivered
    w1 = bp.encode(bp.Heading(1.0), 7, 100)
    w2 = bp.encode(bp.Heading(2.0), 8, 200)
    out = dec.feed(w1 + w2)
    assert out and out[-1].seq == 8 and isinstance(out[-1].message, bp.Heading)


# ---------------------------------------------------------------------------- CAN

KNOWN_IDS = {CMD_A_ID, CMD_B_ID, HEARTBEAT_ID} | {status_id(n) for n in range(1, 9)}
CAN_FRAMES = 200_000


def random_frames(rng: random.Random, n: int) -> list[tuple[int, bytes, bool]]:
    out = []
    for _ in range(n):
        r = rng.random()
        if r < 0.5:
            ident = rng.choice(sorted(KNOWN_IDS))  # known ids with random payloads
        elif r < 0.95:
            ident = rng.randrange(0x800)
        else:
            ident = rng.randrange(1 << 29)
        dlc = 8 if rng.random() < 0.8 else rng.randrange(9)
        out.append((ident, rng.randbytes(dlc), ident >= 0x800))
    return out


def test_can_decoder_fuzz_counts_unknown_ids_and_never_accepts_a_bad_checksum() -> None:
    rng = random.Random(3)
    dec = ThrusterBusDecoder()
    validators = {CMD_A_ID: CommandValidator(1), CMD_B_ID: CommandValidator(5)}
    gates = {CMD_A_ID: DriverCommandGate(1), CMD_B_ID: DriverCommandGate(5)}
    frames = random_frames(rng, CAN_FRAMES)
    unknown = sum(1 for i, _, ext in frames if ext or i not in KNOWN_IDS)
    bad_accepted = accepted = 0
    for k, (ident, data, ext) in enumerate(frames):
        v = dec.decode(ident, data, is_extended_id=ext)
        if isinstance(v, ThrusterCommand):
            verdict = validators[ident].check(v)
            accepted += verdict is CommandVerdict.ACCEPT
            bad_accepted += verdict is CommandVerdict.ACCEPT and not v.checksum_ok
            gates[ident].on_command(v, k * 0.005)
    s = dec.stats
    assert s.unknown_id == unknown
    assert s.statuses + s.commands + s.heartbeats + s.malformed + s.unknown_id == CAN_FRAMES
    assert bad_accepted == 0
    # random payloads practically never carry a good CRC-8 and counter: nothing arms
    assert all(g.state is not DriverState.ARMED for g in gates.values())
    # a random payload passes CRC-8 with p = 1/256 and the counter window with 3/16: the
    # accepted ones all carried a good checksum (a babbling node under a topside id is
    # outside what an 8-bit check can stop; see docs/reliability.md)
    n_cmd = sum(1 for i, d, e in frames if i in (CMD_A_ID, CMD_B_ID) and len(d) == 8 and not e)
    assert accepted <= 3 * n_cmd / 256 * 3 / 16 + 5


def test_every_single_bit_flip_of_a_command_is_rejected() -> None:
    from firmware_iface.thruster_protocol import load_database

    enc = ThrusterCommandEncoder(load_database())
    dec = ThrusterBusDecoder()
    rng = np.random.default_rng(4)
    n_flips = 0
    for _ in range(16):  # one encode per counter value
        for frame in enc.encode(rng.uniform(-50, 50, 8), True):
            for bit in range(64):
                data = bytearray(frame.data)
                data[bit >> 3] ^= 1 << (bit & 7)
                v = dec.decode(frame.arbitration_id, bytes(data))
                assert isinstance(v, ThrusterCommand)
                val = CommandValidator(v.first_node)
                val.check(v._replace(counter=(v.counter - 1) % 16))  # sync
                assert val.check(v) is CommandVerdict.REJECT_CHECKSUM
                n_flips += 1
    assert n_flips == 16 * 2 * 64


def test_canlink_poll_survives_random_traffic() -> None:
    ch = f"rel-can-{os.getpid()}"
    link = CanLink("virtual", ch)
    tx = can.Bus(interface="virtual", channel=ch)
    try:
        rng = random.Random(5)
        frames = random_frames(rng, 20_000)
        got = 0
        for i in range(0, len(frames), 100):
            for ident, data, ext in frames[i : i + 100]:
                tx.send(can.Message(arbitration_id=ident, data=data, is_extended_id=ext))
            tx.send(can.Message(is_error_frame=True))
            got += len(link.poll(float(i)))
        got += len(link.poll(1e6))
        st_ = link.stats
        assert st_.rx_frames == len(frames) + len(frames) // 100
        assert st_.error_frames == len(frames) // 100
        assert st_.undecoded == link.decoder.stats.unknown_id + link.decoder.stats.malformed
        assert got + st_.undecoded == len(frames)
        assert link.decoder.stats.unknown_id > 0
    finally:
        tx.shutdown()
        link.shutdown()


# ---------------------------------------------------------------------------- MAVLink


def test_mavlink_fuzz_with_signing_never_arms_and_counts(signed_rig: Rig) -> None:
    rig = signed_rig
    inj = rig.injector()  # unsigned, the GCS's system id
    rng = random.Random(6)
    c0 = rig.bridge.counters.copy()
    arm = inj.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    good = inj.pack(arm)
    manual = inj.pack(inj.mav.manual_control_encode(1, 1000, 1000, 1000, 1000, 0))
    n = 0
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:
        for _ in range(40):
            r = rng.random()
            if r < 0.25:
                pkt = rng.randbytes(rng.randrange(1, 300))
            elif r < 0.45:
                pkt = bytes([0xFD]) + rng.randbytes(rng.randrange(10, 280))  # v2 magic
            elif r < 0.65:
                b = bytearray(rng.choice((good, manual)))
                for _ in range(rng.randint(1, 4)):
                    b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
                pkt = bytes(b)
            elif r < 0.8:
                w = rng.choice((good, manual))
                pkt = w[: rng.randrange(1, len(w))]
            else:
                pkt = inj.pack(rng.choice((arm, inj.mav.manual_control_encode(
                    1, 1000, 0, 1000, 0, 0))))  # fmt: skip # well-formed, unsigned
            inj.send(pkt)
            n += 1
        rig.run(0.05)
        assert not rig.svc.modes.armed
    rig.run(0.5)
    inj.close()
    c = rig.bridge.counters
    assert n > 1000
    assert not rig.svc.modes.armed
    speeds, armed = rig.h.last_speeds()
    assert not armed and (speeds == 0.0).all()
    assert c.rejected_unsigned > c0.rejected_unsigned
    assert c.bad_packets > c0.bad_packets
    assert c.commands == c0.commands  # nothing reached the loop
    assert rig.bridge.alive
    # and the real GCS still commands the vehicle afterwards (its first packet may be
    # swallowed by a truncated datagram left in the parser: finding F2, test_findings.py)
    for _ in range(3):
        try:
            res = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0)
        except AssertionError:
            continue
        assert res.result == M.MAV_RESULT_ACCEPTED
        break
    else:
        raise AssertionError("the signed GCS could not arm after the fuzz")
    assert rig.svc.modes.armed
