"""Thruster CAN protocol, version 2: typed values <-> CAN frames through cantools (sans-I/O).

Normative description: ``docs/protocol.md`` §2; the single description of every frame's bit
layout is ``config/ariana-i.dbc``. Every payload is packed and unpacked by cantools from that
file; this module adds what a DBC cannot say: the CRC-8 end-to-end checksum, the rolling
counter rules (:class:`CommandValidator`, :class:`StatusValidator`); the driver's states,
watchdogs and arming rules are :mod:`firmware_iface.driver_gate`'s.

No I/O and no clock: times are arguments (seconds, any monotonic origin).
"""

from __future__ import annotations

import enum
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import cantools
import numpy as np
import numpy.typing as npt
from cantools.database.can import Database, Message
from numba import njit
from rov_config import shipped

from firmware_iface.errors import CommandRangeError, DatabaseError, EncodeError

__all__ = [
    "ARM_SEQUENCE_CYCLES",
    "BOOT_MAX_S",
    "CMD_A_ID",
    "CMD_B_ID",
    "COMMAND_WATCHDOG_S",
    "DEFAULT_DBC_PATH",
    "DRIVER_RATING_RPS",
    "HEARTBEAT_ID",
    "HEARTBEAT_PERIOD_S",
    "HEARTBEAT_TIMEOUT_S",
    "MAX_COUNTER_STEP",
    "NUM_THRUSTERS",
    "PROTOCOL_VERSION",
    "SPEED_CMD_MAX_RPS",
    "STATUS_BASE_ID",
    "STATUS_PERIOD_S",
    "BusDecoderStats",
    "BusMessage",
    "CanFrame",
    "CommandFramePacker",
    "CommandValidator",
    "CommandVerdict",
    "DriverFault",
    "DriverState",
    "DriverStatus",
    "DriverStatusEncoder",
    "IntelLayout",
    "StatusValidator",
    "Thruster",
    "ThrusterBusDecoder",
    "ThrusterCommand",
    "ThrusterCommandEncoder",
    "TopsideHeartbeat",
    "TopsideHeartbeatEncoder",
    "TopsideState",
    "command_checksum",
    "crc8_sae_j1850",
    "load_database",
    "status_id",
]

DEFAULT_DBC_PATH = shipped("ariana-i.dbc")  # config/ariana-i.dbc, shipped as package data

PROTOCOL_VERSION = 2  # TOPSIDE_HEARTBEAT.PROTOCOL_VERSION (docs/protocol.md §2.7)
NUM_THRUSTERS = 8
HEARTBEAT_ID = 0x010  # TOPSIDE_HEARTBEAT, 10 Hz
CMD_A_ID = 0x100  # THR_CMD_A, thrusters 1..4, every control cycle (nominal 200 Hz)
CMD_B_ID = 0x101  # THR_CMD_B, thrusters 5..8, same cycle, right after THR_CMD_A
STATUS_BASE_ID = 0x180  # THR_STATUS_n = 0x180 + n, n = 1..8, 20 Hz
HEARTBEAT_PERIOD_S = 0.100  # s, TOPSIDE_HEARTBEAT period (±1 ms)
STATUS_PERIOD_S = 0.050  # s, THR_STATUS_n period
COMMAND_WATCHDOG_S = 0.250  # s without a valid armed command before a driver stops its motor
HEARTBEAT_TIMEOUT_S = 0.350  # s without a good heartbeat before an armed driver stops (2 lost)
BOOT_MAX_S = 0.200  # s, longest a driver stays in BOOT after a reset (status sent meanwhile)
ARM_SEQUENCE_CYCLES = 2  # disarmed cycles the topside sends a driver before ARM = 1 (§2.6)
DRIVER_RATING_RPS = 60.0  # rev/s (3600 rpm): the motors' rating, drivers clamp set-points to it
MAX_COUNTER_STEP = 3  # largest accepted counter advance (mod 16): up to 2 lost frames
SPEED_CMD_MAX_RPS = 100.0  # rev/s, THR_CMD_x.Tn_SPEED_CMD range in the DBC (raw ±2000)
COUNTER_MODULUS = 16  # 4-bit rolling counters


class Thruster(enum.IntEnum):
    """Node ids of the eight thruster drivers (= index + 1 in the speed vector)."""

    T1_SURGE_PORT = 1
    T2_SURGE_STARBOARD = 2
    T3_SWAY_FORE = 3
    T4_SWAY_AFT = 4
    T5_VERTICAL_FORE_PORT = 5
    T6_VERTICAL_FORE_STARBOARD = 6
    T7_VERTICAL_AFT_PORT = 7
    T8_VERTICAL_AFT_STARBOARD = 8


class TopsideState(enum.IntEnum):
    """TOPSIDE_HEARTBEAT.TOP_STATE (5..15 are invalid: a driver treats them as ESTOP)."""

    BOOT = 0  # the topside is starting: drivers do not run
    STANDBY = 1  # the topside is not commanding motion: drivers do not run (an armed one trips)
    ACTIVE = 2  # the topside commands the thrusters: the only state a driver runs in
    FAULT = 3  # the topside has a fault: drivers stop and latch, as for ESTOP
    ESTOP = 4  # every driver stops and latches, as for a watchdog trip


class DriverState(enum.IntEnum):
    """THR_STATUS_n.DRV_STATE."""

    BOOT = 0  # from a reset until ready (≤ BOOT_MAX_S): motor off, commands ignored
    DISARMED = 1
    ARMED = 2
    WATCHDOG = 3  # stopped by a watchdog (command, heartbeat) or a stop heartbeat; latched
    FAULT = 4  # stopped by a driver fault


class DriverFault(enum.Flag):
    """THR_STATUS_n.FLT_* bits (bit = position in the fault byte, data byte 6)."""

    NONE = 0
    OVERCURRENT = 1 << 0
    OVERVOLTAGE = 1 << 1
    UNDERVOLTAGE = 1 << 2
    OVERTEMPERATURE = 1 << 3
    STALL = 1 << 4
    WATCHDOG = 1 << 5
    CMD_REJECTED = 1 << 6
    HARDWARE = 1 << 7


_TOP_STATES = frozenset(int(s) for s in TopsideState)

_FAULT_SIGNALS: tuple[tuple[str, DriverFault], ...] = tuple(
    (f"FLT_{f.name}", f) for f in DriverFault if f.name and f is not DriverFault.NONE
)


class CanFrame(NamedTuple):
    """One classic CAN frame: 11-bit identifier and 8 data bytes."""

    arbitration_id: int
    data: bytes


class DriverStatus(NamedTuple):
    """THR_STATUS_n, decoded. Units: rev/s, A, V, °C. (Immutable; a NamedTuple, not a
    frozen dataclass: made for every status a driver sends, and a frozen dataclass's
    ``__init__`` sets each field through ``object.__setattr__``, 1.5 vs 0.4 µs.)"""

    node: int
    speed_rps: float
    current_A: float
    voltage_V: float
    temperature_C: float
    faults: DriverFault
    state: DriverState
    counter: int


class ThrusterCommand(NamedTuple):
    """THR_CMD_A or THR_CMD_B, decoded. ``speeds_rps`` and ``arm`` (the per-node ARM bits,
    protocol version 2) are for nodes first_node..first_node+3. (A NamedTuple, as
    :class:`DriverStatus`: every driver decodes two a cycle.)"""

    arbitration_id: int
    first_node: int
    speeds_rps: tuple[float, float, float, float]
    arm: tuple[bool, bool, bool, bool]
    counter: int
    checksum: int
    checksum_ok: bool

    @property
    def armed(self) -> bool:
        """Some node of this frame is armed (``not armed``: every node is disarmed)."""
        return any(self.arm)

    def _k(self, node: int) -> int:
        k = node - self.first_node
        if not 0 <= k < 4:
            raise ValueError(f"frame 0x{self.arbitration_id:03X} does not carry node {node}")
        return k

    def speed_for(self, node: int) -> float:
        """Commanded speed of ``node`` (rev/s); ValueError if this frame does not carry it."""
        return self.speeds_rps[self._k(node)]

    def arm_for(self, node: int) -> bool:
        """ARM bit of ``node``; ValueError if this frame does not carry it."""
        return self.arm[self._k(node)]


@dataclass(frozen=True, slots=True)
class TopsideHeartbeat:
    """TOPSIDE_HEARTBEAT, decoded. ``state`` is None for the invalid values 5..15
    (``state_raw`` holds the value)."""

    state: TopsideState | None
    protocol_version: int
    counter: int
    checksum: int
    checksum_ok: bool
    state_raw: int = -1

    @property
    def lets_drivers_run(self) -> bool:
        """ACTIVE with this protocol's version: the only heartbeat a driver runs under."""
        return self.state is TopsideState.ACTIVE and self.protocol_version == PROTOCOL_VERSION

    @property
    def stops_drivers(self) -> bool:
        """ESTOP, BOOT, FAULT, an invalid state or another version: every driver stops and
        latches (STANDBY stops only an armed driver)."""
        return self.protocol_version != PROTOCOL_VERSION or self.state not in (
            TopsideState.STANDBY, TopsideState.ACTIVE)


BusMessage = DriverStatus | ThrusterCommand | TopsideHeartbeat


def status_id(node: int) -> int:
    """Arbitration id of THR_STATUS_n for node 1..8."""
    if not 1 <= node <= NUM_THRUSTERS:
        raise ValueError(f"node {node} not in 1..{NUM_THRUSTERS}")
    return STATUS_BASE_ID + node


# --------------------------------------------------------------------------------------------
# Checksum
# --------------------------------------------------------------------------------------------


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table(0x1D)


def crc8_sae_j1850(data: bytes | Sequence[int]) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, no reflection, xorout 0xFF.

    ``crc8_sae_j1850(b"123456789") == 0x4B``.
    """
    crc = 0xFF
    table = _CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def command_checksum(arbitration_id: int, data: bytes) -> int:
    """CHECKSUM of a topside frame: CRC-8/SAE-J1850 over id_lo, id_hi, data[0..6].

    Folding the identifier in makes a THR_CMD_A payload invalid under id THR_CMD_B.
    """
    crc = 0xFF
    table = _CRC8_TABLE
    crc = table[crc ^ (arbitration_id & 0xFF)]
    crc = table[crc ^ ((arbitration_id >> 8) & 0xFF)]
    for b in data[:7]:
        crc = table[crc ^ b]
    return crc ^ 0xFF


# --------------------------------------------------------------------------------------------
# Database
# --------------------------------------------------------------------------------------------

_SPEED_SIGNALS = {
    CMD_A_ID: tuple(f"T{n}_SPEED_CMD" for n in range(1, 5)),
    CMD_B_ID: tuple(f"T{n}_SPEED_CMD" for n in range(5, 9)),
}
_ARM_SIGNALS = {
    CMD_A_ID: tuple(f"T{n}_ARM" for n in range(1, 5)),
    CMD_B_ID: tuple(f"T{n}_ARM" for n in range(5, 9)),
}
_STATUS_SIGNALS = (
    "SPEED", "CURRENT", "VOLTAGE", "TEMPERATURE", "DRV_STATE", "COUNTER",
    *(s for s, _ in _FAULT_SIGNALS),
)
EXPECTED_SIGNALS: dict[int, frozenset[str]] = {
    HEARTBEAT_ID: frozenset({"TOP_STATE", "PROTOCOL_VERSION", "COUNTER", "CHECKSUM"}),
    CMD_A_ID: frozenset({*_SPEED_SIGNALS[CMD_A_ID], *_ARM_SIGNALS[CMD_A_ID], "COUNTER",
                         "CHECKSUM"}),
    CMD_B_ID: frozenset({*_SPEED_SIGNALS[CMD_B_ID], *_ARM_SIGNALS[CMD_B_ID], "COUNTER",
                         "CHECKSUM"}),
    **{STATUS_BASE_ID + n: frozenset(_STATUS_SIGNALS) for n in range(1, NUM_THRUSTERS + 1)},
}


def load_database(path: str | Path | None = None) -> Database:
    """Load and check the CAN database (default: the shipped ``config/ariana-i.dbc``).

    Raises :class:`DatabaseError` if a frame this package relies on is missing, is not an
    8-byte standard-id frame, lacks a signal, or puts CHECKSUM anywhere but data byte 7.
    """
    p = Path(path) if path is not None else DEFAULT_DBC_PATH
    try:
        db = cantools.database.load_file(str(p), strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise DatabaseError(f"cannot load CAN database {p}: {exc}") from exc
    if not isinstance(db, Database):
        raise DatabaseError(f"{p} is not a CAN database")
    for frame_id, names in EXPECTED_SIGNALS.items():
        try:
            msg = db.get_message_by_frame_id(frame_id)
        except KeyError:
            raise DatabaseError(f"{p}: no frame 0x{frame_id:03X}") from None
        if msg.is_extended_frame or msg.length != 8:
            raise DatabaseError(f"{p}: {msg.name} must be a standard-id frame of 8 bytes")
        have = {s.name for s in msg.signals}
        if not names <= have:
            raise DatabaseError(f"{p}: {msg.name} lacks signals {sorted(names - have)}")
        if "CHECKSUM" in names:
            sig = msg.get_signal_by_name("CHECKSUM")
            if (sig.start, sig.length, sig.byte_order) != (56, 8, "little_endian"):
                raise DatabaseError(f"{p}: {msg.name}.CHECKSUM must be data byte 7")
    return db


def _encode(msg: Message, values: dict[str, Any]) -> bytes:
    # strict=False: every value was range-checked by the caller against this same DBC;
    # cantools still scales and rounds. Reserved bits are sent as 0 (padding=False).
    return msg.encode(values, scaling=True, padding=False, strict=False)


def _with_checksum(msg: Message, values: dict[str, Any]) -> bytes:
    """Encode with cantools, then fill CHECKSUM, the CRC over the id and bytes 0-6.

    :func:`load_database` guarantees CHECKSUM is data byte 7 (start bit 56, 8 bits, Intel),
    so the CRC is that byte: writing it equals encoding again with CHECKSUM set (the golden
    frames test both), at half the cost on the hot path.
    """
    values["CHECKSUM"] = 0
    data = bytearray(_encode(msg, values))
    crc = command_checksum(msg.frame_id, bytes(data))
    values["CHECKSUM"] = crc
    data[7] = crc
    return bytes(data)


# --------------------------------------------------------------------------------------------
# Topside encoders
# --------------------------------------------------------------------------------------------


class IntelLayout:
    """One frame's signals as (name, start bit, length, signed, scale, offset), read from the
    DBC once: the payload is one 64-bit little-endian word, each signal its bit field.

    Only little-endian (Intel) integer signals are supported; :func:`load_database` frames
    are all of that kind (a DBC with another kind is refused with :class:`DatabaseError`).
    The conversions are cantools' own, so packing and unpacking give cantools' bytes and
    values (``tests/firmware/test_command_packer.py`` checks both over random frames).
    """

    __slots__ = ("fields", "frame_id", "index", "length_bytes", "name")

    def __init__(self, msg: Message) -> None:
        self.frame_id = int(msg.frame_id)
        self.name = msg.name
        self.length_bytes = int(msg.length)
        fields: list[tuple[str, int, int, bool, float, float, bool]] = []
        for sig in msg.signals:
            if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer \
                    or sig.multiplexer_ids:
                raise DatabaseError(f"{msg.name}.{sig.name}: the precompiled codec packs "
                                    "little-endian integer signals only")
            scale, offset = sig.scale, sig.offset
            # cantools: an integer scale and offset keep integer values (LinearIntegerConversion)
            integer = isinstance(scale, int) and isinstance(offset, int)
            fields.append((sig.name, int(sig.start), int(sig.length), bool(sig.is_signed),
                           scale, offset, integer))
        self.fields = tuple(fields)
        self.index = {f[0]: i for i, f in enumerate(fields)}

    def raw(self, name: str, value: float) -> int:
        """cantools' scaled → raw conversion of one signal (an int, not yet masked)."""
        _, _, _, _, scale, offset, integer = self.fields[self.index[name]]
        if integer:
            q, r = divmod(value - offset, scale)
            return round(q if r == 0 else (value - offset) / scale)
        return round((value - offset) / scale)

    def unpack(self, word: int) -> dict[str, float]:
        """Every signal of the 64-bit payload ``word`` (as cantools decodes with scaling)."""
        out: dict[str, float] = {}
        for name, start, length, signed, scale, offset, _ in self.fields:
            raw = (word >> start) & ((1 << length) - 1)
            if signed and raw >> (length - 1):
                raw -= 1 << length
            out[name] = raw * scale + offset
        return out


@njit(cache=True)
def _pack_nb(speeds: npt.NDArray[np.float64], arms: npt.NDArray[np.bool_], counter: int,
             lim: float, sp_start: npt.NDArray[np.int64], sp_mask: npt.NDArray[np.int64],
             sp_scale: npt.NDArray[np.float64], arm_bit: npt.NDArray[np.int64],
             c_start: npt.NDArray[np.int64], c_mask: npt.NDArray[np.int64],
             crc0: npt.NDArray[np.int64], table: npt.NDArray[np.int64],
             out: npt.NDArray[np.uint8]) -> int:  # fmt: skip
    """:meth:`CommandFramePacker.pack` compiled, the range check first: −1, or the index of
    the first speed outside ±``lim`` (or NaN; nothing is packed then). The speeds are
    rounded half to even, as Python's ``round`` (and cantools) round."""
    for i in range(speeds.shape[0]):
        v = speeds[i]
        if not (-lim <= v <= lim):
            return i
    for k in range(2):
        word = (np.int64(counter) & c_mask[k]) << c_start[k]
        for j in range(4):
            n = 4 * k + j
            if arms[n]:
                r = np.int64(np.rint(speeds[n] / sp_scale[n]))
                word |= (r & sp_mask[n]) << sp_start[n]
                word |= np.int64(1) << arm_bit[n]
        crc = crc0[k]
        for b in range(7):
            byte = (word >> (8 * b)) & 0xFF
            out[k, b] = byte
            crc = table[crc ^ byte]
        out[k, 7] = crc ^ 0xFF
    return -1


# the packer's integer layout as one array (:attr:`CommandFramePacker.layout_i`): each
# field's offset in it (speed start bits and masks, ARM bits: 8 each, by node 1..8;
# COUNTER start bits and masks, the CRC state after the identifier: 2 each, by frame; the
# CRC-8 table: 256)
_L_SP_START, _L_SP_MASK, _L_ARM_BIT = 0, 8, 16
_L_C_START, _L_C_MASK, _L_CRC0, _L_TABLE = 24, 26, 28, 30
_L_SIZE = 30 + 256


# one signature, compiled (or loaded) at import: another dtype or a strided or read-only
# array is refused (TypeError) rather than compiled again inside the control loop
@njit("int64(float64[::1], boolean[::1], boolean, int64, float64, int64[::1], float64[::1], "
      "uint8[:, ::1], float64[::1], boolean[::1])", cache=True)
def _pack_masked_nb(speeds: npt.NDArray[np.float64], arm_cmd: npt.NDArray[np.bool_],
                    armed: bool, counter: int, lim: float, lay: npt.NDArray[np.int64],
                    sp_scale: npt.NDArray[np.float64], out: npt.NDArray[np.uint8],
                    sent: npt.NDArray[np.float64], arms: npt.NDArray[np.bool_]) -> int:  # fmt: skip
    """The loop's command in one compiled call: ``arms`` = ``arm_cmd`` while ``armed``
    (else all 0), ``sent`` = ``speeds`` × ``arms`` (IEEE: what numpy's multiply by the
    bools gives), then :func:`_pack_nb` of ``sent`` into ``out``. Returns its code, or −2
    (nothing written) unless all four vectors have 8 elements."""
    n = NUM_THRUSTERS
    if speeds.shape[0] != n or arm_cmd.shape[0] != n or sent.shape[0] != n or arms.shape[0] != n:
        return -2
    for i in range(n):
        a = armed and arm_cmd[i]
        arms[i] = a
        sent[i] = speeds[i] * (1.0 if a else 0.0)
    return _pack_nb(sent, arms, counter, lim, lay[_L_SP_START:_L_SP_START + 8],
                    lay[_L_SP_MASK:_L_SP_MASK + 8], sp_scale, lay[_L_ARM_BIT:_L_ARM_BIT + 8],
                    lay[_L_C_START:_L_C_START + 2], lay[_L_C_MASK:_L_C_MASK + 2],
                    lay[_L_CRC0:_L_CRC0 + 2], lay[_L_TABLE:_L_SIZE], out)  # fmt: skip


class CommandFramePacker:
    """THR_CMD_A and THR_CMD_B packed by a codec precompiled from the DBC at start-up.

    For each frame the speed, ARM and COUNTER fields' bit positions, widths and scales are
    read from ``config/ariana-i.dbc`` once (:class:`IntelLayout`); :meth:`pack` then builds
    each payload as one integer (scaled, rounded as cantools rounds, masked, shifted) and
    appends the CRC-8 (§2.4), whose state after the identifier bytes is precomputed. The
    constructor checks the packer against cantools on a few commands and refuses a DBC it
    cannot reproduce (:class:`DatabaseError`), so a changed DBC can never put other bytes
    on the wire than cantools would.
    """

    def __init__(self, db: Database) -> None:
        self._frames: list[tuple[int, int, tuple[tuple[int, int, float], ...],
                                 tuple[int, ...], int, int]] = []
        for frame_id in (CMD_A_ID, CMD_B_ID):
            msg = db.get_message_by_frame_id(frame_id)
            lay = IntelLayout(msg)
            speeds = []
            for name in _SPEED_SIGNALS[frame_id]:
                _, start, length, _, scale, offset, integer = lay.fields[lay.index[name]]
                if offset != 0 or integer:
                    raise DatabaseError(f"{msg.name}.{name}: a speed needs a float scale "
                                        "and offset 0 for the precompiled packer")
                speeds.append((start, (1 << length) - 1, float(scale)))
            arms = []
            for name in _ARM_SIGNALS[frame_id]:
                _, start, length, _, scale, offset, _ = lay.fields[lay.index[name]]
                if (length, scale, offset) != (1, 1, 0):
                    raise DatabaseError(f"{msg.name}.{name}: an ARM bit must be 1 bit")
                arms.append(start)
            _, c_start, c_len, _, c_scale, c_off, _ = lay.fields[lay.index["COUNTER"]]
            if (c_scale, c_off) != (1, 0) or c_len != 4:
                raise DatabaseError(f"{msg.name}.COUNTER must be a raw 4-bit field")
            crc = 0xFF
            crc = _CRC8_TABLE[crc ^ (frame_id & 0xFF)]
            crc = _CRC8_TABLE[crc ^ ((frame_id >> 8) & 0xFF)]
            self._frames.append((frame_id, crc, tuple(speeds), tuple(arms), c_start,
                                 (1 << c_len) - 1))
        fr = self._frames
        # the layout as the compiled packer's arrays (speeds and ARM bits by node 1..8)
        self._layout = (
            np.array([sp[0] for f in fr for sp in f[2]], dtype=np.int64),
            np.array([sp[1] for f in fr for sp in f[2]], dtype=np.int64),
            np.array([sp[2] for f in fr for sp in f[2]], dtype=np.float64),
            np.array([b for f in fr for b in f[3]], dtype=np.int64),
            np.array([f[4] for f in fr], dtype=np.int64),
            np.array([f[5] for f in fr], dtype=np.int64),
            np.array([f[1] for f in fr], dtype=np.int64),
            np.array(_CRC8_TABLE, dtype=np.int64),
        )
        li = self._layout
        #: the integer layout in one array (the ``_L_*`` offsets), for :func:`_pack_masked_nb`
        self.layout_i = np.concatenate([li[0], li[1], li[3], li[4], li[5], li[6], li[7]])
        assert self.layout_i.shape == (_L_SIZE,)
        self._out = np.zeros((2, 8), dtype=np.uint8)
        self._self_test(db)

    def pack(self, speeds: npt.ArrayLike, arms: npt.ArrayLike, counter: int) -> tuple[bytes, bytes]:
        """The payloads of THR_CMD_A (nodes 1-4) and THR_CMD_B (5-8): ``speeds`` (rev/s,
        eight, within the DBC's range: the encoder checks it), ``arms`` (eight ARM bits; a
        disarmed node's speed is sent as 0), ``counter`` (0..15). Other bits are 0
        (cantools' padding=False). A speed that is not finite raises CommandRangeError."""
        sp = np.ascontiguousarray(speeds, dtype=np.float64)
        # finite speeds only: the largest float is the bound (±inf and NaN fail it)
        bad = self.pack_checked(sp, np.ascontiguousarray(arms, dtype=np.bool_), counter,
                                sys.float_info.max)  # fmt: skip
        if bad >= 0:
            raise CommandRangeError(f"T{bad + 1} speed {float(sp[bad])!r} rev/s is not finite")
        return self.payloads()

    def pack_checked(self, speeds: npt.NDArray[np.float64], arms: npt.NDArray[np.bool_],
                     counter: int, limit_rps: float) -> int:
        """:meth:`pack` into the packer's buffer (:meth:`payloads`) in one compiled call, the
        speeds (float64, (8,)) checked against ±``limit_rps`` first: −1, or the index of the
        first bad speed (nothing packed)."""
        return int(_pack_nb(speeds, arms, counter, limit_rps, *self._layout, self._out))

    def pack_masked(self, speeds: npt.NDArray[np.float64], arm_cmd: npt.NDArray[np.bool_],
                    armed: bool, counter: int, limit_rps: float, sent: npt.NDArray[np.float64],
                    arms: npt.NDArray[np.bool_]) -> int:  # fmt: skip
        """:meth:`pack_checked` of the speeds × ARM (the ARM bits ``arm_cmd`` while ``armed``,
        written to ``arms``; the speeds sent to ``sent``), in one compiled call
        (:func:`_pack_masked_nb`): −1, the index of the first bad speed, or −2 for a vector
        that is not (8,)."""
        return int(_pack_masked_nb(speeds, arm_cmd, armed, counter, limit_rps, self.layout_i,
                                   self._layout[2], self._out, sent, arms))  # fmt: skip

    def payloads(self) -> tuple[bytes, bytes]:
        """The two payloads the last successful :meth:`pack_checked` or :meth:`pack_masked`
        built."""
        out = self._out
        return out[0].tobytes(), out[1].tobytes()

    def _self_test(self, db: Database) -> None:
        """The packer against cantools on a fixed set of commands (at start-up, ~1 ms)."""
        msgs = [db.get_message_by_frame_id(i) for i in (CMD_A_ID, CMD_B_ID)]
        cases = (
            ([0.0] * 8, [False] * 8, 0),
            ([1.0, -1.0, 2.0, -2.0, 0.05, -0.05, 99.95, -100.0], [True] * 8, 15),
            ([12.34, -56.78, 0.025, -0.075, 33.3, 0.0, -7.5, 50.0],
             [True, False, True, True, False, True, True, False], 7),
        )
        sent, arms_out = np.zeros(NUM_THRUSTERS), np.zeros(NUM_THRUSTERS, dtype=np.bool_)
        for speeds, arms, counter in cases:
            got = self.pack(speeds, arms, counter)
            # and the loop's masked packer, armed and disarmed, into a spoiled buffer
            for armed in (True, False):
                self._out[:] = 0xA5
                sent[:] = np.nan
                code = self.pack_masked(np.array(speeds), np.array(arms), armed, counter,
                                        sys.float_info.max, sent, arms_out)  # fmt: skip
                want_arms = [armed and a for a in arms]
                want = got if armed else self.pack(speeds, [False] * 8, counter)
                if (code != -1 or self.payloads() != want or arms_out.tolist() != want_arms
                        or sent.tolist() != [v if a else 0.0 for v, a in zip(speeds, want_arms,
                                                                            strict=True)]):
                    raise DatabaseError("the masked command packer disagrees with the packer")
            for k, msg in enumerate(msgs):
                values: dict[str, Any] = {"COUNTER": counter, "CHECKSUM": 0}
                for j, name in enumerate(_SPEED_SIGNALS[msg.frame_id]):
                    on = arms[4 * k + j]
                    values[name] = speeds[4 * k + j] if on else 0.0
                    values[_ARM_SIGNALS[msg.frame_id][j]] = 1 if on else 0
                if got[k] != _with_checksum(msg, values):
                    raise DatabaseError(f"{msg.name}: the precompiled packer disagrees with "
                                        "cantools on this DBC")


class ThrusterCommandEncoder:
    """Builds the two propeller-speed command frames of one control cycle.

    ``encode(speeds_rps, armed)`` takes the eight speeds in rev/s (index i = thruster i+1),
    refuses NaN/inf/out-of-range/mis-shaped input with :class:`CommandRangeError` (nothing
    is encoded then, and the counter does not advance), and returns
    ``[CanFrame(0x100, ...), CanFrame(0x101, ...)]`` sharing one rolling counter value that
    advances by 1 (mod 16) per call. ``armed`` is one flag for all eight nodes or eight
    flags (the per-node ARM bits); a disarmed node's speed is validated but sent as 0 rev/s.
    :meth:`encode_payloads` is the same without the frame objects (the loop's path). The
    bytes come from :class:`CommandFramePacker`, equal to cantools' for this DBC.
    """

    def __init__(
        self,
        db: Database | None = None,
        *,
        max_speed_rps: float | None = None,
        initial_counter: int = 0,
    ) -> None:
        """``max_speed_rps`` (rev/s) tightens the DBC signal range (±100 rev/s) if given."""
        self._db = db if db is not None else load_database()
        self._msgs = [self._db.get_message_by_frame_id(i) for i in (CMD_A_ID, CMD_B_ID)]
        sig = self._msgs[0].get_signal_by_name(_SPEED_SIGNALS[CMD_A_ID][0])
        dbc_max = min(abs(float(sig.minimum or 0.0)), abs(float(sig.maximum or 0.0)))
        if max_speed_rps is None:
            max_speed_rps = dbc_max
        if not 0.0 < max_speed_rps <= dbc_max:
            raise ValueError(f"max_speed_rps {max_speed_rps} rev/s not in (0, {dbc_max}]")
        self.max_speed_rps = float(max_speed_rps)
        self._counter = int(initial_counter) % COUNTER_MODULUS
        self.packer = CommandFramePacker(self._db)
        self._all_on = np.ones(NUM_THRUSTERS, dtype=np.bool_)
        self._all_off = np.zeros(NUM_THRUSTERS, dtype=np.bool_)

    @property
    def counter(self) -> int:
        """Counter value the next :meth:`encode` call will put on the bus (0..15)."""
        return self._counter

    @counter.setter
    def counter(self, value: int) -> None:
        self._counter = int(value) % COUNTER_MODULUS

    def encode(self, speeds_rps: npt.ArrayLike, armed: bool | npt.ArrayLike) -> list[CanFrame]:
        """Two command frames for one control cycle (see the class docstring)."""
        a, b = self.encode_payloads(speeds_rps, armed)
        return [CanFrame(CMD_A_ID, a), CanFrame(CMD_B_ID, b)]

    def encode_payloads(self, speeds_rps: npt.ArrayLike,
                        armed: bool | npt.ArrayLike) -> tuple[bytes, bytes]:
        """The payloads of THR_CMD_A and THR_CMD_B (checked as :meth:`encode` checks)."""
        arr = np.ascontiguousarray(speeds_rps, dtype=np.float64)
        if arr.shape != (NUM_THRUSTERS,):
            raise CommandRangeError(f"speeds_rps must have shape (8,), got {arr.shape}")
        if armed is True or armed is False or isinstance(armed, np.bool_):
            arms = self._all_on if armed else self._all_off
        else:
            arms = np.ascontiguousarray(armed, dtype=np.bool_)
            if arms.shape != (NUM_THRUSTERS,):
                self._refuse(arr.tolist())  # the speeds first, as they are checked first
                raise CommandRangeError(f"armed must be one flag or 8, got {arms.size}")
        counter = self._counter
        if self.packer.pack_checked(arr, arms, counter, self.max_speed_rps) >= 0:
            self._refuse(arr.tolist())  # also NaN: nothing was packed
        self._counter = (counter + 1) % COUNTER_MODULUS
        return self.packer.payloads()

    def encode_masked(self, speeds_rps: npt.NDArray[np.float64], arm_cmd: npt.NDArray[np.bool_],
                      armed: bool, sent: npt.NDArray[np.float64],
                      arms: npt.NDArray[np.bool_]) -> tuple[bytes, bytes]:  # fmt: skip
        """The control loop's :meth:`encode_payloads`, in one compiled call: the ARM bits
        ``arm_cmd`` while ``armed`` (else all 0) into ``arms``, the speeds sent (rev/s,
        ``speeds_rps`` × ARM: a disarmed node's 0) into ``sent``, then the same payloads
        and checks as ``encode_payloads(sent, arms)``. Every array is the caller's own,
        preallocated: float64 or bool, shape (8,), contiguous and writable (another dtype
        or layout raises TypeError: the kernel has one signature, compiled at import)."""
        packer = self.packer
        counter = self._counter
        code = packer.pack_masked(speeds_rps, arm_cmd, armed, counter, self.max_speed_rps,
                                  sent, arms)  # fmt: skip
        if code != -1:
            if code == -2:
                raise CommandRangeError("speeds, ARM bits and their outputs must have shape "
                                        f"({NUM_THRUSTERS},), got {speeds_rps.shape}, "
                                        f"{arm_cmd.shape}, {sent.shape}, {arms.shape}")
            self._refuse(sent.tolist())  # also NaN: nothing was packed
        self._counter = (counter + 1) % COUNTER_MODULUS
        return packer.payloads()

    def _refuse(self, speeds: list[float]) -> None:
        """Raise CommandRangeError for the first speed outside ±max_speed_rps (or NaN)."""
        lim = self.max_speed_rps
        for i, v in enumerate(speeds):
            if not -lim <= v <= lim:
                what = "is not finite" if not math.isfinite(v) else f"exceeds ±{lim:g} rev/s"
                raise CommandRangeError(f"T{i + 1} speed {v!r} rev/s {what}")


class TopsideHeartbeatEncoder:
    """Builds TOPSIDE_HEARTBEAT frames (10 Hz), rolling counter advanced per call.

    A heartbeat has 5 states × 16 counters: every frame is encoded once, by cantools, when
    the encoder is made (≈ 2 ms), and :meth:`encode` looks its frame up (a cantools encode
    is ≈ 5 µs hot, several times that in the cycle, every 20th cycle).
    :meth:`encode_with_cantools` is the encoding itself (a test checks the table against
    it)."""

    def __init__(self, db: Database | None = None, *, initial_counter: int = 0) -> None:
        self._msg = (db if db is not None else load_database()).get_message_by_frame_id(
            HEARTBEAT_ID
        )
        self._counter = int(initial_counter) % COUNTER_MODULUS
        # _frames[state][counter] (the states are 0..4)
        assert [int(s) for s in TopsideState] == list(range(len(TopsideState)))
        self._frames = [[CanFrame(HEARTBEAT_ID, self.encode_with_cantools(state, c))
                         for c in range(COUNTER_MODULUS)] for state in TopsideState]  # fmt: skip

    def encode_with_cantools(self, state: TopsideState, counter: int) -> bytes:
        """The payload of the heartbeat ``state``/``counter``, encoded through the DBC."""
        values: dict[str, Any] = {
            "TOP_STATE": int(TopsideState(state)),
            "PROTOCOL_VERSION": PROTOCOL_VERSION,
            "COUNTER": int(counter),
        }
        return _with_checksum(self._msg, values)

    def encode(self, state: TopsideState) -> CanFrame:
        """One heartbeat frame carrying ``state`` (ValueError for a value that is none)."""
        i = int(state)
        if not 0 <= i < len(self._frames):
            TopsideState(i)  # raises the enum's ValueError
        frame = self._frames[i][self._counter]
        self._counter = (self._counter + 1) % COUNTER_MODULUS
        return frame


#: :func:`_pack_status_nb`'s integer layout (:attr:`DriverStatusEncoder.layout_i`): the four
#: measurements' start bits, masks and cantools' integer-scale flag, the eight fault
#: flags' values and start bits, DRV_STATE's and COUNTER's start and mask
_S_START, _S_MASK, _S_INT, _S_FFLAG, _S_FSTART, _S_STATE, _S_COUNTER = 0, 4, 8, 12, 20, 28, 30
_S_SIZE_I = 32
#: and its float layout: the measurements' scales, offsets, and their ranges' ends
_S_SCALE, _S_OFFSET, _S_LO, _S_HI = 0, 4, 8, 12
_S_SIZE_F = 16


@njit("uint64(float64, float64, float64, float64, int64, int64, int64, int64[::1], "
      "float64[::1])", cache=True)  # fmt: skip
def _pack_status_nb(speed: float, current: float, voltage: float, temperature: float,
                    faults: int, state: int, counter: int, li: npt.NDArray[np.int64],
                    lf: npt.NDArray[np.float64]) -> np.uint64:  # fmt: skip
    """One THR_STATUS_n payload (a little-endian uint64) by the precompiled layout (``li``,
    ``lf``): each measurement saturated to its range, then cantools' scaled → raw
    conversion (:meth:`IntelLayout.raw`: rounded half to even, the integer-scale case
    through ``divmod``). The measurements must be finite (the caller checks)."""
    word = np.uint64(0)
    for k in range(4):
        v = (speed, current, voltage, temperature)[k]
        v = min(max(v, lf[_S_LO + k]), lf[_S_HI + k])
        scale = lf[_S_SCALE + k]
        offset = lf[_S_OFFSET + k]
        if li[_S_INT + k]:
            q, r = divmod(v - offset, scale)
            raw = round(q if r == 0 else (v - offset) / scale)
        else:
            raw = round((v - offset) / scale)
        word |= np.uint64(raw & li[_S_MASK + k]) << np.uint64(li[_S_START + k])
    for k in range(8):
        if faults & li[_S_FFLAG + k]:
            word |= np.uint64(1) << np.uint64(li[_S_FSTART + k])
    word |= np.uint64(state & li[_S_STATE + 1]) << np.uint64(li[_S_STATE])
    word |= (np.uint64((counter % COUNTER_MODULUS) & li[_S_COUNTER + 1])
             << np.uint64(li[_S_COUNTER]))  # fmt: skip
    return word


class DriverStatusEncoder:
    """Builds THR_STATUS_n frames, as a driver does (used by the simulator's driver emulation).

    Measurements outside a signal's range saturate to the range, like the firmware; NaN/inf
    raise :class:`EncodeError`.
    """

    def __init__(self, db: Database | None = None) -> None:
        self._db = db if db is not None else load_database()
        self._msgs = {n: self._db.get_message_by_frame_id(status_id(n))
                      for n in range(1, NUM_THRUSTERS + 1)}
        m = self._msgs[1]
        self._limits = {
            name: (float(m.get_signal_by_name(name).minimum or 0.0),
                   float(m.get_signal_by_name(name).maximum or 0.0))
            for name in ("SPEED", "CURRENT", "VOLTAGE", "TEMPERATURE")
        }
        # the precompiled layout of each node's frame (IntelLayout: cantools' conversions)
        self._layouts: dict[int, tuple[int, IntelLayout, dict[str, tuple[int, int]],
                                       tuple[tuple[int, int], ...]]] = {}
        for n, msg in self._msgs.items():
            lay = IntelLayout(msg)
            pos = {f[0]: (f[1], (1 << f[2]) - 1) for f in lay.fields}
            bits = tuple((pos[sig][0], flag.value) for sig, flag in _FAULT_SIGNALS)
            self._layouts[n] = (int(msg.frame_id), lay, pos, bits)
        #: each node's layout for :func:`_pack_status_nb` (integer, float)
        self.layouts_nb: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]] = {}
        names = ("SPEED", "CURRENT", "VOLTAGE", "TEMPERATURE")
        for n, (_fid, lay, pos, bits) in self._layouts.items():
            li = np.zeros(_S_SIZE_I, dtype=np.int64)
            lf = np.zeros(_S_SIZE_F)
            for k, name in enumerate(names):
                _, _, _, _, scale, offset, integer = lay.fields[lay.index[name]]
                li[_S_START + k], li[_S_MASK + k] = pos[name]
                li[_S_INT + k] = int(bool(integer))
                lf[_S_SCALE + k], lf[_S_OFFSET + k] = scale, offset
                lf[_S_LO + k], lf[_S_HI + k] = self._limits[name]
            if len(bits) != 8:
                raise DatabaseError(f"THR_STATUS_{n}: {len(bits)} fault bits, not 8")
            for k, (start, flag) in enumerate(bits):
                li[_S_FFLAG + k], li[_S_FSTART + k] = flag, start
            li[_S_STATE], li[_S_STATE + 1] = pos["DRV_STATE"]
            li[_S_COUNTER], li[_S_COUNTER + 1] = pos["COUNTER"]
            self.layouts_nb[n] = (li, lf)
        self._self_test()

    def encode(self, status: DriverStatus) -> CanFrame:
        """The THR_STATUS_n frame of ``status.node``, packed by the precompiled layout
        (:func:`_pack_status_nb`: the same bytes as :meth:`encode_cantools`, checked at
        start-up and by the tests)."""
        entry = self._layouts.get(status.node)
        if entry is None:
            raise EncodeError(f"node {status.node} not in 1..{NUM_THRUSTERS}")
        vals = (float(status.speed_rps), float(status.current_A), float(status.voltage_V),
                float(status.temperature_C))  # fmt: skip
        for name, v in zip(("SPEED", "CURRENT", "VOLTAGE", "TEMPERATURE"), vals, strict=True):
            if not math.isfinite(v):
                raise EncodeError(f"T{status.node} {name} = {v!r} is not finite")
        li, lf = self.layouts_nb[status.node]
        word = _pack_status_nb(*vals, DriverFault(status.faults).value,
                               int(DriverState(status.state)), int(status.counter), li, lf)
        return CanFrame(entry[0], int(word).to_bytes(entry[1].length_bytes, "little"))

    def _self_test(self) -> None:
        """The precompiled encoder against cantools on a few statuses (at start-up)."""
        cases = (
            DriverStatus(1, 0.0, 0.0, 0.0, 0.0, DriverFault.NONE, DriverState.BOOT, 0),
            DriverStatus(4, -12.345, -3.21, 24.07, 37.5, DriverFault.OVERTEMPERATURE,
                         DriverState.ARMED, 15),
            DriverStatus(8, 327.67, 40.94, 81.9, 215.0, ~DriverFault.NONE,
                         DriverState.FAULT, 9),
            DriverStatus(6, -327.68, -40.96, 0.01, -40.0, DriverFault.WATCHDOG,
                         DriverState.WATCHDOG, 3),
        )
        for st in cases:
            if self.encode(st) != self.encode_cantools(st):
                raise DatabaseError(f"THR_STATUS_{st.node}: the precompiled encoder disagrees "
                                    "with cantools on this DBC")

    def encode_cantools(self, status: DriverStatus) -> CanFrame:
        """:meth:`encode` through cantools' own encoder (the reference)."""
        msg = self._msgs.get(status.node)
        if msg is None:
            raise EncodeError(f"node {status.node} not in 1..{NUM_THRUSTERS}")
        values: dict[str, Any] = {}
        for name, value in (("SPEED", status.speed_rps), ("CURRENT", status.current_A),
                            ("VOLTAGE", status.voltage_V), ("TEMPERATURE", status.temperature_C)):
            v = float(value)
            if not math.isfinite(v):
                raise EncodeError(f"T{status.node} {name} = {value!r} is not finite")
            lo, hi = self._limits[name]
            values[name] = min(max(v, lo), hi)
        for sig, flag in _FAULT_SIGNALS:
            values[sig] = 1 if flag in status.faults else 0
        values["DRV_STATE"] = int(DriverState(status.state))
        values["COUNTER"] = int(status.counter) % COUNTER_MODULUS
        return CanFrame(msg.frame_id, _encode(msg, values))


# --------------------------------------------------------------------------------------------
# Decoder
# --------------------------------------------------------------------------------------------


#: one field of a precompiled layout: start bit, mask, sign bit (0: unsigned), scale, offset
_Field = tuple[int, int, int, float, float]


def _field_of(lay: IntelLayout, name: str) -> _Field:
    _, start, length, signed, scale, offset, _ = lay.fields[lay.index[name]]
    return start, (1 << length) - 1, (1 << (length - 1)) if signed else 0, scale, offset


def _field(word: int, f: _Field) -> float:
    """The scaled value of field ``f`` of the payload ``word`` (cantools' arithmetic)."""
    start, mask, sign, scale, offset = f
    raw = (word >> start) & mask
    if sign and raw & sign:
        raw -= mask + 1
    return raw * scale + offset


def _scaled4(w: int, a0: int, m0: int, g0: int, k0: float, o0: float,
             a1: int, m1: int, g1: int, k1: float, o1: float,
             a2: int, m2: int, g2: int, k2: float, o2: float,
             a3: int, m3: int, g3: int, k3: float, o3: float,
             ) -> tuple[float, float, float, float]:  # fmt: skip
    """Four fields of the payload ``w`` at once, each (start, mask, sign, scale, offset) as
    :func:`_field` takes it, with its arithmetic: written out, since a status comes 160
    times a second and a command frame 400 (a call per field was half of the decoding)."""
    r0 = (w >> a0) & m0
    if g0 and r0 & g0:
        r0 -= m0 + 1
    r1 = (w >> a1) & m1
    if g1 and r1 & g1:
        r1 -= m1 + 1
    r2 = (w >> a2) & m2
    if g2 and r2 & g2:
        r2 -= m2 + 1
    r3 = (w >> a3) & m3
    if g3 and r3 & g3:
        r3 -= m3 + 1
    return float(r0 * k0 + o0), float(r1 * k1 + o1), float(r2 * k2 + o2), float(r3 * k3 + o3)


#: DRV_STATE's raw value → DriverState (a KeyError for a value the protocol does not define:
#: the frame is malformed, as DriverState(value)'s ValueError made it)
_STATE_OF: dict[int, DriverState] = {int(s): s for s in DriverState}


class BusDecoderStats:
    """Counters of a :class:`ThrusterBusDecoder`."""

    __slots__ = ("commands", "heartbeats", "malformed", "statuses", "unknown_id")

    def __init__(self) -> None:
        self.statuses = 0  # THR_STATUS_n decoded
        self.commands = 0  # THR_CMD_A/B decoded (checksum good or not)
        self.heartbeats = 0  # TOPSIDE_HEARTBEAT decoded
        self.unknown_id = 0  # identifiers not in the database, extended ids, remote frames
        self.malformed = 0  # known id but wrong DLC, cantools decode error or invalid enum

    def as_dict(self) -> dict[str, int]:
        """Snapshot for logging/telemetry."""
        return {k: getattr(self, k) for k in self.__slots__}

    def __repr__(self) -> str:
        return f"BusDecoderStats({self.as_dict()})"


class ThrusterBusDecoder:
    """Decodes every frame of the thruster bus into typed values; never raises on frame data.

    ``decode(arbitration_id, data)`` returns a :class:`DriverStatus`,
    :class:`ThrusterCommand` or :class:`TopsideHeartbeat`, or ``None`` (counted in
    :attr:`stats`) for unknown identifiers and malformed frames. Checksums of topside frames
    are computed and reported (``checksum_ok``), not enforced: enforcing is the receiver's
    job (:class:`CommandValidator`).
    """

    def __init__(self, db: Database | None = None) -> None:
        self._db = db if db is not None else load_database()
        self.stats = BusDecoderStats()
        self._cmd_msgs = {i: self._db.get_message_by_frame_id(i) for i in (CMD_A_ID, CMD_B_ID)}
        self._hb_msg = self._db.get_message_by_frame_id(HEARTBEAT_ID)
        self._status_msgs = {status_id(n): (n, self._db.get_message_by_frame_id(status_id(n)))
                             for n in range(1, NUM_THRUSTERS + 1)}
        # the status frames' fields, precompiled from the DBC (IntelLayout: cantools' values)
        self._status_fields: dict[int, tuple[_Field, ...]] = {}
        fault_bits: set[tuple[int, DriverFault]] = set()
        for fid, (_n, msg) in self._status_msgs.items():
            lay = IntelLayout(msg)
            self._status_fields[fid] = tuple(
                _field_of(lay, name) for name in ("SPEED", "CURRENT", "VOLTAGE", "TEMPERATURE",
                                                  "DRV_STATE", "COUNTER"))
            bits = {(lay.fields[lay.index[sig]][1], flag) for sig, flag in _FAULT_SIGNALS}
            if fault_bits and bits != fault_bits:
                raise DatabaseError(f"{msg.name}: fault bits differ between status frames")
            fault_bits = bits
        self._fault_bits = tuple(sorted(fault_bits, key=lambda b: b[0]))
        self._fault_any = sum(1 << b for b, _ in self._fault_bits)
        # each status id: its node, its four scaled fields' (start, mask, sign, scale,
        # offset) in one flat tuple for _scaled4, then DRV_STATE's and COUNTER's start and mask
        self._status_flat: dict[int, tuple[Any, ...]] = {
            fid: (self._status_msgs[fid][0], tuple(x for f in fields[:4] for x in f),
                  *fields[4][:2], *fields[5][:2])
            for fid, fields in self._status_fields.items()}  # fmt: skip
        for fid, fields in self._status_fields.items():
            for name, f in zip(("DRV_STATE", "COUNTER"), fields[4:], strict=True):
                if f[2:] != (0, 1, 0):  # read raw in _decode_status
                    raise DatabaseError(f"{self._status_msgs[fid][1].name}.{name} must be a "
                                        "raw unsigned field")
        # the topside frames' fields too: four speeds, four ARM bits, COUNTER, CHECKSUM
        self._cmd_fields = {
            fid: tuple(_field_of(IntelLayout(msg), name) for name in
                       (*_SPEED_SIGNALS[fid], *_ARM_SIGNALS[fid], "COUNTER", "CHECKSUM"))
            for fid, msg in self._cmd_msgs.items()}  # fmt: skip
        # each command id: its first node, the four speeds' (start, mask, sign, scale,
        # offset) in one flat tuple for _scaled4, then the ARM bits', COUNTER's and
        # CHECKSUM's starts and masks
        self._cmd_flat: dict[int, tuple[Any, ...]] = {}
        for fid, fields in self._cmd_fields.items():
            for name, f in zip((*_ARM_SIGNALS[fid], "COUNTER", "CHECKSUM"), fields[4:],
                               strict=True):  # fmt: skip
                if f[2:] != (0, 1, 0):  # read raw in _decode_command
                    raise DatabaseError(f"{self._cmd_msgs[fid].name}.{name} must be a raw "
                                        "unsigned field")
            self._cmd_flat[fid] = (1 if fid == CMD_A_ID else 5,
                                   tuple(x for f in fields[:4] for x in f),
                                   *(x for f in fields[4:] for x in f[:2]))  # fmt: skip
        hb = IntelLayout(self._hb_msg)
        names = ("TOP_STATE", "PROTOCOL_VERSION", "COUNTER", "CHECKSUM")
        self._hb_fields = tuple(_field_of(hb, name) for name in names)

    def decode(self, arbitration_id: int, data: bytes, *, is_extended_id: bool = False,
               is_remote_frame: bool = False) -> BusMessage | None:
        """Typed value of one received frame, or ``None`` (counted)."""
        if is_extended_id or is_remote_frame:
            self.stats.unknown_id += 1
            return None
        try:
            if arbitration_id in self._status_msgs:
                return self._decode_status(arbitration_id, bytes(data))
            if arbitration_id in self._cmd_msgs:
                return self._decode_command(arbitration_id, bytes(data))
            if arbitration_id == HEARTBEAT_ID:
                return self._decode_heartbeat(bytes(data))
        except (cantools.database.DecodeError, ValueError, KeyError, TypeError):
            self.stats.malformed += 1
            return None
        self.stats.unknown_id += 1
        return None

    def _decode_status(self, arbitration_id: int, data: bytes) -> DriverStatus | None:
        node, four, a4, m4, a5, m5 = self._status_flat[arbitration_id]
        if len(data) != 8:
            self.stats.malformed += 1
            return None
        w = int.from_bytes(data, "little")
        speed, current, voltage, temperature = _scaled4(w, *four)
        faults = DriverFault.NONE
        if w & self._fault_any:
            for bit, flag in self._fault_bits:
                if w >> bit & 1:
                    faults |= flag
        status = DriverStatus(node, speed, current, voltage, temperature, faults,
                              _STATE_OF[(w >> a4) & m4], (w >> a5) & m5)
        self.stats.statuses += 1
        return status

    def _decode_command(self, arbitration_id: int, data: bytes) -> ThrusterCommand | None:
        if len(data) != 8:
            self.stats.malformed += 1
            return None
        first, four, b0, n0, b1, n1, b2, n2, b3, n3, c, nc, x, nx = self._cmd_flat[arbitration_id]
        w = int.from_bytes(data, "little")
        checksum = (w >> x) & nx
        cmd = ThrusterCommand(
            arbitration_id, first, _scaled4(w, *four),
            ((w >> b0) & n0 != 0, (w >> b1) & n1 != 0, (w >> b2) & n2 != 0, (w >> b3) & n3 != 0),
            (w >> c) & nc, checksum, checksum == command_checksum(arbitration_id, data),
        )  # fmt: skip
        self.stats.commands += 1
        return cmd

    def _decode_heartbeat(self, data: bytes) -> TopsideHeartbeat | None:
        if len(data) != 8:
            self.stats.malformed += 1
            return None
        word = int.from_bytes(data, "little")
        f = self._hb_fields  # TOP_STATE, PROTOCOL_VERSION, COUNTER, CHECKSUM
        checksum = int(_field(word, f[3]))
        raw = int(_field(word, f[0]))
        hb = TopsideHeartbeat(
            state=TopsideState(raw) if raw in _TOP_STATES else None,
            protocol_version=int(_field(word, f[1])),
            counter=int(_field(word, f[2])),
            checksum=checksum,
            checksum_ok=checksum == command_checksum(HEARTBEAT_ID, data),
            state_raw=raw,
        )
        self.stats.heartbeats += 1
        return hb


# --------------------------------------------------------------------------------------------
# Driver side: counter/checksum validation and the command watchdog
# --------------------------------------------------------------------------------------------


class CommandVerdict(enum.Enum):
    """What a driver does with one command frame addressed to it."""

    ACCEPT = "accept"  # checksum good, counter advanced by 1..MAX_COUNTER_STEP
    SYNC = "sync"  # first frame seen: counter taken as reference, frame not acted upon
    REJECT_REPEAT = "reject_repeat"  # same counter as the last frame (stuck transmitter)
    REJECT_STALE = "reject_stale"  # counter went back or jumped > MAX_COUNTER_STEP; re-synced
    REJECT_CHECKSUM = "reject_checksum"  # CRC-8 mismatch or a speed beyond ±100 rev/s;
    # the counter reference is unchanged
    IGNORED = "ignored"  # the driver is in BOOT: the frame is not looked at (no reference)


#: the drivers' range check of a commanded speed (rev/s; the float tolerance of the scale)
_SPEED_CHECK_RPS = SPEED_CMD_MAX_RPS + 1e-6


#: the verdicts the validator returns (a module global is read ≈ 10× faster than an enum
#: class's attribute)
_V_ACCEPT = CommandVerdict.ACCEPT
_V_IGNORED = CommandVerdict.IGNORED
_V_REJECT_CHECKSUM = CommandVerdict.REJECT_CHECKSUM
_V_REJECT_REPEAT = CommandVerdict.REJECT_REPEAT
_V_REJECT_STALE = CommandVerdict.REJECT_STALE
_V_SYNC = CommandVerdict.SYNC


class CommandValidator:
    """Per-driver counter and checksum check of THR_CMD_A/B (docs/protocol.md §2.5)."""

    def __init__(self, node: int, *, max_counter_step: int = MAX_COUNTER_STEP) -> None:
        if not 1 <= node <= NUM_THRUSTERS:
            raise ValueError(f"node {node} not in 1..{NUM_THRUSTERS}")
        if not 1 <= max_counter_step < COUNTER_MODULUS // 2:
            raise ValueError("max_counter_step must be in 1..7")
        self.node = node
        self.frame_id = CMD_A_ID if node <= 4 else CMD_B_ID
        self.max_counter_step = max_counter_step
        self._last: int | None = None

    def reset(self) -> None:
        """Forget the counter reference (the next frame gives SYNC)."""
        self._last = None

    def check(self, cmd: ThrusterCommand) -> CommandVerdict:
        """Verdict on ``cmd``; ValueError if ``cmd`` is not this driver's frame."""
        if cmd.arbitration_id != self.frame_id:
            raise ValueError(f"T{self.node} listens to 0x{self.frame_id:03X}, "
                             f"not 0x{cmd.arbitration_id:03X}")
        if not cmd.checksum_ok:
            return _V_REJECT_CHECKSUM
        for v in cmd.speeds_rps:
            if not -_SPEED_CHECK_RPS <= v <= _SPEED_CHECK_RPS:
                return _V_REJECT_CHECKSUM
        last, self._last = self._last, cmd.counter
        if last is None:
            return _V_SYNC
        delta = (cmd.counter - last) % COUNTER_MODULUS
        if delta == 0:
            return _V_REJECT_REPEAT
        if delta <= self.max_counter_step:
            return _V_ACCEPT
        return _V_REJECT_STALE


class StatusValidator:
    """Topside check of one driver's THR_STATUS counter (docs/protocol.md §2.3).

    A status frame counts only if its COUNTER advanced by 1..MAX_COUNTER_STEP (mod 16)
    from the previous frame of that node: a repeated counter (a replayed or stuck frame) or
    one that went back or jumped (a second sender for the node) counts as a missing
    status. A rejected frame re-syncs the reference, so a driver that restarted its
    counter after a reset counts again from its second frame; the first frame is taken as
    it is (nothing to compare with).
    """

    __slots__ = ("_last", "max_counter_step", "rejected")

    def __init__(self, *, max_counter_step: int = MAX_COUNTER_STEP) -> None:
        self.max_counter_step = max_counter_step
        self._last = -1
        self.rejected = 0

    def check(self, counter: int) -> bool:
        """True when a status frame with ``counter`` counts as a live status."""
        last, self._last = self._last, counter
        if last < 0:
            return True
        if 1 <= (counter - last) % COUNTER_MODULUS <= self.max_counter_step:
            return True
        self.rejected += 1
        return False
