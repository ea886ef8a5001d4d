"""The precompiled command packer and the frame unpackers against cantools, byte for byte.

cantools, fed the same commands through the DBC, is the reference: every frame the
encoder puts on the wire (speeds, per-node ARM bits, the rolling counter and the CRC-8
checksum) must equal cantools' encoding with CHECKSUM set to the CRC computed here from
the document (§2.4); every status, command and heartbeat frame the decoder reads must give
cantools' values.
"""

from __future__ import annotations

import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_iface import thruster_protocol as tp
from firmware_iface.errors import DatabaseError
from firmware_iface.thruster_protocol import (
    CMD_A_ID,
    CMD_B_ID,
    CommandFramePacker,
    DriverFault,
    DriverState,
    IntelLayout,
    ThrusterBusDecoder,
    ThrusterCommandEncoder,
    crc8_sae_j1850,
)

_DB = tp.load_database()
_MSGS = {i: _DB.get_message_by_frame_id(i) for i in (CMD_A_ID, CMD_B_ID)}

speed = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False)
# also values on the rounding boundaries of the 0.05 rev/s step
grid = st.integers(min_value=-4000, max_value=4000).map(lambda k: k * 0.025)


def _cantools_frame(frame_id: int, speeds: list[float], arms: list[bool], counter: int) -> bytes:
    """cantools' encoding, CHECKSUM from the document: CRC over id_lo, id_hi, bytes 0-6."""
    msg = _MSGS[frame_id]
    first = 0 if frame_id == CMD_A_ID else 4
    values: dict[str, float] = {"COUNTER": counter, "CHECKSUM": 0}
    for j in range(4):
        n = first + j + 1
        on = arms[first + j]
        values[f"T{n}_SPEED_CMD"] = speeds[first + j] if on else 0.0
        values[f"T{n}_ARM"] = 1 if on else 0
    body = msg.encode(values, scaling=True, padding=False, strict=True)
    values["CHECKSUM"] = crc8_sae_j1850(frame_id.to_bytes(2, "little") + body[:7])
    return bytes(msg.encode(values, scaling=True, padding=False, strict=True))


@settings(max_examples=400, deadline=None)
@given(st.lists(st.one_of(speed, grid), min_size=8, max_size=8),
       st.lists(st.booleans(), min_size=8, max_size=8),
       st.integers(min_value=0, max_value=15))  # fmt: skip
def test_packer_equals_cantools(speeds: list[float], arms: list[bool], counter: int) -> None:
    packer = CommandFramePacker(_DB)
    a, b = packer.pack(speeds, arms, counter)
    assert a == _cantools_frame(CMD_A_ID, speeds, arms, counter)
    assert b == _cantools_frame(CMD_B_ID, speeds, arms, counter)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(speed, min_size=8, max_size=8), min_size=1, max_size=20),
       st.integers(min_value=0, max_value=15))  # fmt: skip
def test_encoder_sequence_equals_cantools(commands: list[list[float]], counter0: int) -> None:
    """The encoder's counter advances by one per cycle; single-flag and per-node arming."""
    enc = ThrusterCommandEncoder(_DB, initial_counter=counter0)
    for k, speeds in enumerate(commands):
        arms = [bool((k >> i) & 1) or k % 3 == 0 for i in range(8)]
        armed: bool | np.ndarray = True if k % 5 == 0 else np.array(arms)
        if armed is True:
            arms = [True] * 8
        fa, fb = enc.encode(np.array(speeds), armed)
        c = (counter0 + k) % 16
        assert fa == (CMD_A_ID, _cantools_frame(CMD_A_ID, speeds, arms, c))
        assert fb == (CMD_B_ID, _cantools_frame(CMD_B_ID, speeds, arms, c))


def test_golden_frames_of_the_document() -> None:
    """docs/protocol.md §2.4's worked example."""
    p = CommandFramePacker(_DB)
    a, _ = p.pack([1.0, -1.0, 2.0, -2.0, 0.0, 0.0, 0.0, 0.0], [True] * 4 + [False] * 4, 0)
    assert a == bytes.fromhex("14c0fe2880fd0ff2")
    a, _ = p.pack([1.0, -1.0, 2.0, -2.0, 0.0, 0.0, 0.0, 0.0],
                  [True, False, True, True] + [False] * 4, 0)  # fmt: skip
    assert a == bytes.fromhex("14000028 80fd0dbd".replace(" ", ""))


def test_packer_refuses_a_layout_it_cannot_pack(tmp_path: object) -> None:
    dbc = tp.DEFAULT_DBC_PATH.read_text()
    # THR_CMD_A's first speed as a big-endian (Motorola) signal
    bad = dbc.replace("SG_ T1_SPEED_CMD : 0|12@1-", "SG_ T1_SPEED_CMD : 7|12@0-")
    db = cantools.database.load_string(bad, strict=False)
    assert isinstance(db, cantools.database.can.Database)
    with pytest.raises(DatabaseError, match="little-endian"):
        CommandFramePacker(db)


def _status_cantools(msg: cantools.database.can.Message, data: bytes) -> dict[str, float]:
    return dict(msg.decode(data, decode_choices=False, scaling=True))


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=8, max_size=8), st.integers(min_value=1, max_value=8),
       st.integers(min_value=0, max_value=4))  # fmt: skip
def test_status_unpacker_equals_cantools(data: bytes, node: int, state: int) -> None:
    # a valid DRV_STATE (bits 56-58); the rest random
    raw = bytearray(data)
    raw[7] = (raw[7] & ~0x07) | state
    data = bytes(raw)
    fid = tp.status_id(node)
    msg = _DB.get_message_by_frame_id(fid)
    ref = _status_cantools(msg, data)
    assert IntelLayout(msg).unpack(int.from_bytes(data, "little")) == ref
    st_ = ThrusterBusDecoder(_DB).decode(fid, data)
    assert isinstance(st_, tp.DriverStatus)
    assert st_.node == node
    assert st_.speed_rps == ref["SPEED"]
    assert st_.current_A == ref["CURRENT"]
    assert st_.voltage_V == ref["VOLTAGE"]
    assert st_.temperature_C == ref["TEMPERATURE"]
    assert st_.state is DriverState(int(ref["DRV_STATE"]))
    assert st_.counter == int(ref["COUNTER"])
    want = DriverFault.NONE
    for sig, flag in tp._FAULT_SIGNALS:
        if ref[sig]:
            want |= flag
    assert st_.faults == want


def test_status_with_an_invalid_state_is_malformed() -> None:
    dec = ThrusterBusDecoder(_DB)
    assert dec.decode(tp.status_id(1), bytes([0, 0, 0, 0, 0, 0, 0, 0x05])) is None
    assert dec.stats.malformed == 1


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=8, max_size=8), st.sampled_from([CMD_A_ID, CMD_B_ID]))
def test_command_unpacker_equals_cantools(data: bytes, fid: int) -> None:
    """A THR_CMD frame read through the precompiled layout (the drivers' side) gives
    cantools' values, for any eight bytes."""
    ref = dict(_MSGS[fid].decode(data, decode_choices=False, scaling=True))
    cmd = ThrusterBusDecoder(_DB).decode(fid, data)
    assert isinstance(cmd, tp.ThrusterCommand)
    assert cmd.speeds_rps == tuple(float(ref[n]) for n in tp._SPEED_SIGNALS[fid])
    assert cmd.arm == tuple(bool(ref[n]) for n in tp._ARM_SIGNALS[fid])
    assert (cmd.counter, cmd.checksum) == (int(ref["COUNTER"]), int(ref["CHECKSUM"]))
    assert cmd.checksum_ok == (cmd.checksum == tp.command_checksum(fid, data))


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=8, max_size=8))
def test_heartbeat_unpacker_equals_cantools(data: bytes) -> None:
    msg = _DB.get_message_by_frame_id(tp.HEARTBEAT_ID)
    ref = dict(msg.decode(data, decode_choices=False, scaling=True))
    hb = ThrusterBusDecoder(_DB).decode(tp.HEARTBEAT_ID, data)
    assert isinstance(hb, tp.TopsideHeartbeat)
    assert hb.state_raw == int(ref["TOP_STATE"])
    assert (hb.protocol_version, hb.counter, hb.checksum) == (
        int(ref["PROTOCOL_VERSION"]), int(ref["COUNTER"]), int(ref["CHECKSUM"]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(speed, grid, st.sampled_from([150.0, -101.0, float("nan")])),
                min_size=8, max_size=8),
       st.lists(st.booleans(), min_size=8, max_size=8), st.booleans(),
       st.integers(min_value=0, max_value=15))  # fmt: skip
def test_the_loops_masked_encoding_is_cantools(speeds: list[float], arm_cmd: list[bool],
                                               armed: bool, counter: int) -> None:
    """encode_masked (the loop's one compiled call) puts cantools' bytes of the speeds × ARM
    on the wire, fills the ARM bits and speeds sent, and refuses what encode_payloads
    refuses (a speed out of range or NaN, also a disarmed node's NaN), without advancing
    the counter."""
    enc = ThrusterCommandEncoder(_DB, initial_counter=counter, max_speed_rps=100.0)
    arms_ref = [armed and a for a in arm_cmd]
    sent_ref = np.array(speeds) * np.array(arms_ref)  # what the loop sent before: numpy's
    sent, arms = np.full(8, 7.0), np.zeros(8, dtype=bool)
    if not all(-100.0 <= v <= 100.0 for v in sent_ref):
        with pytest.raises(tp.CommandRangeError, match=r"T\d speed"):
            enc.encode_masked(np.array(speeds), np.array(arm_cmd), armed, sent, arms)
        assert enc.counter == counter
        return
    a, b = enc.encode_masked(np.array(speeds), np.array(arm_cmd), armed, sent, arms)
    assert arms.tolist() == arms_ref
    assert sent.tobytes() == sent_ref.tobytes()  # to the bit, −0.0 included
    assert a == _cantools_frame(CMD_A_ID, speeds, arms_ref, counter)
    assert b == _cantools_frame(CMD_B_ID, speeds, arms_ref, counter)
    assert enc.counter == (counter + 1) % 16


def test_the_masked_encoding_refuses_a_vector_of_another_size() -> None:
    enc = ThrusterCommandEncoder(_DB)
    for speeds, arm_cmd, sent, arms in (
        (np.zeros(6), np.ones(8, bool), np.zeros(8), np.zeros(8, bool)),
        (np.zeros(8), np.ones(6, bool), np.zeros(8), np.zeros(8, bool)),
        (np.zeros(8), np.ones(8, bool), np.zeros(9), np.zeros(8, bool)),
        (np.zeros(8), np.ones(8, bool), np.zeros(8), np.zeros(4, bool)),
    ):
        with pytest.raises(tp.CommandRangeError, match=r"shape \(8,\)"):
            enc.encode_masked(speeds, arm_cmd, True, sent, arms)
    # another dtype or a strided array: refused, not compiled again inside the loop
    for speeds, sent in ((np.zeros(8, dtype=np.float32), np.zeros(8)),
                         (np.zeros(16)[::2], np.zeros(8))):  # fmt: skip
        with pytest.raises(TypeError):
            enc.encode_masked(speeds, np.ones(8, bool), True, sent, np.zeros(8, bool))
    assert len(tp._pack_masked_nb.signatures) == 1
    assert enc.counter == 0


@pytest.mark.parametrize("bad", [float("inf"), float("-inf"), float("nan")])
def test_packer_refuses_a_speed_that_is_not_finite(bad: float) -> None:
    """pack() (no encoder range check in front) refuses ±inf and NaN rather than putting
    an undefined integer conversion on the wire (review finding: inf was packed as 0)."""
    packer = CommandFramePacker(_DB)
    with pytest.raises(tp.CommandRangeError, match="T3 speed"):
        packer.pack([0.0, 0.0, bad, 0.0, 0.0, 0.0, 0.0, 0.0], [True] * 8, 0)


_STATUS_ENC = tp.DriverStatusEncoder(_DB)
# the DBC's ranges and beyond them (saturated), and values on the 0.01 / 0.02 rounding steps
_meas = st.one_of(st.floats(min_value=-500.0, max_value=500.0, allow_nan=False),
                  st.integers(min_value=-40000, max_value=40000).map(lambda k: k * 0.005))


@settings(max_examples=400, deadline=None)
@given(st.integers(min_value=1, max_value=8), _meas, _meas, _meas, _meas,
       st.integers(min_value=0, max_value=(1 << len(tp._FAULT_SIGNALS)) - 1),
       st.sampled_from(list(DriverState)), st.integers(min_value=0, max_value=40))
def test_status_encoder_equals_cantools(node: int, speed: float, current: float, voltage: float,
                                        temp: float, fault_bits: int, state: DriverState,
                                        counter: int) -> None:  # fmt: skip
    """The emulated drivers' precompiled THR_STATUS encoder gives cantools' bytes."""
    faults = DriverFault.NONE
    for k, (_sig, flag) in enumerate(tp._FAULT_SIGNALS):
        if fault_bits >> k & 1:
            faults |= flag
    s = tp.DriverStatus(node, speed, current, voltage, temp, faults, state, counter)
    assert _STATUS_ENC.encode(s) == _STATUS_ENC.encode_cantools(s)
