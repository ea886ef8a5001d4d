"""Thruster CAN protocol (version 2): the DBC, golden frames (computed by hand), encoder,
validators, gate."""

from __future__ import annotations

import math
from pathlib import Path

import cantools
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_iface import thruster_protocol as tp
from firmware_iface.driver_gate import DriverCommandGate
from firmware_iface.errors import CommandRangeError, DatabaseError, EncodeError
from firmware_iface.thruster_protocol import (
    CommandValidator,
    CommandVerdict,
    DriverFault,
    DriverState,
    DriverStatus,
    ThrusterBusDecoder,
    ThrusterCommand,
    ThrusterCommandEncoder,
    TopsideState,
)

H = bytes.fromhex
REPO_DBC = Path(__file__).resolve().parents[2] / "config" / "ariana-i.dbc"


_DB = tp.load_database()


@pytest.fixture
def db() -> cantools.database.can.Database:
    return _DB


# ---------------------------------------------------------------------------------- DBC


def test_default_path_is_repo_dbc() -> None:
    assert tp.DEFAULT_DBC_PATH == REPO_DBC


def test_dbc_loads_with_plain_cantools_and_has_every_signal() -> None:
    db = cantools.database.load_file(str(REPO_DBC))
    assert isinstance(db, cantools.database.can.Database)
    expected = {
        0x010: {"TOP_STATE", "PROTOCOL_VERSION", "COUNTER", "CHECKSUM"},
        0x100: {"T1_SPEED_CMD", "T2_SPEED_CMD", "T3_SPEED_CMD", "T4_SPEED_CMD", "T1_ARM",
                "T2_ARM", "T3_ARM", "T4_ARM", "COUNTER", "CHECKSUM"},
        0x101: {"T5_SPEED_CMD", "T6_SPEED_CMD", "T7_SPEED_CMD", "T8_SPEED_CMD", "T5_ARM",
                "T6_ARM", "T7_ARM", "T8_ARM", "COUNTER", "CHECKSUM"},
    }
    status = {"SPEED", "CURRENT", "VOLTAGE", "TEMPERATURE", "DRV_STATE", "COUNTER",
              "FLT_OVERCURRENT", "FLT_OVERVOLTAGE", "FLT_UNDERVOLTAGE", "FLT_OVERTEMPERATURE",
              "FLT_STALL", "FLT_WATCHDOG", "FLT_CMD_REJECTED", "FLT_HARDWARE"}
    expected |= {0x180 + n: status for n in range(1, 9)}
    assert {m.frame_id: {s.name for s in m.signals} for m in db.messages} == expected
    for m in db.messages:
        assert m.length == 8 and not m.is_extended_frame, m.name
        assert m.frame_id < 0x800
        assert m.cycle_time in (5, 50, 100), m.name
        used = sum(s.length for s in m.signals)
        assert used <= 64
    for n in range(1, 9):
        sig = db.get_message_by_frame_id(0x100 if n <= 4 else 0x101).get_signal_by_name(
            f"T{n}_SPEED_CMD")
        assert sig.unit == "rev/s"
        assert sig.scale <= 0.05  # resolution ≤ 0.05 rev/s
        assert sig.minimum is not None and sig.minimum <= -60
        assert sig.maximum is not None and sig.maximum >= 60
        assert sig.is_signed and sig.length == 12
        arm = db.get_message_by_frame_id(0x100 if n <= 4 else 0x101).get_signal_by_name(
            f"T{n}_ARM")
        assert (arm.start, arm.length) == (48 + (n - 1) % 4, 1)
    assert db.version == f"ariana-i-can-{tp.PROTOCOL_VERSION}" == "ariana-i-can-2"
    status = db.get_message_by_frame_id(0x181)
    assert all(59 not in range(s.start, s.start + s.length) for s in status.signals)  # reserved


def test_no_signal_overlaps(db: cantools.database.can.Database) -> None:
    for m in db.messages:
        bits: set[int] = set()
        for s in m.signals:
            mine = set(range(s.start, s.start + s.length))
            assert not bits & mine, f"{m.name}.{s.name} overlaps"
            bits |= mine


def test_bad_dbc_is_refused(tmp_path: Path) -> None:
    text = REPO_DBC.read_text().replace(" SG_ CHECKSUM : 56|8@1+", " SG_ CHECKSUM : 55|8@1+", 1)
    bad = tmp_path / "bad.dbc"
    bad.write_text(text)
    with pytest.raises(DatabaseError):
        tp.load_database(bad)
    with pytest.raises(DatabaseError):
        tp.load_database(tmp_path / "missing.dbc")


# ------------------------------------------------------------------------------ golden


def test_crc8_check_value() -> None:
    assert tp.crc8_sae_j1850(b"123456789") == 0x4B


def test_command_golden_frames(db: cantools.database.can.Database) -> None:
    # T1..T4 = 1, -1, 2, -2 rev/s -> raw 20, -20, 40, -40 (12-bit two's complement
    # 0x014, 0xFEC, 0x028, 0xFD8) packed LSB first; T1..T4_ARM bits 48..51 = 1,
    # COUNTER bits 52..55 = 0 -> byte 6 = 0x0F;
    # CHECKSUM = CRC-8/SAE-J1850(00 01 | 14 c0 fe 28 80 fd 0f) = 0xF2.
    # T5..T8 = 60, -60, 0.05, 0 rev/s -> raw 1200, -1200, 1, 0; CRC-8(01 01 | ...) = 0xC1.
    enc = ThrusterCommandEncoder(db)
    a, b = enc.encode(np.array([1.0, -1.0, 2.0, -2.0, 60.0, -60.0, 0.05, 0.0]), armed=True)
    assert a == (0x100, H("14 c0 fe 28 80 fd 0f f2"))
    assert b == (0x101, H("b0 04 b5 01 00 00 0f c1"))


def test_per_node_arm_golden_frames(db: cantools.database.can.Database) -> None:
    # T2 and T5 disarmed: their speeds are sent as 0 and their ARM bits (49, 48) clear:
    # A byte 6 = 0b1101 = 0x0D, B byte 6 = 0b1110 = 0x0E; CRC-8 0xBD and 0xAE.
    enc = ThrusterCommandEncoder(db)
    arm = [True, False, True, True, False, True, True, True]
    a, b = enc.encode(np.array([1.0, -1.0, 2.0, -2.0, 60.0, -60.0, 0.05, 0.0]), armed=arm)
    assert a == (0x100, H("14 00 00 28 80 fd 0d bd"))
    assert b == (0x101, H("00 00 b5 01 00 00 0e ae"))
    got = ThrusterBusDecoder(db).decode(*a)
    assert isinstance(got, ThrusterCommand)
    assert got.arm == (True, False, True, True) and got.armed
    assert got.arm_for(2) is False and got.speed_for(2) == 0.0
    with pytest.raises(CommandRangeError):
        enc.encode(np.zeros(8), armed=[True] * 7)


def test_disarmed_command_golden(db: cantools.database.can.Database) -> None:
    # Disarmed: speeds sent as 0, ARM = 0, COUNTER = 5 -> byte 6 = 0x50; CRC-8 = 0xFD.
    enc = ThrusterCommandEncoder(db, initial_counter=5)
    a, _ = enc.encode(np.full(8, 30.0), armed=False)
    assert a == (0x100, H("00 00 00 00 00 00 50 fd"))


def test_heartbeat_golden(db: cantools.database.can.Database) -> None:
    # TOP_STATE ACTIVE = 2 (bits 0..3), PROTOCOL_VERSION 2 (byte 1), COUNTER 0; CRC-8 = 0x54.
    hb = tp.TopsideHeartbeatEncoder(db)
    assert hb.encode(TopsideState.ACTIVE) == (0x010, H("02 02 00 00 00 00 00 54"))
    for _ in range(8):
        hb.encode(TopsideState.ACTIVE)
    # COUNTER 9 -> byte 6 = 0x90; ESTOP = 4; CRC-8 = 0x6C.
    assert hb.encode(TopsideState.ESTOP) == (0x010, H("04 02 00 00 00 00 90 6c"))


def test_heartbeat_with_an_undefined_state_decodes_as_a_stop(
        db: cantools.database.can.Database) -> None:  # fmt: skip
    data = bytearray(H("07 02 00 00 00 00 00 00"))  # TOP_STATE 7: not defined
    data[7] = tp.command_checksum(0x010, bytes(data))
    hb = ThrusterBusDecoder(db).decode(0x010, bytes(data))
    assert isinstance(hb, tp.TopsideHeartbeat)
    assert hb.state is None and hb.state_raw == 7 and hb.checksum_ok
    assert hb.stops_drivers and not hb.lets_drivers_run


def test_status_golden(db: cantools.database.can.Database) -> None:
    # SPEED 12.34 rev/s -> 1234 = 0x04D2 (bits 0..15); CURRENT -1.5 A -> -75 = 0xFB5 (16..27);
    # VOLTAGE 24 V -> 1200 = 0x4B0 (28..39); TEMPERATURE 35 °C -> 75 = 0x4B (40..47);
    # faults STALL|HARDWARE = 0x90 (byte 6); DRV_STATE ARMED 2 | COUNTER 7 << 4 = 0x72.
    wire = H("d2 04 b5 0f 4b 4b 90 72")
    status = DriverStatus(3, 12.34, -1.5, 24.0, 35.0, DriverFault.STALL | DriverFault.HARDWARE,
                          DriverState.ARMED, 7)
    assert tp.DriverStatusEncoder(db).encode(status) == (0x183, wire)
    got = ThrusterBusDecoder(db).decode(0x183, wire)
    assert isinstance(got, DriverStatus)
    assert got.node == 3
    assert got.speed_rps == pytest.approx(12.34)
    assert got.current_A == pytest.approx(-1.5)
    assert got.voltage_V == pytest.approx(24.0)
    assert got.temperature_C == pytest.approx(35.0)
    assert got.faults == DriverFault.STALL | DriverFault.HARDWARE
    assert got.state is DriverState.ARMED
    assert got.counter == 7


def test_status_encoder_saturates_and_refuses_nan(db: cantools.database.can.Database) -> None:
    enc = tp.DriverStatusEncoder(db)
    dec = ThrusterBusDecoder(db)
    frame = enc.encode(DriverStatus(8, 500.0, -99.0, 100.0, -60.0, DriverFault.NONE,
                                    DriverState.FAULT, 18))
    got = dec.decode(*frame)
    assert isinstance(got, DriverStatus)
    assert got.speed_rps == pytest.approx(327.67)
    assert got.current_A == pytest.approx(-40.96)
    assert got.voltage_V == pytest.approx(81.9)
    assert got.temperature_C == pytest.approx(-40.0)
    assert got.counter == 2
    with pytest.raises(EncodeError):
        enc.encode(DriverStatus(1, math.nan, 0.0, 24.0, 20.0, DriverFault.NONE,
                                DriverState.ARMED, 0))


# ------------------------------------------------------------------------------ encoder


@pytest.mark.parametrize(
    "speeds",
    [
        [math.nan, 0, 0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0, math.inf],
        [0, 0, -math.inf, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 100.01, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0],
        [[0] * 8],
    ],
)
def test_encoder_refuses_bad_speeds(speeds: list[float], db: cantools.database.can.Database
                                    ) -> None:
    enc = ThrusterCommandEncoder(db)
    with pytest.raises(CommandRangeError, match=r"T\d|shape"):
        enc.encode(np.array(speeds, dtype=float), armed=True)
    assert enc.counter == 0  # nothing was produced, the counter did not move
    with pytest.raises(CommandRangeError):
        enc.encode(np.array(speeds, dtype=float), armed=False)  # NaN refused even disarmed


def test_encoder_speed_limit(db: cantools.database.can.Database) -> None:
    enc = ThrusterCommandEncoder(db, max_speed_rps=60.0)
    enc.encode(np.full(8, 60.0), armed=True)
    with pytest.raises(CommandRangeError, match="T2"):
        enc.encode(np.array([0, 60.5, 0, 0, 0, 0, 0, 0]), armed=True)
    with pytest.raises(ValueError):
        ThrusterCommandEncoder(db, max_speed_rps=150.0)


def test_counter_advances_and_wraps(db: cantools.database.can.Database) -> None:
    enc = ThrusterCommandEncoder(db, initial_counter=14)
    dec = ThrusterBusDecoder(db)
    counters = []
    for _ in range(4):
        frames = enc.encode(np.zeros(8), armed=True)
        cmds = [dec.decode(*f) for f in frames]
        assert all(isinstance(c, ThrusterCommand) for c in cmds)
        counters.append({c.counter for c in cmds if isinstance(c, ThrusterCommand)})
    assert counters == [{14}, {15}, {0}, {1}]


finite_speeds = st.lists(st.floats(-100.0, 100.0, allow_nan=False), min_size=8, max_size=8)


@given(finite_speeds, st.booleans(), st.integers(0, 15))
def test_command_round_trip(speeds: list[float], armed: bool, counter: int) -> None:
    db = _DB
    enc = ThrusterCommandEncoder(db, initial_counter=counter)
    dec = ThrusterBusDecoder(db)
    frames = enc.encode(np.array(speeds), armed)
    assert [f.arbitration_id for f in frames] == [0x100, 0x101]
    got = [dec.decode(*f) for f in frames]
    expected = speeds if armed else [0.0] * 8
    for k, cmd in enumerate(got):
        assert isinstance(cmd, ThrusterCommand)
        assert cmd.checksum_ok
        assert cmd.armed is armed and cmd.arm == (armed,) * 4
        assert cmd.counter == counter
        assert cmd.first_node == 1 + 4 * k
        for j in range(4):
            assert cmd.speeds_rps[j] == pytest.approx(expected[4 * k + j], abs=0.025 + 1e-9)
            assert cmd.speed_for(cmd.first_node + j) == cmd.speeds_rps[j]


@given(st.integers(0, 7), st.integers(0, 7))
def test_any_bit_flip_breaks_command_checksum(byte: int, bit: int) -> None:
    db = _DB
    (a, _) = ThrusterCommandEncoder(db).encode(np.linspace(-50, 50, 8), armed=True)
    data = bytearray(a.data)
    data[byte] ^= 1 << bit
    cmd = ThrusterBusDecoder(db).decode(a.arbitration_id, bytes(data))
    assert isinstance(cmd, ThrusterCommand)
    assert not cmd.checksum_ok


def test_checksum_binds_identifier(db: cantools.database.can.Database) -> None:
    a, _ = ThrusterCommandEncoder(db).encode(np.zeros(8), armed=True)
    cmd = ThrusterBusDecoder(db).decode(0x101, a.data)  # A's payload under B's id
    assert isinstance(cmd, ThrusterCommand)
    assert not cmd.checksum_ok


# ------------------------------------------------------------------------------ decoder


def test_decoder_counts_unknown_and_malformed(db: cantools.database.can.Database) -> None:
    dec = ThrusterBusDecoder(db)
    assert dec.decode(0x7FF, bytes(8)) is None
    assert dec.decode(0x183, bytes(8), is_extended_id=True) is None
    assert dec.decode(0x183, b"\x00\x01") is None  # short DLC
    assert dec.decode(0x183, bytes(7) + b"\x07") is None  # DRV_STATE 7 is not defined
    assert dec.stats.unknown_id == 2
    assert dec.stats.malformed == 2
    assert dec.stats.statuses == 0


@given(st.sampled_from([0x100, 0x101]), st.binary(min_size=8, max_size=8))
def test_command_decoding_is_cantools_for_any_payload(arbitration_id: int, data: bytes) -> None:
    """The decoder's written-out fields against cantools' decode_message, raw and scaled,
    over any payload (signed speeds, any ARM bits, counter, checksum)."""
    cmd = ThrusterBusDecoder(_DB).decode(arbitration_id, data)
    assert isinstance(cmd, ThrusterCommand)
    msg = _DB.get_message_by_frame_id(arbitration_id)
    ref = msg.decode(data, decode_choices=False, scaling=True)
    first = 1 if arbitration_id == 0x100 else 5
    assert cmd.first_node == first
    for k in range(4):
        assert cmd.speeds_rps[k] == float(ref[f"T{first + k}_SPEED_CMD"])
        assert type(cmd.speeds_rps[k]) is float
        assert cmd.arm[k] is bool(ref[f"T{first + k}_ARM"])
    assert cmd.counter == ref["COUNTER"] and type(cmd.counter) is int
    assert cmd.checksum == ref["CHECKSUM"] and type(cmd.checksum) is int
    assert cmd.checksum_ok is (cmd.checksum == tp.command_checksum(arbitration_id, data))


@given(st.integers(1, 8), st.binary(min_size=8, max_size=8))
def test_status_decoding_is_cantools_for_any_payload(node: int, data: bytes) -> None:
    """THR_STATUS_n's written-out fields against cantools' decode_message over any payload
    (a DRV_STATE the protocol does not define: malformed, None)."""
    fid = tp.status_id(node)
    got = ThrusterBusDecoder(_DB).decode(fid, data)
    ref = _DB.get_message_by_frame_id(fid).decode(data, decode_choices=False, scaling=True)
    if ref["DRV_STATE"] not in {int(s) for s in DriverState}:
        assert got is None
        return
    assert isinstance(got, DriverStatus)
    assert got.node == node
    for name, value in (("SPEED", got.speed_rps), ("CURRENT", got.current_A),
                        ("VOLTAGE", got.voltage_V), ("TEMPERATURE", got.temperature_C)):
        assert value == float(ref[name]) and type(value) is float, name
    assert got.state is DriverState(ref["DRV_STATE"]) and got.counter == ref["COUNTER"]
    want = DriverFault.NONE
    for sig, flag in tp._FAULT_SIGNALS:
        if ref[sig]:
            want |= flag
    assert got.faults == want


@given(st.integers(0, 0x7FF), st.binary(max_size=8))
def test_decoder_never_raises(arbitration_id: int, data: bytes) -> None:
    dec = ThrusterBusDecoder(_DB)
    dec.decode(arbitration_id, data)
    s = dec.stats
    assert s.statuses + s.commands + s.heartbeats + s.unknown_id + s.malformed == 1


# ---------------------------------------------------------------------------- validator


def _cmd(counter: int, *, armed: bool = True, ok: bool = True, node1: bool = True,
         speed: float = 10.0) -> ThrusterCommand:
    return ThrusterCommand(0x100 if node1 else 0x101, 1 if node1 else 5, (speed, 0.0, 0.0, 0.0),
                           (armed,) * 4, counter, 0, ok)


def _hb(state: TopsideState | None = TopsideState.ACTIVE, version: int = tp.PROTOCOL_VERSION,
        ok: bool = True) -> tp.TopsideHeartbeat:
    raw = 9 if state is None else int(state)
    return tp.TopsideHeartbeat(state, version, 0, 0, ok, raw)


def _armed_gate(node: int = 1) -> DriverCommandGate:
    """A driver armed as the topside does it: ACTIVE heartbeat, sync, ARM = 0, ARM = 1."""
    g = DriverCommandGate(node)
    g.on_heartbeat(_hb(), 0.0)
    for k, armed in enumerate([False, False, True]):
        g.on_command(_cmd(k, armed=armed, node1=node <= 4), 0.01 * k)
    assert g.state is DriverState.ARMED
    return g


def test_validator_verdicts() -> None:
    v = CommandValidator(1)
    assert v.check(_cmd(3)) is CommandVerdict.SYNC
    assert v.check(_cmd(4)) is CommandVerdict.ACCEPT
    assert v.check(_cmd(4)) is CommandVerdict.REJECT_REPEAT
    assert v.check(_cmd(7)) is CommandVerdict.ACCEPT  # two frames lost: still fresh
    assert v.check(_cmd(5)) is CommandVerdict.REJECT_STALE  # went backwards
    assert v.check(_cmd(6)) is CommandVerdict.ACCEPT  # re-synced on 5
    assert v.check(_cmd(7, ok=False)) is CommandVerdict.REJECT_CHECKSUM
    assert v.check(_cmd(7)) is CommandVerdict.ACCEPT  # the bad frame did not move the reference
    assert v.check(_cmd(15)) is CommandVerdict.REJECT_STALE  # jump of 8
    assert v.check(_cmd(0)) is CommandVerdict.ACCEPT  # wraps 15 -> 0
    with pytest.raises(ValueError):
        v.check(_cmd(1, node1=False))


def test_validator_on_real_frames(db: cantools.database.can.Database) -> None:
    enc = ThrusterCommandEncoder(db)
    dec = ThrusterBusDecoder(db)
    v = CommandValidator(6)
    verdicts = []
    history = []
    for _ in range(4):
        _, b = enc.encode(np.ones(8), armed=True)
        history.append(b)
        cmd = dec.decode(*b)
        assert isinstance(cmd, ThrusterCommand)
        verdicts.append(v.check(cmd))
    replay = dec.decode(*history[0])  # an old frame, e.g. stuck in a gateway buffer
    assert isinstance(replay, ThrusterCommand)
    assert verdicts == [CommandVerdict.SYNC] + [CommandVerdict.ACCEPT] * 3
    assert v.check(replay) is CommandVerdict.REJECT_STALE


# --------------------------------------------------------------------------------- gate


def test_gate_arms_only_after_disarmed_frame_and_trips_after_250_ms() -> None:
    g = DriverCommandGate(1)
    t = 0.0
    g.on_heartbeat(_hb(), t)
    assert g.on_command(_cmd(0), t) is CommandVerdict.SYNC
    g.on_command(_cmd(1), t := t + 0.01)
    assert g.state is DriverState.DISARMED  # armed frames before any disarmed frame: ignored
    g.on_command(_cmd(2, armed=False), t := t + 0.01)
    g.on_command(_cmd(3, speed=12.5), t := t + 0.01)
    assert g.state is DriverState.ARMED
    assert g.setpoint_rps(t) == 12.5
    g.on_heartbeat(_hb(), t + 0.1)
    assert g.setpoint_rps(t + 0.249) == 12.5
    g.on_command(_cmd(3, speed=20.0), t + 0.1)  # a repeat does not feed the watchdog
    assert g.setpoint_rps(t + 0.251) == 0.0
    assert g.state is DriverState.WATCHDOG
    assert DriverFault.WATCHDOG in g.faults
    # Re-arm: armed frames alone do nothing; a disarmed frame clears the latch, then arm.
    t += 0.3
    g.on_heartbeat(_hb(), t)
    g.on_command(_cmd(4, speed=5.0), t)
    assert g.state is DriverState.WATCHDOG and g.setpoint_rps(t) == 0.0
    g.on_command(_cmd(5, armed=False), t := t + 0.01)
    assert g.state is DriverState.DISARMED and DriverFault.WATCHDOG not in g.faults
    g.on_command(_cmd(6, speed=5.0), t := t + 0.01)
    assert g.state is DriverState.ARMED and g.setpoint_rps(t) == 5.0


def test_gate_the_first_frame_after_power_up_is_a_sync_so_two_disarmed_cycles_are_needed() -> None:
    """The arming race of issue #12: one ARM = 0 frame, then ARM = 1, never arms a driver
    that has just powered up; ARM_SEQUENCE_CYCLES = 2 disarmed cycles always do."""
    g = DriverCommandGate(1)
    g.on_heartbeat(_hb(), 0.0)
    g.on_command(_cmd(0, armed=False), 0.0)  # the sync: not acted upon
    for k in range(1, 20):
        g.on_command(_cmd(k), 0.005 * k)
    assert g.state is DriverState.DISARMED
    g = DriverCommandGate(1)
    g.on_heartbeat(_hb(), 0.0)
    for k in range(tp.ARM_SEQUENCE_CYCLES):
        g.on_command(_cmd(k, armed=False), 0.005 * k)
    g.on_command(_cmd(tp.ARM_SEQUENCE_CYCLES), 0.02)
    assert g.state is DriverState.ARMED


def test_gate_boot_ignores_everything_then_disarmed_without_reference() -> None:
    g = DriverCommandGate(3)
    g.reset(0.0, boot_s=0.2)
    assert g.state is DriverState.BOOT
    g.on_heartbeat(_hb(), 0.05)
    for k in range(3):
        assert g.on_command(_cmd(k, armed=k == 2), 0.1 + 0.01 * k) is CommandVerdict.IGNORED
    g.update(0.2)
    assert g.state is DriverState.DISARMED
    g.on_heartbeat(_hb(), 0.21)
    assert g.on_command(_cmd(7, armed=False), 0.22) is CommandVerdict.SYNC
    assert g.on_command(_cmd(8, armed=False), 0.23) is CommandVerdict.ACCEPT
    g.on_command(_cmd(9), 0.24)
    assert g.state is DriverState.ARMED


def test_gate_needs_a_fresh_active_heartbeat_to_arm_and_to_stay_armed() -> None:
    g = DriverCommandGate(1)
    g.on_command(_cmd(0, armed=False), 0.0)
    g.on_command(_cmd(1, armed=False), 0.01)
    g.on_command(_cmd(2), 0.02)
    assert g.state is DriverState.DISARMED  # no heartbeat yet: ARM = 1 ignored, still armable
    g.on_heartbeat(_hb(TopsideState.STANDBY), 0.03)
    g.on_command(_cmd(3), 0.04)
    assert g.state is DriverState.DISARMED  # STANDBY: the topside is not commanding motion
    g.on_heartbeat(_hb(), 0.05)
    g.on_command(_cmd(4), 0.06)
    assert g.state is DriverState.ARMED
    for k in range(5, 45):  # commands keep coming, the heartbeat stops at 0.05 s
        g.on_command(_cmd(k % 16), 0.01 * k)
    assert g.state is DriverState.WATCHDOG  # more than 0.35 s without a heartbeat
    assert g.setpoint_rps(0.45) == 0.0
    g = _armed_gate()
    g.on_heartbeat(_hb(TopsideState.STANDBY), 0.05)
    assert g.state is DriverState.WATCHDOG  # STANDBY stops an armed driver


@pytest.mark.parametrize("stop", [TopsideState.ESTOP, TopsideState.BOOT, TopsideState.FAULT,
                                  None], ids=["estop", "boot", "fault", "undefined"])
def test_gate_stop_heartbeat_latches_armed_or_disarmed_while_it_lasts(
        stop: TopsideState | None) -> None:  # fmt: skip
    g = _armed_gate(2)
    g.on_heartbeat(_hb(stop), 0.05)
    assert g.state is DriverState.WATCHDOG
    g.on_command(_cmd(3), 0.06)
    assert g.setpoint_rps(0.06) == 0.0
    g.on_command(_cmd(4, armed=False), 0.07)
    assert g.state is DriverState.WATCHDOG  # the stop heartbeat is still the last one
    g.on_heartbeat(_hb(), 0.1)
    g.on_command(_cmd(5, armed=False), 0.11)
    g.on_command(_cmd(6), 0.12)
    assert g.state is DriverState.ARMED
    d = DriverCommandGate(2)  # disarmed: the same latch
    d.on_command(_cmd(0, armed=False), 0.0)
    d.on_command(_cmd(1, armed=False), 0.01)
    d.on_heartbeat(_hb(stop), 0.02)
    assert d.state is DriverState.WATCHDOG and DriverFault.WATCHDOG in d.faults


def test_gate_protocol_version_mismatch_latches() -> None:
    g = _armed_gate(2)
    g.on_heartbeat(_hb(version=1), 0.04)  # a version-1 topside
    assert g.state is DriverState.WATCHDOG
    d = DriverCommandGate(2)
    d.on_heartbeat(_hb(version=1), 0.0)
    for k, armed in enumerate([False, False, True]):
        d.on_command(_cmd(k, armed=armed), 0.01 * (k + 1))
    assert d.state is DriverState.WATCHDOG  # never armed by a topside of another version


def test_gate_rejected_frames_do_not_feed_watchdog() -> None:
    g = _armed_gate()
    for k in range(30):  # 300 ms of corrupted frames
        g.on_command(_cmd(3 + k % 16, ok=False), 0.03 + 0.01 * k)
        if k % 10 == 0:
            g.on_heartbeat(_hb(), 0.03 + 0.01 * k)
    assert g.state is DriverState.WATCHDOG
    assert DriverFault.CMD_REJECTED in g.faults


def test_gate_clamps_to_the_motor_rating() -> None:
    g = _armed_gate()
    g.on_command(_cmd(3, speed=75.0), 0.04)
    assert g.setpoint_rps(0.04) == tp.DRIVER_RATING_RPS == 60.0


def test_gate_per_node_arm_bit() -> None:
    g = _armed_gate(2)
    other_off = ThrusterCommand(0x100, 1, (0.0, 7.0, 0.0, 0.0), (False, True, False, False), 3, 0,
                                True)  # fmt: skip
    g.on_command(other_off, 0.04)
    assert g.state is DriverState.ARMED and g.setpoint_rps(0.04) == 7.0
    me_off = ThrusterCommand(0x100, 1, (7.0, 0.0, 7.0, 7.0), (True, False, True, True), 4, 0, True)
    g.on_command(me_off, 0.05)
    assert g.state is DriverState.DISARMED


def test_gate_fault_needs_cause_gone_and_disarm() -> None:
    g = _armed_gate()
    g.raise_fault(DriverFault.OVERCURRENT)
    assert g.state is DriverState.FAULT and g.setpoint_rps(0.03) == 0.0
    g.on_command(_cmd(3, armed=False), 0.04)
    assert g.state is DriverState.FAULT  # cause still present
    g.clear_fault(DriverFault.OVERCURRENT)
    g.on_command(_cmd(4), 0.05)
    assert g.state is DriverState.FAULT  # ARM = 1 does not leave FAULT
    g.on_command(_cmd(5, armed=False), 0.06)
    assert g.state is DriverState.DISARMED
    g.on_command(_cmd(6, speed=-4.0), 0.07)
    assert g.state is DriverState.ARMED and g.setpoint_rps(0.07) == -4.0


def test_status_validator_counts_repeats_and_jumps_as_silence() -> None:
    v = tp.StatusValidator()
    assert v.check(5)  # the first frame: nothing to compare with
    assert v.check(6) and v.check(8)  # one lost
    assert not v.check(8)  # repeated: a replay or a stuck frame
    assert not v.check(2)  # went back: re-synced on 2
    assert v.check(3)
    assert not v.check(3) and not v.check(3)  # a replayer never counts
    assert v.rejected == 4


def test_validator_rejects_out_of_range_speed_with_good_checksum() -> None:
    v = CommandValidator(1)
    v.check(_cmd(0))
    assert v.check(_cmd(1, speed=102.35)) is CommandVerdict.REJECT_CHECKSUM
    assert v.check(_cmd(1, speed=100.0)) is CommandVerdict.ACCEPT


def test_protocol_doc_can_example_matches_code(db: cantools.database.can.Database) -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    assert "frame `0x100 [14 c0 fe 28 80 fd 0f f2]`" in doc
    assert f"**{tp.PROTOCOL_VERSION}** and the DBC's\n`VERSION \"ariana-i-can-2\"`" in doc
    a, _ = ThrusterCommandEncoder(db).encode(np.array([1.0, -1.0, 2.0, -2.0, 0, 0, 0, 0]), True)
    assert a.data.hex(" ") == "14 c0 fe 28 80 fd 0f f2"


def test_heartbeat_table_is_cantools_for_every_state_and_counter(
        db: cantools.database.can.Database) -> None:  # fmt: skip
    """The encoder's precomputed frames against cantools, and the counter's roll."""
    hb = tp.TopsideHeartbeatEncoder(db, initial_counter=14)
    msg = db.get_message_by_frame_id(0x010)
    for k in range(3 * tp.COUNTER_MODULUS):
        state = list(TopsideState)[k % len(TopsideState)]
        counter = (14 + k) % tp.COUNTER_MODULUS
        data = bytearray(msg.encode({"TOP_STATE": int(state), "PROTOCOL_VERSION": 2,
                                     "COUNTER": counter, "CHECKSUM": 0}))  # fmt: skip
        data[7] = tp.command_checksum(0x010, bytes(data[:7]) + b"\0")
        frame = hb.encode(state)
        assert frame == (0x010, bytes(data)) == (0x010, hb.encode_with_cantools(state, counter))
        got = ThrusterBusDecoder(db).decode(*frame)
        assert isinstance(got, tp.TopsideHeartbeat) and got.state is state and got.checksum_ok
    for bad in (5, -1, 15):
        with pytest.raises(ValueError, match="not a valid TopsideState"):
            hb.encode(bad)  # type: ignore[arg-type]
