"""Thruster CAN protocol, version 1: typed values <-> CAN frames through cantools (sans-I/O).

Normative description: ``docs/protocol.md`` §2; the single description of every frame's bit
layout is ``config/ariana-i.dbc``. Every payload is packed and unpacked by cantools from that
file; this module adds what a DBC cannot say: the CRC-8 end-to-end checksum, the rolling
counter rules (:class:`CommandValidator`) and the driver watchdog (:class:`DriverCommandGate`).

No I/O and no clock: times are arguments (seconds, any monotonic origin).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, cast

import cantools
import numpy as np
import numpy.typing as npt
from cantools.database.can import Database, Message
from rov_config import shipped

from firmware_iface.errors import CommandRangeError, DatabaseError, EncodeError

__all__ = [
    "CMD_A_ID",
    "CMD_B_ID",
    "COMMAND_WATCHDOG_S",
    "DEFAULT_DBC_PATH",
    "HEARTBEAT_ID",
    "MAX_COUNTER_STEP",
    "NUM_THRUSTERS",
    "PROTOCOL_VERSION",
    "SPEED_CMD_MAX_RPS",
    "STATUS_BASE_ID",
    "BusDecoderStats",
    "BusMessage",
    "CanFrame",
    "CommandValidator",
    "CommandVerdict",
    "DriverCommandGate",
    "DriverFault",
    "DriverState",
    "DriverStatus",
    "DriverStatusEncoder",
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

PROTOCOL_VERSION = 1  # TOPSIDE_HEARTBEAT.PROTOCOL_VERSION
NUM_THRUSTERS = 8
HEARTBEAT_ID = 0x010  # TOPSIDE_HEARTBEAT, 10 Hz
CMD_A_ID = 0x100  # THR_CMD_A, thrusters 1..4, every control cycle (nominal 100 Hz)
CMD_B_ID = 0x101  # THR_CMD_B, thrusters 5..8, same cycle
STATUS_BASE_ID = 0x180  # THR_STATUS_n = 0x180 + n, n = 1..8, 20 Hz
COMMAND_WATCHDOG_S = 0.250  # s without a valid armed command before a driver stops its motor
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
    """TOPSIDE_HEARTBEAT.TOP_STATE."""

    BOOT = 0
    STANDBY = 1
    ACTIVE = 2
    FAULT = 3
    ESTOP = 4  # every driver stops and latches, as for a watchdog trip


class DriverState(enum.IntEnum):
    """THR_STATUS_n.DRV_STATE."""

    BOOT = 0
    DISARMED = 1
    ARMED = 2
    WATCHDOG = 3  # stopped by the 250 ms command watchdog or an ESTOP; latched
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


_HARDWARE_FAULTS = ~(DriverFault.WATCHDOG | DriverFault.CMD_REJECTED)

_FAULT_SIGNALS: tuple[tuple[str, DriverFault], ...] = tuple(
    (f"FLT_{f.name}", f) for f in DriverFault if f.name and f is not DriverFault.NONE
)


class CanFrame(NamedTuple):
    """One classic CAN frame: 11-bit identifier and 8 data bytes."""

    arbitration_id: int
    data: bytes


@dataclass(frozen=True, slots=True)
class DriverStatus:
    """THR_STATUS_n, decoded. Units: rev/s, A, V, °C."""

    node: int
    speed_rps: float
    current_A: float
    voltage_V: float
    temperature_C: float
    faults: DriverFault
    state: DriverState
    counter: int


@dataclass(frozen=True, slots=True)
class ThrusterCommand:
    """THR_CMD_A or THR_CMD_B, decoded. ``speeds_rps`` are for nodes first_node..first_node+3."""

    arbitration_id: int
    first_node: int
    speeds_rps: tuple[float, float, float, float]
    armed: bool
    counter: int
    checksum: int
    checksum_ok: bool

    def speed_for(self, node: int) -> float:
        """Commanded speed of ``node`` (rev/s); ValueError if this frame does not carry it."""
        k = node - self.first_node
        if not 0 <= k < 4:
            raise ValueError(f"frame 0x{self.arbitration_id:03X} does not carry node {node}")
        return self.speeds_rps[k]


@dataclass(frozen=True, slots=True)
class TopsideHeartbeat:
    """TOPSIDE_HEARTBEAT, decoded."""

    state: TopsideState
    protocol_version: int
    counter: int
    checksum: int
    checksum_ok: bool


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
_STATUS_SIGNALS = (
    "SPEED", "CURRENT", "VOLTAGE", "TEMPERATURE", "DRV_STATE", "COUNTER",
    *(s for s, _ in _FAULT_SIGNALS),
)
EXPECTED_SIGNALS: dict[int, frozenset[str]] = {
    HEARTBEAT_ID: frozenset({"TOP_STATE", "PROTOCOL_VERSION", "COUNTER", "CHECKSUM"}),
    CMD_A_ID: frozenset({*_SPEED_SIGNALS[CMD_A_ID], "ARM", "COUNTER", "CHECKSUM"}),
    CMD_B_ID: frozenset({*_SPEED_SIGNALS[CMD_B_ID], "ARM", "COUNTER", "CHECKSUM"}),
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


def _decode(msg: Message, data: bytes) -> dict[str, float]:
    # decode_choices=False: enums come back as numbers; the typed layer maps them.
    return cast("dict[str, float]", msg.decode(data, decode_choices=False, scaling=True))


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


class ThrusterCommandEncoder:
    """Builds the two propeller-speed command frames of one control cycle.

    ``encode(speeds_rps, armed)`` takes the eight speeds in rev/s (index i = thruster i+1),
    refuses NaN/inf/out-of-range/mis-shaped input with :class:`CommandRangeError` (nothing
    is encoded then, and the counter does not advance), and returns
    ``[CanFrame(0x100, ...), CanFrame(0x101, ...)]`` sharing one rolling counter value that
    advances by 1 (mod 16) per call. With ``armed=False`` the speeds are validated but sent
    as 0 rev/s.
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
        self._values = [
            {**dict.fromkeys(_SPEED_SIGNALS[m.frame_id], 0.0), "ARM": 0, "COUNTER": 0,
             "CHECKSUM": 0}
            for m in self._msgs
        ]
        self._names = [_SPEED_SIGNALS[m.frame_id] for m in self._msgs]

    @property
    def counter(self) -> int:
        """Counter value the next :meth:`encode` call will put on the bus (0..15)."""
        return self._counter

    def encode(self, speeds_rps: npt.ArrayLike, armed: bool) -> list[CanFrame]:
        """Two command frames for one control cycle (see the class docstring)."""
        arr = np.asarray(speeds_rps, dtype=np.float64)
        if arr.shape != (NUM_THRUSTERS,):
            raise CommandRangeError(f"speeds_rps must have shape (8,), got {arr.shape}")
        speeds = arr.tolist()
        lim = self.max_speed_rps
        for i, v in enumerate(speeds):
            if not -lim <= v <= lim:  # also false for NaN
                what = "is not finite" if not math.isfinite(v) else f"exceeds ±{lim:g} rev/s"
                raise CommandRangeError(f"T{i + 1} speed {v!r} rev/s {what}")
        arm = 1 if armed else 0
        counter = self._counter
        frames = []
        for k, msg in enumerate(self._msgs):
            values = self._values[k]
            for j, name in enumerate(self._names[k]):
                values[name] = speeds[4 * k + j] if arm else 0.0
            values["ARM"] = arm
            values["COUNTER"] = counter
            frames.append(CanFrame(msg.frame_id, _with_checksum(msg, values)))
        self._counter = (counter + 1) % COUNTER_MODULUS
        return frames


class TopsideHeartbeatEncoder:
    """Builds TOPSIDE_HEARTBEAT frames (10 Hz), rolling counter advanced per call."""

    def __init__(self, db: Database | None = None, *, initial_counter: int = 0) -> None:
        self._msg = (db if db is not None else load_database()).get_message_by_frame_id(
            HEARTBEAT_ID
        )
        self._counter = int(initial_counter) % COUNTER_MODULUS

    def encode(self, state: TopsideState) -> CanFrame:
        """One heartbeat frame carrying ``state``."""
        values: dict[str, Any] = {
            "TOP_STATE": int(TopsideState(state)),
            "PROTOCOL_VERSION": PROTOCOL_VERSION,
            "COUNTER": self._counter,
        }
        self._counter = (self._counter + 1) % COUNTER_MODULUS
        return CanFrame(HEARTBEAT_ID, _with_checksum(self._msg, values))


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

    def encode(self, status: DriverStatus) -> CanFrame:
        """The THR_STATUS_n frame of ``status.node``."""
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
        node, msg = self._status_msgs[arbitration_id]
        if len(data) != 8:
            self.stats.malformed += 1
            return None
        v = _decode(msg, data)
        faults = DriverFault.NONE
        for sig, flag in _FAULT_SIGNALS:
            if v[sig]:
                faults |= flag
        status = DriverStatus(
            node=node,
            speed_rps=float(v["SPEED"]),
            current_A=float(v["CURRENT"]),
            voltage_V=float(v["VOLTAGE"]),
            temperature_C=float(v["TEMPERATURE"]),
            faults=faults,
            state=DriverState(int(v["DRV_STATE"])),
            counter=int(v["COUNTER"]),
        )
        self.stats.statuses += 1
        return status

    def _decode_command(self, arbitration_id: int, data: bytes) -> ThrusterCommand | None:
        msg = self._cmd_msgs[arbitration_id]
        if len(data) != 8:
            self.stats.malformed += 1
            return None
        v = _decode(msg, data)
        names = _SPEED_SIGNALS[arbitration_id]
        checksum = int(v["CHECKSUM"])
        cmd = ThrusterCommand(
            arbitration_id=arbitration_id,
            first_node=1 if arbitration_id == CMD_A_ID else 5,
            speeds_rps=(float(v[names[0]]), float(v[names[1]]), float(v[names[2]]),
                        float(v[names[3]])),
            armed=bool(v["ARM"]),
            counter=int(v["COUNTER"]),
            checksum=checksum,
            checksum_ok=checksum == command_checksum(arbitration_id, data),
        )
        self.stats.commands += 1
        return cmd

    def _decode_heartbeat(self, data: bytes) -> TopsideHeartbeat | None:
        if len(data) != 8:
            self.stats.malformed += 1
            return None
        v = _decode(self._hb_msg, data)
        checksum = int(v["CHECKSUM"])
        hb = TopsideHeartbeat(
            state=TopsideState(int(v["TOP_STATE"])),
            protocol_version=int(v["PROTOCOL_VERSION"]),
            counter=int(v["COUNTER"]),
            checksum=checksum,
            checksum_ok=checksum == command_checksum(HEARTBEAT_ID, data),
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
        if not cmd.checksum_ok or any(
            not -SPEED_CMD_MAX_RPS - 1e-6 <= v <= SPEED_CMD_MAX_RPS + 1e-6 for v in cmd.speeds_rps
        ):
            return CommandVerdict.REJECT_CHECKSUM
        last, self._last = self._last, cmd.counter
        if last is None:
            return CommandVerdict.SYNC
        delta = (cmd.counter - last) % COUNTER_MODULUS
        if delta == 0:
            return CommandVerdict.REJECT_REPEAT
        if delta <= self.max_counter_step:
            return CommandVerdict.ACCEPT
        return CommandVerdict.REJECT_STALE


class DriverCommandGate:
    """Driver-side arming logic and 250 ms command watchdog (docs/protocol.md §2.6).

    The simulator's driver emulation feeds it every THR_CMD frame for its node and every
    heartbeat, and reads :meth:`setpoint_rps` and :attr:`state`. Time ``now_s`` is in s.

    * A *valid command* is an ACCEPTed frame with ARM = 1 while ARMED.
    * ARMED requires an ACCEPTed ARM = 0 frame first (after boot, a trip or an ESTOP), then an
      ACCEPTed ARM = 1 frame.
    * No valid command for more than ``watchdog_s`` while ARMED → WATCHDOG: motor stopped,
      FLT_WATCHDOG latched, until an ACCEPTed ARM = 0 frame (re-arm step 1).
    * TOPSIDE_HEARTBEAT (good checksum) with STATE = ESTOP, or with a PROTOCOL_VERSION
      other than this driver's, → the same latch at once.
    * :meth:`raise_fault` (the emulated power stage found a fault) → FAULT, motor stopped;
      FAULT is left for DISARMED by an ACCEPTed ARM = 0 frame once :meth:`clear_fault`
      removed every hardware fault bit.
    """

    def __init__(self, node: int, *, watchdog_s: float = COMMAND_WATCHDOG_S,
                 max_counter_step: int = MAX_COUNTER_STEP) -> None:
        self.validator = CommandValidator(node, max_counter_step=max_counter_step)
        self.node = node
        self.watchdog_s = float(watchdog_s)
        self.state = DriverState.DISARMED
        self.faults = DriverFault.NONE
        self._setpoint_rps = 0.0
        self._last_valid_s = -math.inf
        self._armable = False

    def on_command(self, cmd: ThrusterCommand, now_s: float) -> CommandVerdict:
        """Process one THR_CMD frame for this node received at ``now_s`` (s)."""
        self.update(now_s)
        verdict = self.validator.check(cmd)
        if verdict is not CommandVerdict.ACCEPT:
            if verdict is not CommandVerdict.SYNC:
                self.faults |= DriverFault.CMD_REJECTED
            return verdict
        self.faults &= ~DriverFault.CMD_REJECTED
        if not cmd.armed:
            self._stop()
            if self.state is DriverState.FAULT and self.faults & _HARDWARE_FAULTS:
                return verdict
            self.state = DriverState.DISARMED
            self.faults &= ~DriverFault.WATCHDOG
            self._armable = True
        elif self.state is DriverState.ARMED or (
            self.state is DriverState.DISARMED and self._armable
        ):
            self.state = DriverState.ARMED
            self._setpoint_rps = cmd.speed_for(self.node)
            self._last_valid_s = now_s
        return verdict

    def on_heartbeat(self, hb: TopsideHeartbeat, now_s: float) -> None:
        """Process a TOPSIDE_HEARTBEAT received at ``now_s`` (s)."""
        self.update(now_s)
        if hb.checksum_ok and (
            hb.state is TopsideState.ESTOP or hb.protocol_version != PROTOCOL_VERSION
        ):
            self._trip()

    def raise_fault(self, faults: DriverFault) -> None:
        """A hardware fault (not WATCHDOG/CMD_REJECTED): stop the motor, go to FAULT."""
        self.faults |= faults & _HARDWARE_FAULTS
        self._stop()
        self.state = DriverState.FAULT
        self._armable = False

    def clear_fault(self, faults: DriverFault) -> None:
        """The cause of ``faults`` is gone; the driver still waits for ARM = 0 to leave FAULT."""
        self.faults &= ~(faults & _HARDWARE_FAULTS)

    def update(self, now_s: float) -> None:
        """Advance the watchdog to ``now_s`` (s); call at least every control tick."""
        if self.state is DriverState.ARMED and now_s - self._last_valid_s > self.watchdog_s:
            self._trip()

    def setpoint_rps(self, now_s: float) -> float:
        """Propeller speed the driver regulates to at ``now_s`` (rev/s); 0 unless ARMED."""
        self.update(now_s)
        return self._setpoint_rps if self.state is DriverState.ARMED else 0.0

    def _stop(self) -> None:
        self._setpoint_rps = 0.0

    def _trip(self) -> None:
        self._stop()
        self.state = DriverState.WATCHDOG
        self.faults |= DriverFault.WATCHDOG
        self._armable = False
