"""Fuzz campaign of the sensor board decoder (docs/protocol.md §1.6), with a figure.

A stream of random valid frames (every type, random raw payloads) interleaved with
mutations — 1–3 bit flips, truncations, duplicated and reordered frames, wrong versions,
unknown types, garbage bursts with and without delimiters — is fed to one
:class:`BoardDecoder` in random chunk sizes. Checked:

* no exception;
* every delivered frame is one that was actually encoded (exact ``BoardFrame`` match, in
  stream order: a decoded frame must be the next intact frame or a later one);
* every intact frame preceded by a delimiter is delivered, i.e. after any corruption the
  decoder resynchronises within one frame (the frame the garbage ran into may be lost);
* the decoder's buffer never exceeds ``MAX_FRAME_LEN`` (checked after every chunk), and the
  traced heap does not grow.

    python -m tests.reliability.fuzz_serial --bytes 10000000 [--seed N] [--json]
"""

from __future__ import annotations

import argparse
import json
import random
import struct
import sys
import time
import tracemalloc
from dataclasses import asdict, dataclass, field

from firmware_iface import board_protocol as bp
from firmware_iface.board_protocol import BoardDecoder, BoardFrame, MessageType

PAYLOAD = {mt: bp.wire_length(mt) - 14 for mt in MessageType}
_HDR = struct.Struct("<BBHI")
KINDS = ("valid", "flip", "truncate", "duplicate", "reorder", "version", "unknown_type",
         "garbage", "garbage_nz")  # fmt: skip
WEIGHTS = (50, 12, 6, 6, 6, 4, 3, 8, 5)


@dataclass
class FuzzReport:
    seed: int
    bytes_fed: int = 0
    chunks: int = 0
    frames_encoded: int = 0  # intact valid frames put on the wire
    frames_required: int = 0  # of those, preceded by a delimiter: must be delivered
    frames_delivered: int = 0
    corrupted_accepted: int = 0
    required_missed: int = 0
    exceptions: int = 0
    max_buffered: int = 0
    heap_growth_B: int = 0
    mutations: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    decoder_stats: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return (self.exceptions == 0 and self.corrupted_accepted == 0
                and self.required_missed == 0 and self.max_buffered <= bp.MAX_FRAME_LEN
                and self.heap_growth_B < 256 * 1024)  # fmt: skip


class StreamGen:
    """Random frames and mutations; remembers every intact frame it emitted."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.seq = rng.randrange(65536)
        self.check = BoardDecoder()
        self.last_zero = True  # the previous byte on the wire was a delimiter
        # (frame, required) for every intact valid frame, in stream order
        self.emitted: list[tuple[BoardFrame, bool]] = []
        self.recent: list[bytes] = []

    def _body(self, version: int = bp.PROTOCOL_VERSION, mtype: int | None = None) -> bytes:
        rng = self.rng
        mt = MessageType(rng.choice(list(MessageType))) if mtype is None else None
        t = mt.value if mt is not None else mtype
        size = PAYLOAD[mt] if mt is not None else rng.randrange(0, 24)
        payload = rng.randbytes(size)
        if mt is MessageType.ATTITUDE and rng.random() < 0.9:  # mostly in-range pitch
            payload = payload[:2] + struct.pack("<h", rng.randint(-16384, 16384))
        hdr = _HDR.pack(version, t, self.seq, rng.getrandbits(32))
        self.seq = (self.seq + 1) & 0xFFFF
        return hdr + payload

    def valid_frame(self) -> tuple[bytes, BoardFrame]:
        while True:
            wire = bp.frame_body(self._body())
            out = self.check.feed(wire)
            if out:
                return wire, out[0]

    def _put_valid(self, wire: bytes, frame: BoardFrame, out: list[bytes]) -> None:
        self.emitted.append((frame, self.last_zero))
        out.append(wire)
        self.last_zero = True

    def segment(self, kind: str, out: list[bytes]) -> None:
        rng = self.rng
        if kind == "valid":
            w, f = self.valid_frame()
            self._put_valid(w, f, out)
            self.recent.append(w)
            self.recent = self.recent[-4:]
            return
        if kind in ("duplicate", "reorder"):
            if not self.recent:
                return
            if kind == "duplicate":
                w = rng.choice(self.recent)
                f = self.check.feed(w)[0]
                self._put_valid(w, f, out)
            else:
                a, fa = self.valid_frame()
                b, fb = self.valid_frame()
                self._put_valid(b, fb, out)  # sent in the wrong order
                self._put_valid(a, fa, out)
            return
        if kind == "flip":
            w = bytearray(self.valid_frame()[0])
            for bit in rng.sample(range(8 * len(w)), rng.randint(1, 3)):  # distinct bits
                w[bit >> 3] ^= 1 << (bit & 7)
            data = bytes(w)
        elif kind == "truncate":
            w = self.valid_frame()[0]
            data = w[: rng.randrange(1, len(w) - 1)]  # the delimiter is cut off too
        elif kind == "version":
            data = bp.frame_body(self._body(version=rng.choice([0, 2, 3, 0x7F, 0xFF])))
        elif kind == "unknown_type":
            data = bp.frame_body(self._body(mtype=rng.choice([0, 7, 8, 0x11, 0x80, 0xFF])))
        elif kind == "garbage":
            data = rng.randbytes(rng.randint(1, 600))
        else:  # garbage without a single delimiter (the over-long path)
            data = bytes(b | 1 for b in rng.randbytes(rng.randint(100, 2000)))
        out.append(data)
        self.last_zero = data.endswith(b"\x00")


def run(n_bytes: int, seed: int = 1, trace_heap: bool = True) -> FuzzReport:
    rng = random.Random(seed)
    gen = StreamGen(rng)
    rep = FuzzReport(seed=seed)
    dec = BoardDecoder()
    delivered: list[BoardFrame] = []
    t0 = time.perf_counter()
    heap0 = 0
    block = 1 << 16
    emitted_pos = 0
    while rep.bytes_fed < n_bytes:
        parts: list[bytes] = []
        size = 0
        while size < block:
            kind = rng.choices(KINDS, WEIGHTS)[0]
            rep.mutations[kind] += 1
            n0 = len(parts)
            gen.segment(kind, parts)
            size += sum(len(p) for p in parts[n0:])
        data = b"".join(parts)
        i = 0
        while i < len(data):
            n = rng.choice((1, 7, 64, 300, 4096, 16384))
            try:
                delivered.extend(dec.feed(data[i : i + n]))
            except Exception:  # the contract: never raises
                rep.exceptions += 1
            rep.chunks += 1
            rep.max_buffered = max(rep.max_buffered, dec.buffered)
            i += n
        rep.bytes_fed += len(data)
        # match what was delivered against what was emitted, in order
        emitted = gen.emitted
        for f in delivered:
            j = emitted_pos
            while j < len(emitted) and emitted[j][0] != f:
                j += 1
            if j == len(emitted):
                rep.corrupted_accepted += 1
                continue
            # a duplicate of a frame that was itself lost: take the later, required copy
            k = j + 1
            while not emitted[j][1] and k < min(len(emitted), j + 8):
                if emitted[k][0] == f:
                    j = k
                elif emitted[k][1]:
                    break
                k += 1
            rep.required_missed += sum(1 for _, req in emitted[emitted_pos:j] if req)
            emitted_pos = j + 1
        rep.frames_delivered += len(delivered)
        delivered.clear()
        # keep the bookkeeping bounded: anything before the match point is settled, except
        # the last frame (it may still be completed by the next block's first delimiter)
        keep = max(emitted_pos, len(emitted) - 1)
        rep.required_missed += sum(1 for _, req in emitted[emitted_pos:keep] if req)
        rep.frames_encoded += keep
        rep.frames_required += sum(1 for _, req in emitted[:keep] if req)
        del emitted[:keep]
        emitted_pos = 0
        if trace_heap and rep.bytes_fed >= n_bytes // 10 and not heap0:
            tracemalloc.start()
            heap0 = tracemalloc.get_traced_memory()[0]
    if trace_heap and tracemalloc.is_tracing():
        rep.heap_growth_B = max(0, tracemalloc.get_traced_memory()[0] - heap0)
        tracemalloc.stop()
    rep.frames_encoded += len(gen.emitted)
    rep.decoder_stats = dec.stats.as_dict()
    rep.seconds = round(time.perf_counter() - t0, 2)
    return rep


def run_segments(kinds: list[str], seed: int, chunk_sizes: list[int]) -> FuzzReport:
    """One short stream made of ``kinds`` (for hypothesis, which shrinks the list)."""
    gen = StreamGen(random.Random(seed))
    rep = FuzzReport(seed=seed)
    parts: list[bytes] = []
    for k in kinds:
        rep.mutations[k] += 1
        gen.segment(k, parts)
    data = b"".join(parts) + b"\x00"  # a final delimiter completes the last frame
    dec = BoardDecoder()
    delivered: list[BoardFrame] = []
    i, c = 0, 0
    while i < len(data):
        n = chunk_sizes[c % len(chunk_sizes)] if chunk_sizes else len(data)
        delivered.extend(dec.feed(data[i : i + n]))
        rep.max_buffered = max(rep.max_buffered, dec.buffered)
        i, c = i + n, c + 1
    emitted, pos = gen.emitted, 0
    for f in delivered:
        j = pos
        while j < len(emitted) and emitted[j][0] != f:
            j += 1
        if j == len(emitted):
            rep.corrupted_accepted += 1
            continue
        k = j + 1
        while not emitted[j][1] and k < min(len(emitted), j + 8):
            if emitted[k][0] == f:
                j = k
            elif emitted[k][1]:
                break
            k += 1
        rep.required_missed += sum(1 for _, req in emitted[pos:j] if req)
        pos = j + 1
    rep.required_missed += sum(1 for _, req in emitted[pos:] if req)
    rep.frames_encoded = len(emitted)
    rep.frames_required = sum(1 for _, req in emitted if req)
    rep.frames_delivered = len(delivered)
    rep.bytes_fed = len(data)
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.reliability.fuzz_serial",
                                 description=__doc__.splitlines()[0])  # fmt: skip
    ap.add_argument("--bytes", type=int, default=10_000_000, help="bytes to feed (default 1e7)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print one JSON object only")
    a = ap.parse_args(argv)
    rep = run(a.bytes, a.seed)
    d = asdict(rep) | {"ok": rep.ok}
    if not a.json:
        print(f"serial fuzz: {rep.bytes_fed} bytes in {rep.chunks} chunks, {rep.seconds} s; "
              f"{rep.frames_encoded} intact frames, {rep.frames_delivered} delivered, "
              f"{rep.frames_required - rep.required_missed}/{rep.frames_required} required; "
              f"{rep.exceptions} exceptions, {rep.corrupted_accepted} corrupted accepted, "
              f"max buffer {rep.max_buffered} B, heap growth {rep.heap_growth_B} B: "
              f"{'PASS' if rep.ok else 'FAIL'}")  # fmt: skip
    print(json.dumps(d))
    return 0 if rep.ok else 1


if __name__ == "__main__":
    sys.exit(main())
