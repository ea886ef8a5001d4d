"""Hypothesis properties of the sensor board decoder (docs/protocol.md §1)."""

from __future__ import annotations

import dataclasses
import itertools

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_iface import board_protocol as bp
from firmware_iface.board_protocol import BoardDecoder, BoardFrame, DecodeEvent

i16 = st.integers(-(2**15), 2**15 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)
u8 = st.integers(0, 255)
u16 = st.integers(0, 2**16 - 1)
u32 = st.integers(0, 2**32 - 1)

# Messages are built from raw wire integers so that they are exactly representable.
messages: st.SearchStrategy[bp.BoardMessage] = st.one_of(
    st.builds(lambda h: bp.Heading(h * bp.HEADING_LSB_RAD), u16),
    st.builds(lambda r, p: bp.Attitude(r * bp.ANGLE_LSB_RAD, p * bp.ANGLE_LSB_RAD),
              i16, st.integers(-16384, 16384)),
    st.builds(lambda x, y, z: bp.Accel(x * bp.ACCEL_LSB_MPS2, y * bp.ACCEL_LSB_MPS2,
                                       z * bp.ACCEL_LSB_MPS2), i32, i32, i32),
    st.builds(lambda p, t: bp.Pressure(p * bp.PRESSURE_LSB_PA, t * bp.TEMPERATURE_LSB_C),
              u32, i16),
    st.builds(lambda p, q, r: bp.AngularRate(p * bp.RATE_LSB_RADPS, q * bp.RATE_LSB_RADPS,
                                             r * bp.RATE_LSB_RADPS), i32, i32, i32),
    st.builds(lambda x, y, s, src, q: bp.PositionFix(x * bp.POSITION_LSB_M, y * bp.POSITION_LSB_M,
                                                     s * bp.POSITION_STD_LSB_M, src, q),
              i32, i32, st.integers(0, 0xFFFE), st.sampled_from(bp.PositionSource),
              st.integers(0, 100)),
    st.builds(lambda fw, v, fl, errs, up: bp.BoardStatus(
        fw[0], fw[1], fw[2], fw[3], v * bp.SUPPLY_LSB_V, bp.BoardFlag(fl), *errs, up),  # type: ignore[call-arg]
        st.tuples(u8, u8, u8, u8), u16, st.integers(0, 0x1FF), st.tuples(*[u16] * 6), u32),
)

frames_in = st.tuples(messages, u32)  # message, board time (µs)


def encode_all(items: list[tuple[bp.BoardMessage, int]], seq0: int) -> tuple[list[bytes],
                                                                             list[BoardFrame]]:
    wires, expected = [], []
    for k, (msg, t_us) in enumerate(items):
        seq = (seq0 + k) % bp.SEQ_MODULUS
        wires.append(bp.encode(msg, seq, t_us))
        expected.append(BoardFrame(seq, t_us, msg))
    return wires, expected


@given(st.lists(frames_in, max_size=30), u16)
def test_round_trip(items: list[tuple[bp.BoardMessage, int]], seq0: int) -> None:
    wires, expected = encode_all(items, seq0)
    dec = BoardDecoder()
    assert dec.feed(b"".join(wires)) == expected
    assert dec.stats.ok == len(items)
    assert dec.stats.rejected == 0
    assert dec.stats[DecodeEvent.SEQUENCE_GAP] == 0


@given(st.lists(frames_in, min_size=1, max_size=20), st.data())
def test_arbitrary_chunking_gives_same_frames(items: list[tuple[bp.BoardMessage, int]],
                                              data: st.DataObject) -> None:
    wires, expected = encode_all(items, 0)
    stream = b"".join(wires)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=40)))
    dec = BoardDecoder()
    got: list[BoardFrame] = []
    prev = 0
    for c in [*cuts, len(stream)]:
        got += dec.feed(stream[prev:c])
        prev = c
    assert got == expected
    assert dec.buffered == 0


@given(st.lists(st.tuples(st.binary(max_size=60), frames_in), min_size=1, max_size=12),
       st.binary(max_size=60))
def test_garbage_between_frames(chunks: list[tuple[bytes, tuple[bp.BoardMessage, int]]],
                                tail: bytes) -> None:
    """A frame survives iff a delimiter precedes it; garbage glued to it makes it lost."""
    stream = b""
    expected = []
    for k, (garbage, (msg, t_us)) in enumerate(chunks):
        stream += garbage
        if stream == b"" or stream.endswith(b"\x00"):
            expected.append(BoardFrame(k, t_us, msg))
        stream += bp.encode(msg, k, t_us)
    stream += tail
    dec = BoardDecoder()
    assert dec.feed(stream) == expected
    assert dec.stats.ok == len(expected)


@given(frames_in, frames_in, st.binary(min_size=1, max_size=40), st.data())
def test_garbage_inside_frame_loses_only_that_frame(
    first: tuple[bp.BoardMessage, int], second: tuple[bp.BoardMessage, int], garbage: bytes,
    data: st.DataObject,
) -> None:
    bad = bp.encode(first[0], 1, first[1])
    good = bp.encode(second[0], 2, second[1])
    k = data.draw(st.integers(1, len(bad) - 2))  # before the last byte of frame content
    dec = BoardDecoder()
    got = dec.feed(bad[:k] + garbage + bad[k:] + good)
    assert got == [BoardFrame(2, second[1], second[0])]
    assert dec.stats.rejected >= 1


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(frames_in, frames_in, u16)
def test_every_single_bit_flip_is_rejected(
    victim: tuple[bp.BoardMessage, int], neighbour: tuple[bp.BoardMessage, int], seq: int
) -> None:
    """No single-bit error anywhere in a frame (delimiter included) is ever accepted."""
    wire = bp.encode(victim[0], seq, victim[1])
    good_seq = (seq + 7) % bp.SEQ_MODULUS
    good = bp.encode(neighbour[0], good_seq, neighbour[1])
    expected = [BoardFrame(good_seq, neighbour[1], neighbour[0])]
    for bit in range(8 * len(wire)):
        flipped = bytearray(wire)
        flipped[bit // 8] ^= 1 << (bit % 8)
        dec = BoardDecoder()
        got = dec.feed(b"\x00" + bytes(flipped) + b"\x00" + good)
        assert got == expected, f"bit {bit} of {wire.hex(' ')}"
        assert dec.stats.ok == 1


@given(frames_in, frames_in)
def test_truncated_frames_are_rejected(victim: tuple[bp.BoardMessage, int],
                                       neighbour: tuple[bp.BoardMessage, int]) -> None:
    wire = bp.encode(victim[0], 1, victim[1])
    good = bp.encode(neighbour[0], 2, neighbour[1])
    for k in range(1, len(wire) - 1):
        dec = BoardDecoder()
        got = dec.feed(wire[:k] + b"\x00" + good)
        assert got == [BoardFrame(2, neighbour[1], neighbour[0])]
        assert dec.stats.rejected == 1


@given(st.lists(st.binary(max_size=3000), max_size=20))
def test_never_raises_and_stays_bounded(chunks: list[bytes]) -> None:
    dec = BoardDecoder()
    total = 0
    for c in chunks:
        frames = dec.feed(c)
        total += len(c)
        assert isinstance(frames, list)
        assert dec.buffered <= bp.MAX_FRAME_LEN
    assert dec.stats.bytes_in == total


@given(st.lists(st.binary(min_size=1, max_size=4096).map(lambda b: b.replace(b"\x00", b"\x01")),
                min_size=1, max_size=8), frames_in)
def test_endless_garbage_without_delimiter(chunks: list[bytes],
                                           item: tuple[bp.BoardMessage, int]) -> None:
    dec = BoardDecoder()
    for c in chunks:
        assert dec.feed(c) == []
        assert dec.buffered <= bp.MAX_FRAME_LEN
    good = bp.encode(item[0], 3, item[1])
    assert dec.feed(b"\x00" + good) == [BoardFrame(3, item[1], item[0])]


def test_megabytes_of_garbage_then_resync() -> None:
    dec = BoardDecoder()
    junk = bytes(range(1, 256)) * 16  # 4080 bytes, no 0x00
    for _ in range(1000):  # ≈ 4 MB
        assert dec.feed(junk) == []
        assert dec.buffered <= bp.MAX_FRAME_LEN
    assert dec.stats[DecodeEvent.LENGTH] == 1  # one over-long "frame", counted once
    assert dec.stats.bytes_discarded >= 4_000_000
    frame = bp.encode(bp.Heading(1.0), 0, 0)
    assert len(dec.feed(b"\x00" + frame)) == 1


@given(frames_in, st.data())
def test_changed_data_byte_counts_crc(item: tuple[bp.BoardMessage, int],
                                      data: st.DataObject) -> None:
    """Changing one non-overhead COBS byte to another non-zero value is a CRC rejection."""
    wire = bytearray(bp.encode(item[0], 1, item[1]))
    m = len(wire) - 1 - bp.TRAILER_LEN
    code_positions = set()
    i = 0
    while i < m:
        code_positions.add(i)
        i += wire[i]
    candidates = [j for j in range(m) if j not in code_positions]
    j = data.draw(st.sampled_from(candidates))
    new = data.draw(st.integers(1, 255).filter(lambda v: v != wire[j]))
    wire[j] = new
    dec = BoardDecoder()
    assert dec.feed(bytes(wire)) == []
    assert dec.stats[DecodeEvent.CRC] == 1
    assert dec.stats.rejected == 1


@given(st.integers(0, 255).filter(lambda v: v != bp.PROTOCOL_VERSION), u8,
       st.binary(max_size=40))
def test_wrong_version_counts_version(version: int, mtype: int, payload: bytes) -> None:
    body = bytes([version, mtype]) + bytes(6) + payload
    dec = BoardDecoder()
    assert dec.feed(bp.frame_body(body)) == []
    assert dec.stats[DecodeEvent.VERSION] == 1


@given(u8.filter(lambda t: t not in {int(m) for m in bp.MessageType}), st.binary(max_size=40))
def test_unknown_type_counts_unknown(mtype: int, payload: bytes) -> None:
    body = bytes([bp.PROTOCOL_VERSION, mtype]) + bytes(6) + payload
    dec = BoardDecoder()
    assert dec.feed(bp.frame_body(body)) == []
    assert dec.stats[DecodeEvent.UNKNOWN_TYPE] == 1


@given(st.sampled_from(bp.MessageType), st.binary(max_size=40))
def test_wrong_payload_size_counts_length(mtype: bp.MessageType, payload: bytes) -> None:
    body = bytes([bp.PROTOCOL_VERSION, mtype]) + bytes(6) + payload
    if len(body) + 1 + bp.TRAILER_LEN + 1 == bp.wire_length(mtype):
        return
    dec = BoardDecoder()
    assert dec.feed(bp.frame_body(body)) == []
    assert dec.stats[DecodeEvent.LENGTH] == 1


@given(st.lists(frames_in, min_size=2, max_size=20), st.data())
def test_dropped_frames_counted_as_gaps(items: list[tuple[bp.BoardMessage, int]],
                                        data: st.DataObject) -> None:
    wires, expected = encode_all(items, 65530)
    keep = data.draw(st.lists(st.booleans(), min_size=len(items), max_size=len(items)))
    dec = BoardDecoder()
    got = dec.feed(b"".join(w for w, k in zip(wires, keep, strict=True) if k))
    kept = [e for e, k in zip(expected, keep, strict=True) if k]
    assert got == kept
    idx = [i for i, k in enumerate(keep) if k]
    gaps = sum(1 for a, b in itertools.pairwise(idx) if b != a + 1)
    lost = sum(b - a - 1 for a, b in itertools.pairwise(idx))
    assert dec.stats[DecodeEvent.SEQUENCE_GAP] == gaps
    assert dec.stats.frames_lost == lost


@given(messages)
def test_decoded_messages_equal_constructed(msg: bp.BoardMessage) -> None:
    """The decoder's fast constructors build objects equal to (and as frozen as) normal ones."""
    (frame,) = BoardDecoder().feed(bp.encode(msg, 0, 0))
    again = type(frame.message)(*(getattr(frame.message, f) for f in frame.message.__slots__))
    assert frame.message == again == msg
    assert hash(frame.message) == hash(again)
    assert repr(frame.message) == repr(again)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(frame.message, frame.message.__slots__[0], 1.0)


def test_every_message_type_has_a_strategy() -> None:
    """Each branch of ``messages`` is drawn, by construction (a sample of the union could
    miss a type by chance)."""
    seen: set[bp.MessageType] = set()
    for branch in messages.original_strategies:  # type: ignore[attr-defined]

        @settings(max_examples=1, database=None)
        @given(branch)
        def collect(msg: bp.BoardMessage) -> None:
            seen.add(msg.TYPE)

        collect()
    assert seen == set(bp.MessageType)


@given(st.binary(max_size=600))
def test_c_cobs_agrees_with_the_reference_byte_for_byte(raw: bytes) -> None:
    enc = bp.cobs_encode(raw)
    assert enc == bp.cobs_encode_reference(raw)
    assert bp.cobs_decode(enc) == bp.cobs_decode_reference(enc) == raw


@given(st.binary(min_size=1, max_size=300))
def test_c_cobs_rejects_what_the_reference_rejects(junk: bytes) -> None:
    assert bp.cobs_decode(junk) == bp.cobs_decode_reference(junk)
