"""Golden frames of the sensor board protocol: exact bytes, computed by hand.

Each expected frame below was derived from docs/protocol.md §1 independently of the encoder
(bitwise CRC-16/CCITT-FALSE, textbook COBS): the comments give the body, its COBS encoding
and the CRC, so a reviewer can re-derive them.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from firmware_iface import board_protocol as bp
from firmware_iface.board_protocol import (
    Accel,
    AngularRate,
    Attitude,
    BoardDecoder,
    BoardFlag,
    BoardStatus,
    DecodeEvent,
    Heading,
    PositionFix,
    PositionSource,
    Pressure,
)
from firmware_iface.errors import EncodeError, ProtocolError

H = bytes.fromhex

GOLDEN: list[tuple[str, bp.BoardMessage, int, int, bytes]] = [
    (
        # body 01 01 34 12 ef cd ab 89 00 40   (heading raw 16384 = π/2 rad)
        # cobs 09 01 01 34 12 ef cd ab 89 02 40, crc 0x177A, trailer COBS(0b 7a 17) = 04 0b 7a 17
        "heading",
        Heading(math.pi / 2),
        0x1234,
        0x89ABCDEF,
        H("09 01 01 34 12 ef cd ab 89 02 40 04 0b 7a 17 00"),
    ),
    (
        # body 01 02 07 00 40 42 0f 00 00 e0 00 10   (roll raw -8192, pitch raw 4096)
        # cobs 04 01 02 07 04 40 42 0f 01 02 e0 02 10, crc 0x13F5
        "attitude",
        Attitude(-math.pi / 4, math.pi / 8),
        7,
        1_000_000,
        H("04 01 02 07 04 40 42 0f 01 02 e0 02 10 04 0d f5 13 00"),
    ),
    (
        # body 01 03 ff ff ff ff ff ff 88 13 00 00 3c f6 ff ff ef 80 fe ff  (5000, -2500, -98065)
        # cobs 0b 01 03 ff ff ff ff ff ff 88 13 01 09 3c f6 ff ff ef 80 fe ff, crc 0xF41D
        "accel",
        Accel(0.5, -0.25, -9.8065),
        65535,
        4_294_967_295,
        H("0b 01 03 ff ff ff ff ff ff 88 13 01 09 3c f6 ff ff ef 80 fe ff 04 15 1d f4 00"),
    ),
    (
        # body 01 04 00 01 00 00 00 00 6d 12 03 00 d2 04   (201325 Pa, 1234 = 12.34 °C)
        # cobs 03 01 04 02 01 01 01 01 04 6d 12 03 03 d2 04, crc 0xAF35
        "pressure",
        Pressure(201_325.0, 12.34),
        256,
        0,
        H("03 01 04 02 01 01 01 01 04 6d 12 03 03 d2 04 04 0f 35 af 00"),
    ),
    (
        # body 01 05 02 00 40 e2 01 00 a0 86 01 00 c0 f2 fc ff 60 e3 16 00
        # cobs 04 01 05 02 04 40 e2 01 04 a0 86 01 08 c0 f2 fc ff 60 e3 16 01, crc 0x7B50
        "angular_rate",
        AngularRate(0.1, -0.2, 1.5),
        2,
        123_456,
        H("04 01 05 02 04 40 e2 01 04 a0 86 01 08 c0 f2 fc ff 60 e3 16 01 04 15 50 7b 00"),
    ),
    (
        # body 01 06 03 00 40 4b 4c 00 39 30 00 00 7b e5 ff ff 19 00 02 57
        # cobs 04 01 06 03 04 40 4b 4c 03 39 30 01 06 7b e5 ff ff 19 03 02 57, crc 0x2D1E
        "position_fix",
        PositionFix(12.345, -6.789, 0.25, PositionSource.USBL, 87),
        3,
        5_000_000,
        H("04 01 06 03 04 40 4b 4c 03 39 30 01 06 7b e5 ff ff 19 03 02 57 04 15 1e 2d 00"),
    ),
    (
        # body 01 10 09 00 2a 00 00 00 | 01 04 02 01 | 39 30 | 41 00 | 01 00 00 00 02 00 00 00
        #      05 00 03 00 | 10 0e 00 00
        # cobs 04 01 10 09 02 2a 01 01 08 01 04 02 01 39 30 41 02 01 01 01 02 02 01 01 02 05
        #      02 03 03 10 0e 01 01, crc 0x6C8D
        "board_status",
        BoardStatus(
            fw_major=1, fw_minor=4, fw_patch=2, protocol_version=1, supply_V=12.345,
            flags=BoardFlag.HEADING_FAULT | BoardFlag.TX_OVERFLOW, heading_errors=1,
            attitude_errors=0, accel_errors=2, pressure_errors=0, tx_dropped=5, reset_count=3,
            uptime_s=3600,
        ),
        9,
        42,
        H("04 01 10 09 02 2a 01 01 08 01 04 02 01 39 30 41 02 01 01 01 02 02 01 01 02 05 02 03"
          "03 10 0e 01 01 04 21 8d 6c 00"),
    ),
]


@pytest.mark.parametrize(("name", "msg", "seq", "t_us", "wire"), GOLDEN, ids=[g[0] for g in GOLDEN])
def test_encode_golden(name: str, msg: bp.BoardMessage, seq: int, t_us: int, wire: bytes) -> None:
    assert bp.encode(msg, seq, t_us) == wire


@pytest.mark.parametrize(("name", "msg", "seq", "t_us", "wire"), GOLDEN, ids=[g[0] for g in GOLDEN])
def test_decode_golden(name: str, msg: bp.BoardMessage, seq: int, t_us: int, wire: bytes) -> None:
    dec = BoardDecoder()
    (frame,) = dec.feed(wire)
    assert (frame.seq, frame.board_time_us) == (seq, t_us)
    assert type(frame.message) is type(msg)
    for field, expected in vars_of(msg).items():
        got = getattr(frame.message, field)
        if isinstance(expected, float):
            assert got == pytest.approx(expected, abs=1e-9), field
        else:
            assert got == expected, field
    assert dec.stats.ok == 1
    assert dec.stats.rejected == 0


def vars_of(msg: object) -> dict[str, object]:
    return {f: getattr(msg, f) for f in msg.__slots__}  # type: ignore[attr-defined]


def test_wire_length_matches_golden() -> None:
    for _, msg, _seq, _t_us, wire in GOLDEN:
        assert bp.wire_length(msg.TYPE) == len(wire)


def test_crc_check_value() -> None:
    # The catalogue check value of CRC-16/CCITT-FALSE.
    assert bp.crc16_ccitt_false(b"123456789") == 0x29B1


@pytest.mark.parametrize(
    ("raw", "enc"),
    [
        (b"", b"\x01"),
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
        (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
        (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
        (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
        (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
    ],
)
def test_cobs_vectors(raw: bytes, enc: bytes) -> None:
    # Vectors from Cheshire & Baker / the Wikipedia COBS article.
    assert bp.cobs_encode(raw) == enc
    assert bp.cobs_decode(enc) == raw


@pytest.mark.parametrize("bad", [b"", b"\x05\x11\x22", b"\x02\x11\x00", b"\x00"])
def test_cobs_malformed(bad: bytes) -> None:
    assert bp.cobs_decode(bad) is None


def test_trailer_with_zero_bytes_uses_general_cobs() -> None:
    # Find a frame whose CRC has a zero byte: its trailer is not the 04 xx xx xx fast path.
    for seq in range(5000):
        wire = bp.encode(Heading(1.0), seq, 0)
        if wire[-5] != 0x04:
            break
    else:  # pragma: no cover
        pytest.fail("no CRC with a zero byte found")
    (frame,) = BoardDecoder().feed(wire)
    assert frame.seq == seq


@pytest.mark.parametrize(
    "msg",
    [
        Heading(math.nan),
        Heading(math.inf),
        Attitude(0.0, math.pi / 2 + 0.01),
        Attitude(math.nan, 0.0),
        Accel(0.0, -math.inf, 0.0),
        Accel(3e5, 0.0, 0.0),
        Pressure(-1.0, 10.0),
        Pressure(1e5, 400.0),
        AngularRate(0.0, 0.0, math.nan),
        PositionFix(0.0, 0.0, 655.35, PositionSource.DVL, 50),
        PositionFix(0.0, 0.0, 1.0, PositionSource.DVL, 101),
        PositionFix(0.0, 0.0, 1.0, 7, 50),  # type: ignore[arg-type]
        BoardStatus(1, 0, 0, 1, 70.0, BoardFlag.NONE, 0, 0, 0, 0, 0, 0, 0),
        BoardStatus(256, 0, 0, 1, 12.0, BoardFlag.NONE, 0, 0, 0, 0, 0, 0, 0),
        BoardStatus(1, 0, 0, 1, 12.0, BoardFlag.NONE, -1, 0, 0, 0, 0, 0, 0),
    ],
)
def test_encode_refuses_unrepresentable(msg: bp.BoardMessage) -> None:
    with pytest.raises(EncodeError):
        bp.encode(msg, 0, 0)
    assert issubclass(EncodeError, ProtocolError)


def test_encode_refuses_non_message() -> None:
    with pytest.raises(EncodeError):
        bp.encode("heading", 0, 0)  # type: ignore[arg-type]


def test_angles_wrap_and_seq_time_reduce() -> None:
    assert bp.encode(Heading(2 * math.pi), 0, 0) == bp.encode(Heading(0.0), 0, 0)
    assert bp.encode(Attitude(math.pi, 0.0), 0, 0) == bp.encode(Attitude(-math.pi, 0.0), 0, 0)
    assert bp.encode(Heading(1.0), 65536 + 5, 2**32 + 7) == bp.encode(Heading(1.0), 5, 7)


def test_decoded_values_are_quantised_to_lsb() -> None:
    (f,) = BoardDecoder().feed(bp.encode(Pressure(101_325.4, 20.004), 0, 0))
    assert f.message == Pressure(101_325.0, 2000 * bp.TEMPERATURE_LSB_C)


def _body(version: int, mtype: int, payload: bytes, seq: int = 0) -> bytes:
    return bytes([version, mtype]) + seq.to_bytes(2, "little") + bytes(4) + payload


@pytest.mark.parametrize(
    ("wire", "event"),
    [
        (bp.frame_body(_body(2, 1, b"\x00\x40")), DecodeEvent.VERSION),
        (bp.frame_body(_body(1, 0x7E, b"\x00\x40")), DecodeEvent.UNKNOWN_TYPE),
        (bp.frame_body(_body(1, 1, b"\x00\x40\x00")), DecodeEvent.LENGTH),  # heading + 1 byte
        (bp.frame_body(_body(1, 2, b"\x00\x00\x01\x40")), DecodeEvent.VALUE),  # pitch raw 16385
        (bp.frame_body(_body(1, 6, bytes(8) + b"\x01\x00\x09\x32")), DecodeEvent.VALUE),  # source
        (bp.frame_body(_body(1, 6, bytes(8) + b"\xff\xff\x01\x32")), DecodeEvent.VALUE),  # std
        (b"\x01" * 12 + b"\x00", DecodeEvent.LENGTH),  # shorter than MIN_FRAME_LEN
    ],
)
def test_rejection_kinds(wire: bytes, event: DecodeEvent) -> None:
    dec = BoardDecoder()
    assert dec.feed(wire) == []
    assert dec.stats[event] == 1
    assert dec.stats.last_bad_version == (2 if event is DecodeEvent.VERSION else None)
    assert dec.stats.rejected == 1
    assert dec.stats.ok == 0


def _frame_with_cobs_body(enc: bytes) -> bytes:
    crc = bp.crc16_ccitt_false(enc)
    return enc + bp.cobs_encode(bytes([len(enc), crc & 0xFF, crc >> 8])) + b"\x00"


def test_malformed_cobs_with_good_crc_counts_cobs() -> None:
    # The code chain 0x0c jumps past the end of a 11-byte COBS block.
    enc = b"\x0c" + b"\x01" * 10
    dec = BoardDecoder()
    assert dec.feed(_frame_with_cobs_body(enc)) == []
    assert dec.stats[DecodeEvent.COBS] == 1


def test_crc_and_length_field_mismatch() -> None:
    good = bp.encode(Heading(1.0), 1, 2)
    bad_crc = good[:-3] + bytes([good[-3] ^ 0x01]) + good[-2:]  # trailer CRC low byte
    bad_len = good[:-5] + bytes([0x04, good[-4] + 1]) + good[-3:]  # enc_len + 1
    dec = BoardDecoder()
    assert dec.feed(bad_crc + bad_len) == []
    assert dec.stats[DecodeEvent.CRC] == 1
    assert dec.stats[DecodeEvent.LENGTH] == 1


def test_sequence_gap_counted_frame_delivered() -> None:
    dec = BoardDecoder()
    seqs = [65534, 65535, 0, 1, 5, 6]  # wraps cleanly, then skips 2, 3, 4
    frames = dec.feed(b"".join(bp.encode(Heading(1.0), s, 0) for s in seqs))
    assert [f.seq for f in frames] == seqs
    assert dec.stats[DecodeEvent.SEQUENCE_GAP] == 1
    assert dec.stats.frames_lost == 3
    assert dec.stats.ok == 6


def test_unknown_type_advances_sequence() -> None:
    dec = BoardDecoder()
    stream = (bp.encode(Heading(1.0), 10, 0) + bp.frame_body(_body(1, 0x7E, b"", seq=11))
              + bp.encode(Heading(1.0), 12, 0))
    assert [f.seq for f in dec.feed(stream)] == [10, 12]
    assert dec.stats[DecodeEvent.SEQUENCE_GAP] == 0
    assert dec.stats[DecodeEvent.UNKNOWN_TYPE] == 1


def test_board_time_unwrapper() -> None:
    u = bp.BoardTimeUnwrapper()
    raw = [2**32 - 2000, 2**32 - 1000, 0, 1000, 500, 2**31]
    assert [u.unwrap(r) for r in raw] == [
        2**32 - 2000, 2**32 - 1000, 2**32, 2**32 + 1000, 2**32 + 500, 2**32 + 2**31
    ]


def test_protocol_doc_worked_example_matches_code() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    line = next(ln for ln in doc.splitlines() if ln.startswith("frame       "))
    documented = bytes.fromhex(line.split("  ")[3].strip())
    assert documented == bp.encode(Heading(math.pi / 2), 0x1234, 0x89ABCDEF)
    assert "0x177A" in doc and "**0x29B1**" in doc
