"""Sensor board serial protocol, version 1: typed messages <-> bytes (sans-I/O).

Normative description: ``docs/protocol.md`` §1. This module does no I/O and reads no clock:
the board timestamp is an argument of :func:`encode`, the host receive time is attached by the
transport (:mod:`firmware_iface.serial_link`).

Wire frame (between two 0x00 delimiters)::

    COBS(body) ‖ COBS(enc_len_u8 ‖ crc16_le) ‖ 0x00
    body = version u8 ‖ type u8 ‖ seq u16 ‖ board_time_us u32 ‖ payload      (little-endian)
    crc16 = CRC-16/CCITT-FALSE over the COBS-encoded body bytes, enc_len = len(COBS(body))

The CRC covers the *encoded* body so that every single-bit error on the wire, including in a
COBS overhead byte, is detected with certainty (see docs/protocol.md §1.4).

All physical values travel as scaled integers, so a decoded value is always finite; NaN and
infinity are refused by :func:`encode` with :class:`~firmware_iface.errors.EncodeError`.
"""

from __future__ import annotations

import binascii
import enum
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt
from cobs import cobs as _c_cobs
from numba import njit

from firmware_iface.errors import EncodeError

__all__ = [
    "ACCEL_LSB_MPS2",
    "ANGLE_LSB_RAD",
    "BOARD_TIME_MODULUS_US",
    "HEADER_LEN",
    "HEADING_LSB_RAD",
    "MAX_BODY_LEN",
    "MAX_FRAME_LEN",
    "MIN_FRAME_LEN",
    "POSITION_LSB_M",
    "POSITION_STD_LSB_M",
    "PRESSURE_LSB_PA",
    "PROTOCOL_VERSION",
    "RATE_LSB_RADPS",
    "SEQ_MODULUS",
    "SUPPLY_LSB_V",
    "TEMPERATURE_LSB_C",
    "TRAILER_LEN",
    "Accel",
    "AngularRate",
    "Attitude",
    "BoardDecoder",
    "BoardFlag",
    "BoardFrame",
    "BoardMessage",
    "BoardStatus",
    "BoardTimeUnwrapper",
    "DecodeEvent",
    "DecoderStats",
    "Heading",
    "MessageType",
    "PositionFix",
    "PositionSource",
    "Pressure",
    "cobs_decode",
    "cobs_decode_reference",
    "cobs_encode",
    "cobs_encode_reference",
    "crc16_ccitt_false",
    "encode",
    "frame_body",
    "message_from_fields",
    "wire_length",
]

# --------------------------------------------------------------------------------------------
# Constants (units in the names and comments)
# --------------------------------------------------------------------------------------------

PROTOCOL_VERSION = 1  # body byte 0; bumped on any incompatible change of the layout
HEADER_LEN = 8  # bytes: version u8, type u8, seq u16, board_time_us u32
TRAILER_LEN = 4  # bytes on the wire: COBS(enc_len u8, crc16 u16 little-endian)
MAX_FRAME_LEN = 128  # bytes between two delimiters (COBS body + trailer); longer = LENGTH
MAX_BODY_LEN = MAX_FRAME_LEN - TRAILER_LEN - 1  # 123 bytes: header + payload, before COBS
MIN_FRAME_LEN = HEADER_LEN + 1 + TRAILER_LEN  # 13 bytes between delimiters
SEQ_MODULUS = 1 << 16  # sequence counter u16 wraps 65535 -> 0
BOARD_TIME_MODULUS_US = 1 << 32  # board clock u32 µs wraps every 4294.967296 s (≈ 71.6 min)

HEADING_LSB_RAD = 2.0 * math.pi / 65536.0  # u16 binary angle, [0, 2π)
ANGLE_LSB_RAD = math.pi / 32768.0  # i16 binary angle, [-π, π)
ACCEL_LSB_MPS2 = 1e-4  # i32, 0.1 mm/s² per LSB
PRESSURE_LSB_PA = 1.0  # u32, 1 Pa per LSB (absolute pressure)
TEMPERATURE_LSB_C = 0.01  # i16, 0.01 °C per LSB
RATE_LSB_RADPS = 1e-6  # i32, 1 µrad/s per LSB
POSITION_LSB_M = 1e-3  # i32, 1 mm per LSB
POSITION_STD_LSB_M = 1e-2  # u16, 1 cm per LSB; 0xFFFF reserved
SUPPLY_LSB_V = 1e-3  # u16, 1 mV per LSB

_U16_MAX = 0xFFFF
_U32_MAX = 0xFFFF_FFFF
_I16_MIN, _I16_MAX = -(1 << 15), (1 << 15) - 1
_I32_MIN, _I32_MAX = -(1 << 31), (1 << 31) - 1
_PITCH_RAW_MAX = 16384  # ±π/2 rad
_POSITION_STD_RESERVED = 0xFFFF
_QUALITY_MAX = 100  # percent


class MessageType(enum.IntEnum):
    """Body byte 1: which message the payload carries."""

    HEADING = 0x01
    ATTITUDE = 0x02
    ACCEL = 0x03
    PRESSURE = 0x04
    ANGULAR_RATE = 0x05
    POSITION_FIX = 0x06
    BOARD_STATUS = 0x10


class PositionSource(enum.IntEnum):
    """Which instrument produced a :class:`PositionFix`."""

    DVL = 1  # dead-reckoned by the Doppler velocity log
    USBL = 2  # acoustic ultra-short-baseline fix


class BoardFlag(enum.IntFlag):
    """BOARD_STATUS ``flags`` bits. Reserved bits are sent 0 and ignored on receive."""

    NONE = 0
    HEADING_FAULT = 1 << 0  # compass not responding or self-test failed
    ATTITUDE_FAULT = 1 << 1  # roll/pitch sensor fault
    ACCEL_FAULT = 1 << 2  # accelerometer fault
    PRESSURE_FAULT = 1 << 3  # pressure sensor fault
    RATE_FAULT = 1 << 4  # angular-rate source fault or absent
    POSITION_FAULT = 1 << 5  # DVL/USBL link fault or absent
    TX_OVERFLOW = 1 << 6  # the board dropped frames since the last BOARD_STATUS
    BROWNOUT = 1 << 7  # the last reset was a brown-out
    WATCHDOG_RESET = 1 << 8  # the last reset was the board's own watchdog


_BOARD_FLAG_MASK = 0x01FF


# --------------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Heading:
    """Compass heading, rad, in [0, 2π): 0 = magnetic north, positive clockwise seen from above."""

    TYPE: ClassVar[MessageType] = MessageType.HEADING
    heading_rad: float


@dataclass(frozen=True, slots=True)
class Attitude:
    """Roll (rad, [-π, π)) and pitch (rad, [-π/2, π/2]), ZYX Euler angles of body vs NED."""

    TYPE: ClassVar[MessageType] = MessageType.ATTITUDE
    roll_rad: float
    pitch_rad: float


@dataclass(frozen=True, slots=True)
class Accel:
    """Specific force in the body frame (x forward, y starboard, z down), m/s²."""

    TYPE: ClassVar[MessageType] = MessageType.ACCEL
    fx_mps2: float
    fy_mps2: float
    fz_mps2: float


@dataclass(frozen=True, slots=True)
class Pressure:
    """Absolute pressure (Pa) and the pressure sensor's temperature (°C)."""

    TYPE: ClassVar[MessageType] = MessageType.PRESSURE
    pressure_Pa: float
    temperature_C: float


@dataclass(frozen=True, slots=True)
class AngularRate:
    """Body angular rates p, q, r (rad/s) about body x, y, z."""

    TYPE: ClassVar[MessageType] = MessageType.ANGULAR_RATE
    p_radps: float
    q_radps: float
    r_radps: float


@dataclass(frozen=True, slots=True)
class PositionFix:
    """Horizontal position in the local NED frame: x north (m), y east (m).

    ``std_m`` is the 1-σ horizontal error reported by the instrument (m, 1 cm resolution,
    ≤ 655.34 m); ``quality`` is the instrument's figure of merit, 0..100 %.
    """

    TYPE: ClassVar[MessageType] = MessageType.POSITION_FIX
    x_m: float
    y_m: float
    std_m: float
    source: PositionSource
    quality: int


@dataclass(frozen=True, slots=True)
class BoardStatus:
    """Board health, 1 Hz. Error counters are u16 and saturate at 65535 (they do not wrap)."""

    TYPE: ClassVar[MessageType] = MessageType.BOARD_STATUS
    fw_major: int
    fw_minor: int
    fw_patch: int
    protocol_version: int
    supply_V: float
    flags: BoardFlag
    heading_errors: int
    attitude_errors: int
    accel_errors: int
    pressure_errors: int
    tx_dropped: int
    reset_count: int
    uptime_s: int


BoardMessage = Heading | Attitude | Accel | Pressure | AngularRate | PositionFix | BoardStatus


class BoardFrame(NamedTuple):
    """One decoded frame: the board's sequence counter (u16), its clock (µs, u32) and message."""

    seq: int
    board_time_us: int
    message: BoardMessage


# --------------------------------------------------------------------------------------------
# CRC and COBS
# --------------------------------------------------------------------------------------------


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0.

    ``crc16_ccitt_false(b"123456789") == 0x29B1``.
    """
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (Cheshire & Baker 1999) without the delimiter.

    The ``cobs`` package's C implementation; :func:`cobs_encode_reference` is the same in
    Python (the tests check they agree byte for byte).
    """
    return _c_cobs.encode(data)


def cobs_encode_reference(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (Cheshire & Baker 1999) without the delimiter.

    The result contains no 0x00 byte and is ``len(data) + 1`` bytes long for ``len(data) < 254``.
    A full 254-byte group at the very end is not followed by an empty group (as in the
    Wikipedia reference).
    """
    out = bytearray()
    block = bytearray()
    just_flushed_full = False
    for b in data:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
            just_flushed_full = False
        else:
            block.append(b)
            just_flushed_full = False
            if len(block) == 254:
                out.append(0xFF)
                out += block
                block.clear()
                just_flushed_full = True
    if not just_flushed_full:
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def _cobs_decode_nz(enc: bytes) -> bytes | None:
    """COBS decode of ``enc`` known to contain no 0x00; ``None`` if the code chain is malformed.

    Valid means: the chain of code bytes lands exactly on the end of ``enc``.
    """
    n = len(enc)
    i = 0
    parts = []
    while i < n:
        c = enc[i]
        j = i + c
        if c == 0xFF or j > n:
            return _cobs_decode_general(enc)
        parts.append(enc[i + 1 : j])
        i = j
    if not parts:
        return None
    return b"\x00".join(parts)


def _cobs_decode_general(enc: bytes) -> bytes | None:
    """Reference COBS decoder, handles 0xFF groups; ``None`` if malformed."""
    n = len(enc)
    if n == 0:
        return None
    out = bytearray()
    i = 0
    while i < n:
        c = enc[i]
        if c == 0:
            return None
        j = i + c
        if j > n:
            return None
        block = enc[i + 1 : j]
        if 0 in block:
            return None
        out += block
        i = j
        if c != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def cobs_decode(enc: bytes) -> bytes | None:
    """Decode one COBS block (no delimiter). Returns ``None`` if ``enc`` is not valid COBS.

    The ``cobs`` package's C implementation; :func:`cobs_decode_reference` in Python.
    """
    if not enc:
        return None
    try:
        return bytes(_c_cobs.decode(enc))
    except _c_cobs.DecodeError:
        return None


def cobs_decode_reference(enc: bytes) -> bytes | None:
    """Decode one COBS block (no delimiter), in Python; ``None`` if not valid COBS."""
    if 0 in enc:
        return None
    return _cobs_decode_nz(bytes(enc))


# --------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------

_HEADER = struct.Struct("<BBHI")


def _fin(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise EncodeError(f"{name} = {value!r} is not finite")
    return v


def _scaled(name: str, value: float, lsb: float, lo: int, hi: int, unit: str) -> int:
    raw = round(_fin(name, value) / lsb)
    if not lo <= raw <= hi:
        raise EncodeError(
            f"{name} = {value!r} {unit} is outside the wire range "
            f"[{lo * lsb:g}, {hi * lsb:g}] {unit}"
        )
    return raw


def _int_field(name: str, value: int, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise EncodeError(f"{name} = {value!r} is not an integer in [{lo}, {hi}]")
    return value


def _wrap_i16(raw: int) -> int:
    return ((raw + 32768) & 0xFFFF) - 32768


def _enc_heading(m: Heading) -> bytes:
    raw = round(_fin("heading_rad", m.heading_rad) / HEADING_LSB_RAD) & 0xFFFF
    return struct.pack("<H", raw)


def _enc_attitude(m: Attitude) -> bytes:
    roll = _wrap_i16(round(_fin("roll_rad", m.roll_rad) / ANGLE_LSB_RAD))
    pitch = _scaled("pitch_rad", m.pitch_rad, ANGLE_LSB_RAD, -_PITCH_RAW_MAX, _PITCH_RAW_MAX, "rad")
    return struct.pack("<hh", roll, pitch)


def _enc_accel(m: Accel) -> bytes:
    return struct.pack(
        "<iii",
        *(
            _scaled(n, v, ACCEL_LSB_MPS2, _I32_MIN, _I32_MAX, "m/s²")
            for n, v in (("fx_mps2", m.fx_mps2), ("fy_mps2", m.fy_mps2), ("fz_mps2", m.fz_mps2))
        ),
    )


def _enc_pressure(m: Pressure) -> bytes:
    p = _scaled("pressure_Pa", m.pressure_Pa, PRESSURE_LSB_PA, 0, _U32_MAX, "Pa")
    t = _scaled("temperature_C", m.temperature_C, TEMPERATURE_LSB_C, _I16_MIN, _I16_MAX, "°C")
    return struct.pack("<Ih", p, t)


def _enc_rate(m: AngularRate) -> bytes:
    return struct.pack(
        "<iii",
        *(
            _scaled(n, v, RATE_LSB_RADPS, _I32_MIN, _I32_MAX, "rad/s")
            for n, v in (("p_radps", m.p_radps), ("q_radps", m.q_radps), ("r_radps", m.r_radps))
        ),
    )


def _enc_position(m: PositionFix) -> bytes:
    x = _scaled("x_m", m.x_m, POSITION_LSB_M, _I32_MIN, _I32_MAX, "m")
    y = _scaled("y_m", m.y_m, POSITION_LSB_M, _I32_MIN, _I32_MAX, "m")
    std = _scaled("std_m", m.std_m, POSITION_STD_LSB_M, 0, _POSITION_STD_RESERVED - 1, "m")
    try:
        src = PositionSource(m.source)
    except ValueError:
        raise EncodeError(f"source = {m.source!r} is not a PositionSource") from None
    q = _int_field("quality", m.quality, 0, _QUALITY_MAX)
    return struct.pack("<iiHBB", x, y, std, src, q)


def _enc_status(m: BoardStatus) -> bytes:
    u8 = (("fw_major", m.fw_major), ("fw_minor", m.fw_minor), ("fw_patch", m.fw_patch),
          ("protocol_version", m.protocol_version))
    u16 = (("heading_errors", m.heading_errors), ("attitude_errors", m.attitude_errors),
           ("accel_errors", m.accel_errors), ("pressure_errors", m.pressure_errors),
           ("tx_dropped", m.tx_dropped), ("reset_count", m.reset_count))
    supply = _scaled("supply_V", m.supply_V, SUPPLY_LSB_V, 0, _U16_MAX, "V")
    flags = _int_field("flags", int(m.flags), 0, _BOARD_FLAG_MASK)
    return struct.pack(
        "<BBBBHHHHHHHHI",
        *(_int_field(n, v, 0, 0xFF) for n, v in u8),
        supply,
        flags,
        *(_int_field(n, v, 0, _U16_MAX) for n, v in u16),
        _int_field("uptime_s", m.uptime_s, 0, _U32_MAX),
    )


_ENCODERS: dict[type, Callable[[BoardMessage], bytes]] = {
    Heading: _enc_heading,  # type: ignore[dict-item]
    Attitude: _enc_attitude,  # type: ignore[dict-item]
    Accel: _enc_accel,  # type: ignore[dict-item]
    Pressure: _enc_pressure,  # type: ignore[dict-item]
    AngularRate: _enc_rate,  # type: ignore[dict-item]
    PositionFix: _enc_position,  # type: ignore[dict-item]
    BoardStatus: _enc_status,  # type: ignore[dict-item]
}


def frame_body(body: bytes) -> bytes:
    """Wrap an already built body (header + payload) into a wire frame with its delimiter.

    Exposed for tests and tools that need frames this encoder would refuse to build (wrong
    version, unknown type); :func:`encode` is the normal entry point.
    """
    if not HEADER_LEN <= len(body) <= MAX_BODY_LEN:
        raise EncodeError(f"body length {len(body)} B outside [{HEADER_LEN}, {MAX_BODY_LEN}] B")
    enc = cobs_encode(body)
    crc = binascii.crc_hqx(enc, 0xFFFF)
    trailer = cobs_encode(bytes((len(enc), crc & 0xFF, crc >> 8)))
    return enc + trailer + b"\x00"


def encode(msg: BoardMessage, seq: int, board_time_us: int) -> bytes:
    """Encode one message into a complete wire frame, trailing 0x00 delimiter included.

    ``seq`` is reduced modulo 2^16 and ``board_time_us`` (µs) modulo 2^32, as on the wire.
    Raises :class:`EncodeError` for NaN/inf or out-of-range values (never a NaN on the wire).
    """
    enc_fn = _ENCODERS.get(type(msg))
    if enc_fn is None:
        raise EncodeError(f"not a board message: {type(msg).__name__}")
    payload = enc_fn(msg)
    header = _HEADER.pack(
        PROTOCOL_VERSION,
        msg.TYPE,
        int(seq) % SEQ_MODULUS,
        int(board_time_us) % BOARD_TIME_MODULUS_US,
    )
    return frame_body(header + payload)


# --------------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------------


class DecodeEvent(enum.Enum):
    """What happened to a frame (or to a run of bytes) in :class:`BoardDecoder`."""

    OK = "ok"  # frame delivered
    LENGTH = "length"  # too long / too short / length field or payload size mismatch
    COBS = "cobs"  # malformed COBS code chain (in the body or the trailer)
    CRC = "crc"  # CRC-16 mismatch
    VERSION = "version"  # good CRC, protocol version byte != PROTOCOL_VERSION
    UNKNOWN_TYPE = "unknown_type"  # good CRC and version, unknown message type
    VALUE = "value"  # a field holds a reserved/invalid value (e.g. pitch beyond ±π/2)
    SEQUENCE_GAP = "sequence_gap"  # seq did not advance by exactly 1; the frame is still delivered


_REJECTIONS = (
    DecodeEvent.LENGTH,
    DecodeEvent.COBS,
    DecodeEvent.CRC,
    DecodeEvent.VERSION,
    DecodeEvent.UNKNOWN_TYPE,
    DecodeEvent.VALUE,
)


class DecoderStats:
    """Counters of a :class:`BoardDecoder`, keyed by :class:`DecodeEvent`.

    ``stats[DecodeEvent.CRC]`` reads one counter. ``frames_lost`` sums the sequence numbers
    skipped over by forward gaps; ``bytes_in`` counts every byte fed; ``bytes_discarded``
    counts bytes thrown away while hunting for a delimiter after an over-long frame;
    ``last_bad_version`` tells which protocol version a mismatched board speaks. The event
    counters, ``frames_lost`` and ``last_bad_version`` live in the decoder's state array,
    which its compiled scan updates.
    """

    __slots__ = ("_st", "bytes_discarded", "bytes_in")

    def __init__(self, state: npt.NDArray[np.int64] | None = None) -> None:
        self._st = state if state is not None else _new_scan_state()
        self.bytes_in = 0
        self.bytes_discarded = 0

    @property
    def frames_lost(self) -> int:
        """Sequence numbers skipped over by forward gaps."""
        return int(self._st[_S_FRAMES_LOST])

    @property
    def last_bad_version(self) -> int | None:
        """Version byte of the last VERSION rejection (None: none yet)."""
        v = int(self._st[_S_BAD_VERSION])
        return None if v < 0 else v

    def __getitem__(self, event: DecodeEvent) -> int:
        return int(self._st[_EVENT_INDEX[event]])

    def _add(self, event: DecodeEvent, n: int = 1) -> None:
        self._st[_EVENT_INDEX[event]] += n

    @property
    def ok(self) -> int:
        """Frames delivered."""
        return self[DecodeEvent.OK]

    @property
    def rejected(self) -> int:
        """Frames rejected, all kinds (SEQUENCE_GAP is not a rejection)."""
        return sum(self[e] for e in _REJECTIONS)

    def as_dict(self) -> dict[str, int]:
        """Snapshot for logging/telemetry: event name -> count, plus the byte counters."""
        d = {e.value: self[e] for e in DecodeEvent}
        d.update(frames_lost=self.frames_lost, bytes_in=self.bytes_in,
                 bytes_discarded=self.bytes_discarded,
                 last_bad_version=-1 if self.last_bad_version is None else self.last_bad_version)
        return d

    def __repr__(self) -> str:
        return f"DecoderStats({self.as_dict()})"


_Factory = Callable[[list[int]], BoardMessage]

# Decoding builds ~500 000 messages/s, and a frozen dataclass's generated __init__ costs
# one object.__setattr__ call per field. The factories below create the same objects by
# writing the slots through their descriptors (what __init__ does, minus the overhead);
# the round-trip tests compare them with normally constructed instances. A factory takes
# the payload's raw fields (the scan checked them: see _scan_nb's value checks).
_new = object.__new__


def _setters(cls: type) -> tuple[Callable[[object, object], None], ...]:
    return tuple(getattr(cls, f.name).__set__ for f in fields(cls))


_HEADING_SET = _setters(Heading)
_ATTITUDE_SET = _setters(Attitude)
_ACCEL_SET = _setters(Accel)
_PRESSURE_SET = _setters(Pressure)
_RATE_SET = _setters(AngularRate)


def _dec_heading(v: list[int]) -> BoardMessage:
    o = _new(Heading)
    _HEADING_SET[0](o, v[0] * HEADING_LSB_RAD)
    return o


def _dec_attitude(v: list[int]) -> BoardMessage:
    o = _new(Attitude)
    s0, s1 = _ATTITUDE_SET
    s0(o, v[0] * ANGLE_LSB_RAD)
    s1(o, v[1] * ANGLE_LSB_RAD)
    return o


def _dec_accel(v: list[int]) -> BoardMessage:
    o = _new(Accel)
    s0, s1, s2 = _ACCEL_SET
    s0(o, v[0] * ACCEL_LSB_MPS2)
    s1(o, v[1] * ACCEL_LSB_MPS2)
    s2(o, v[2] * ACCEL_LSB_MPS2)
    return o


def _dec_pressure(v: list[int]) -> BoardMessage:
    o = _new(Pressure)
    s0, s1 = _PRESSURE_SET
    s0(o, v[0] * PRESSURE_LSB_PA)
    s1(o, v[1] * TEMPERATURE_LSB_C)
    return o


def _dec_rate(v: list[int]) -> BoardMessage:
    o = _new(AngularRate)
    s0, s1, s2 = _RATE_SET
    s0(o, v[0] * RATE_LSB_RADPS)
    s1(o, v[1] * RATE_LSB_RADPS)
    s2(o, v[2] * RATE_LSB_RADPS)
    return o


_SOURCES = {int(s): s for s in PositionSource}


def _dec_position(v: list[int]) -> BoardMessage:
    return PositionFix(v[0] * POSITION_LSB_M, v[1] * POSITION_LSB_M, v[2] * POSITION_STD_LSB_M,
                       _SOURCES[v[3]], v[4])


def _dec_status(v: list[int]) -> BoardMessage:
    return BoardStatus(
        fw_major=v[0], fw_minor=v[1], fw_patch=v[2], protocol_version=v[3],
        supply_V=v[4] * SUPPLY_LSB_V, flags=BoardFlag(v[5] & _BOARD_FLAG_MASK),
        heading_errors=v[6], attitude_errors=v[7], accel_errors=v[8],
        pressure_errors=v[9], tx_dropped=v[10], reset_count=v[11], uptime_s=v[12],
    )


#: type -> (struct of header + payload, factory). Body length must equal struct.size exactly.
_LAYOUTS: dict[int, tuple[struct.Struct, _Factory]] = {
    MessageType.HEADING: (struct.Struct("<BBHIH"), _dec_heading),
    MessageType.ATTITUDE: (struct.Struct("<BBHIhh"), _dec_attitude),
    MessageType.ACCEL: (struct.Struct("<BBHIiii"), _dec_accel),
    MessageType.PRESSURE: (struct.Struct("<BBHIIh"), _dec_pressure),
    MessageType.ANGULAR_RATE: (struct.Struct("<BBHIiii"), _dec_rate),
    MessageType.POSITION_FIX: (struct.Struct("<BBHIiiHBB"), _dec_position),
    MessageType.BOARD_STATUS: (struct.Struct("<BBHIBBBBHHHHHHHHI"), _dec_status),
}
#: a message type's factory by its type byte
_FACTORY: list[_Factory | None] = [None] * 256
for _t, (_s, _f) in _LAYOUTS.items():
    _FACTORY[int(_t)] = _f
_tuple_new = tuple.__new__


def message_from_fields(type_byte: int, raw: list[int]) -> BoardMessage:
    """The message of a :meth:`BoardDecoder.feed_arrays` row: its type byte and its raw
    payload fields (``decoder.fields[k].tolist()``)."""
    factory = _FACTORY[type_byte]
    if factory is None:
        raise ValueError(f"no message type 0x{type_byte:02x}")
    return factory(raw)


def wire_length(message_type: MessageType) -> int:
    """Bytes one frame of ``message_type`` occupies on the wire, delimiter included."""
    size = _LAYOUTS[message_type][0].size
    return size + 1 + TRAILER_LEN + 1


# --------------------------------------------------------------------------------------------
# The decoder's byte work, compiled
# --------------------------------------------------------------------------------------------

#: payload fields of the largest message (BOARD_STATUS)
MAX_FIELDS = 13
_HEADER_FIELDS = 4  # version, type, seq, board_time_us
#: DecodeEvent → its counter in a decoder's state array; then the state's other entries
_EVENT_INDEX = {e: i for i, e in enumerate(DecodeEvent)}
_E_OK, _E_LENGTH, _E_COBS, _E_CRC, _E_VERSION, _E_UNKNOWN, _E_VALUE, _E_GAP = range(8)
assert [_EVENT_INDEX[e] for e in (DecodeEvent.OK, DecodeEvent.LENGTH, DecodeEvent.COBS,
        DecodeEvent.CRC, DecodeEvent.VERSION, DecodeEvent.UNKNOWN_TYPE, DecodeEvent.VALUE,
        DecodeEvent.SEQUENCE_GAP)] == list(range(8))  # fmt: skip
_S_LAST_SEQ = 8  # the last seq (-1: none yet)
_S_FRAMES_LOST = 9
_S_BAD_VERSION = 10  # -1: none yet
_S_SIZE = 11
_T_ATTITUDE = int(MessageType.ATTITUDE)
_T_POSITION = int(MessageType.POSITION_FIX)
_SRC_DVL, _SRC_USBL = int(PositionSource.DVL), int(PositionSource.USBL)
assert set(_SOURCES) == {_SRC_DVL, _SRC_USBL}


def _new_scan_state() -> npt.NDArray[np.int64]:
    st = np.zeros(_S_SIZE, dtype=np.int64)
    st[_S_LAST_SEQ] = -1
    st[_S_BAD_VERSION] = -1
    return st


def _field_tables() -> tuple[npt.NDArray[np.int64], ...]:
    """Per type byte: the body size (0: unknown type), the payload's field count, and each
    field's offset, width (bytes) and signedness, read from the ``_LAYOUTS`` structs."""
    sizes = np.zeros(256, dtype=np.int64)
    counts = np.zeros(256, dtype=np.int64)
    offs = np.zeros((256, MAX_FIELDS), dtype=np.int64)
    widths = np.zeros((256, MAX_FIELDS), dtype=np.int64)
    signed = np.zeros((256, MAX_FIELDS), dtype=np.int64)
    for t, (st, _f) in _LAYOUTS.items():
        fmt = st.format
        assert fmt[0] == "<" and fmt[1:5] == "BBHI", fmt
        pos = HEADER_LEN
        for k, ch in enumerate(fmt[5:]):
            w = struct.calcsize(ch)
            offs[t, k], widths[t, k], signed[t, k] = pos, w, ch.islower()
            pos += w
        assert pos == st.size
        sizes[t], counts[t] = st.size, len(fmt) - 5
    return sizes, counts, offs, widths, signed


def _crc_table() -> npt.NDArray[np.int64]:
    """CRC-16/CCITT-FALSE (``binascii.crc_hqx``), MSB first, poly 0x1021, by byte."""
    out = np.zeros(256, dtype=np.int64)
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
            c &= 0xFFFF
        out[i] = c
    return out


_SIZES, _COUNTS, _OFFS, _WIDTHS, _SIGNED = _field_tables()
_CRC_TABLE = _crc_table()


@njit(cache=True)
def _cobs_into(buf: npt.NDArray[np.uint8], a: int, b: int, out: npt.NDArray[np.uint8]) -> int:
    """COBS-decode ``buf[a:b]`` into ``out``: its length, or −1 when the code chain is
    malformed (:func:`_cobs_decode_general`, the reference, step for step)."""
    if b <= a:
        return -1
    k = 0
    i = a
    while i < b:
        c = np.int64(buf[i])
        if c == 0:
            return -1
        j = i + c
        if j > b:
            return -1
        for q in range(i + 1, j):
            v = buf[q]
            if v == 0:
                return -1
            out[k] = v
            k += 1
        i = int(j)
        if c != 0xFF and i < b:
            out[k] = 0
            k += 1
    return k


@njit(cache=True)
def _scan_nb(buf: npt.NDArray[np.uint8], st: npt.NDArray[np.int64],
             sizes: npt.NDArray[np.int64], counts: npt.NDArray[np.int64],
             offs: npt.NDArray[np.int64], widths: npt.NDArray[np.int64],
             signed: npt.NDArray[np.int64], crc_table: npt.NDArray[np.int64],
             work: npt.NDArray[np.uint8], hdr: npt.NDArray[np.int64],
             raw: npt.NDArray[np.int64]) -> tuple[int, int]:  # fmt: skip
    """Every frame of ``buf`` up to its last 0x00: checked (length, trailer, CRC over the
    encoded body, COBS, version, sequence, type, size, values) and counted in ``st``; each
    good one's type, seq and board time in ``hdr[k]`` and its payload's raw fields in
    ``raw[k]``. Returns (frames, the index where the unterminated tail starts)."""
    n_buf = buf.shape[0]
    n_out = 0
    start = 0
    last_seq = st[_S_LAST_SEQ]
    for z in range(n_buf):
        if buf[z] != 0:
            continue
        a = start
        n = z - a
        start = z + 1
        if n < MIN_FRAME_LEN or n > MAX_FRAME_LEN:
            if n:  # an empty frame (two delimiters in a row) is idle fill, not an error
                st[_E_LENGTH] += 1
            continue
        m = n - TRAILER_LEN  # length of COBS(body)
        if buf[a + m] == TRAILER_LEN:  # trailer without zero bytes: the common case
            enc_len = np.int64(buf[a + m + 1])
            crc = np.int64(buf[a + m + 2]) | (np.int64(buf[a + m + 3]) << 8)
        else:
            if _cobs_into(buf, a + m, z, work) != 3:
                st[_E_COBS] += 1
                continue
            enc_len = np.int64(work[0])
            crc = np.int64(work[1]) | (np.int64(work[2]) << 8)
        if enc_len != m:
            st[_E_LENGTH] += 1
            continue
        c = np.int64(0xFFFF)
        for q in range(a, a + m):
            c = ((c << 8) & 0xFFFF) ^ crc_table[((c >> 8) ^ buf[q]) & 0xFF]
        if c != crc:
            st[_E_CRC] += 1
            continue
        k = _cobs_into(buf, a, a + m, work)  # the chain must end exactly at m
        if k < 0:
            st[_E_COBS] += 1
            continue
        if work[0] != PROTOCOL_VERSION:
            st[_E_VERSION] += 1
            st[_S_BAD_VERSION] = work[0]
            continue
        seq = np.int64(work[2]) | (np.int64(work[3]) << 8)
        if last_seq >= 0 and seq != ((last_seq + 1) & 0xFFFF):
            st[_E_GAP] += 1
            skipped = (seq - last_seq - 1) & 0xFFFF
            if skipped < 0x8000:
                st[_S_FRAMES_LOST] += skipped
        last_seq = seq
        t = np.int64(work[1])
        size = sizes[t]
        if size == 0:
            st[_E_UNKNOWN] += 1
            continue
        if k != size:
            st[_E_LENGTH] += 1
            continue
        for f in range(counts[t]):
            o = offs[t, f]
            w = widths[t, f]
            v = np.int64(0)
            for q in range(w):
                v |= np.int64(work[o + q]) << (8 * q)
            if signed[t, f] and v >= (np.int64(1) << (8 * w - 1)):
                v -= np.int64(1) << (8 * w)
            raw[n_out, f] = v
        if t == _T_ATTITUDE:  # pitch beyond ±π/2
            if not -_PITCH_RAW_MAX <= raw[n_out, 1] <= _PITCH_RAW_MAX:
                st[_E_VALUE] += 1
                continue
        elif t == _T_POSITION:  # an unknown source, the reserved std, quality > 100 %
            src = raw[n_out, 3]
            if ((src != _SRC_DVL and src != _SRC_USBL) or raw[n_out, 2] == _POSITION_STD_RESERVED
                    or raw[n_out, 4] > _QUALITY_MAX):  # fmt: skip
                st[_E_VALUE] += 1
                continue
        us = np.int64(0)
        for q in range(4):
            us |= np.int64(work[4 + q]) << (8 * q)
        hdr[n_out, 0] = t
        hdr[n_out, 1] = seq
        hdr[n_out, 2] = us
        n_out += 1
        st[_E_OK] += 1
    st[_S_LAST_SEQ] = last_seq
    return n_out, start


class BoardDecoder:
    """Incremental decoder of one board's byte stream. Never raises on any input bytes.

    ``feed(chunk)`` returns the frames completed by ``chunk``. The internal buffer never
    exceeds ``MAX_FRAME_LEN`` bytes: an over-long frame is counted once as LENGTH and its
    bytes are dropped up to the next 0x00 delimiter, where decoding resynchronises.

    Sequence tracking: one u16 counter per board (all message types share it). A frame whose
    ``seq`` is not the previous one + 1 (mod 2^16) is counted as SEQUENCE_GAP and still
    delivered. Any frame with a good CRC and version updates the expected ``seq``, even if its
    type is unknown to this decoder.

    The byte work (delimiters, trailer, CRC, COBS, header, fields, value checks) is one
    compiled call per chunk (:func:`_scan_nb`). :meth:`feed_arrays` stops there: the chunk's
    frames as rows of :attr:`header` (type byte, seq, board time µs) and :attr:`fields`
    (the payload's raw integers, the protocol's LSBs), no Python object per frame (the
    control service's path); :meth:`feed` builds the :class:`BoardFrame` objects from them.
    """

    __slots__ = ("_buf", "_discarding", "_st", "_work", "fields", "header", "stats")

    def __init__(self) -> None:
        self._buf = b""
        self._discarding = False
        self._st = _new_scan_state()
        self.stats = DecoderStats(self._st)
        self._work = np.zeros(MAX_FRAME_LEN, dtype=np.uint8)
        #: the last :meth:`feed_arrays` chunk's frames: type byte, seq, board time (µs)
        self.header = np.zeros((0, 3), dtype=np.int64)
        #: … and their payload's raw fields (the first as many as the type has)
        self.fields = np.zeros((0, MAX_FIELDS), dtype=np.int64)
        self._rows(1024)

    def _rows(self, n: int) -> None:
        if self.header.shape[0] < n:
            n = max(n, 2 * self.header.shape[0])
            self.header = np.zeros((n, 3), dtype=np.int64)
            self.fields = np.zeros((n, MAX_FIELDS), dtype=np.int64)

    @property
    def buffered(self) -> int:
        """Bytes held waiting for a delimiter (≤ MAX_FRAME_LEN)."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop the partial frame and forget the sequence history (e.g. after reopening a port)."""
        self._buf = b""
        self._discarding = False
        self._st[_S_LAST_SEQ] = -1

    def feed(self, data: bytes | bytearray | memoryview) -> list[BoardFrame]:
        """Consume ``data`` and return the frames it completes, in order."""
        n = self.feed_arrays(data)
        if not n:
            return []
        hdr = self.header[:n].tolist()
        flds = self.fields[:n].tolist()
        factory = _FACTORY
        return [_tuple_new(BoardFrame, (h[1], h[2], factory[h[0]](f)))
                for h, f in zip(hdr, flds, strict=True)]  # fmt: skip

    def feed_arrays(self, data: bytes | bytearray | memoryview) -> int:
        """Consume ``data``; the frames it completes are the first rows (returned: how many)
        of :attr:`header` and :attr:`fields`, valid until the next call."""
        try:
            return self._feed(bytes(data))
        except Exception:  # pragma: no cover - defensive: the contract is "never raises"
            self._buf = b""
            self._discarding = True
            self.stats._add(DecodeEvent.LENGTH)
            return 0

    def _feed(self, data: bytes) -> int:
        stats = self.stats
        stats.bytes_in += len(data)
        if self._discarding:
            i = data.find(0)
            if i < 0:
                stats.bytes_discarded += len(data)
                return 0
            stats.bytes_discarded += i
            data = data[i + 1 :]
            self._discarding = False
        buf = self._buf + data if self._buf else data
        self._rows(len(buf) // (MIN_FRAME_LEN + 1) + 1)
        n, tail = _scan_nb(np.frombuffer(buf, dtype=np.uint8), self._st, _SIZES, _COUNTS, _OFFS,
                           _WIDTHS, _SIGNED, _CRC_TABLE, self._work, self.header,
                           self.fields)  # fmt: skip
        rest = buf[tail:]
        if len(rest) > MAX_FRAME_LEN:
            stats._add(DecodeEvent.LENGTH)
            stats.bytes_discarded += len(rest)
            self._discarding = True
            rest = b""
        self._buf = rest
        return int(n)


class BoardTimeUnwrapper:
    """Turns the board's wrapping u32 µs clock into a monotonic-ish int (µs), sans-I/O.

    Each new raw stamp moves the unwrapped clock by the signed difference to the previous raw
    stamp, taken in (-2^31, 2^31] µs; valid while consecutive frames are less than
    2^31 µs (≈ 35.8 min) apart. The first stamp is returned unchanged.
    """

    __slots__ = ("_last", "_last_raw")

    def __init__(self) -> None:
        self._last_raw: int | None = None
        self._last = 0

    def unwrap(self, board_time_us: int) -> int:
        """Unwrapped board time, µs, for one raw u32 timestamp."""
        raw = board_time_us & _U32_MAX
        if self._last_raw is None:
            self._last = raw
        else:
            delta = ((raw - self._last_raw + (1 << 31)) & _U32_MAX) - (1 << 31)
            self._last += delta
        self._last_raw = raw
        return self._last


# compiled (or loaded from numba's cache) at import, not in the first feed(): a service's
# first board frame, or a test's first example, would wait for it
_scan_nb(np.frombuffer(b"", dtype=np.uint8), _new_scan_state(),  # read-only, as fed
         _SIZES, _COUNTS, _OFFS, _WIDTHS, _SIGNED, _CRC_TABLE,
         np.zeros(MAX_FRAME_LEN, dtype=np.uint8), np.zeros((1, 3), dtype=np.int64),
         np.zeros((1, MAX_FIELDS), dtype=np.int64))  # fmt: skip
