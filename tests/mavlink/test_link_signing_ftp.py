"""The bridge's pure parts that guard it: the UDP link's bounded, expiring peers and its
budgets; signing with one timestamp per (system, component, link); the FTP NAKs."""

from __future__ import annotations

import itertools
import socket
import struct
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.config.gcs import passphrase_to_key
from controller.gcs.ftp import ftp_reply
from controller.gcs.link import Budget, LinkError, UdpLink, open_link
from controller.gcs.signing import NEW_STREAM_WINDOW, SigningPolicy, signing_timestamp
from tests.mavlink.gcs import M

KEY = passphrase_to_key("ariana-test-key")


# ---------------------------------------------------------------------------- budgets


def test_budget_refills_at_its_rate_up_to_its_burst() -> None:
    b = Budget(rate=100.0, burst=10.0, t=0.0)
    assert sum(b.take(0.0) for _ in range(50)) == 10
    assert sum(b.take(0.05) for _ in range(50)) == 5  # 50 ms at 100/s
    assert sum(b.take(10.0) for _ in range(50)) == 10  # never more than the burst


# ---------------------------------------------------------------------------- UDP link


def link(**kw: float) -> UdpLink:
    opts = dict(max_peers=2, peer_timeout_s=1.0, peer_rate=100.0, peer_burst=10.0,
                crowd_rate=20.0, crowd_burst=5.0, now=0.0)  # fmt: skip
    opts.update(kw)
    return UdpLink(True, "127.0.0.1", 0, **opts)  # type: ignore[arg-type]


@pytest.fixture
def senders() -> Iterator[list[socket.socket]]:
    socks: list[socket.socket] = []
    yield socks
    for s in socks:
        s.close()


def sender(socks: list[socket.socket]) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    socks.append(s)
    return s


def drain(lk: UdpLink, now: float) -> list[tuple[str, int]]:
    time.sleep(0.05)  # loopback delivery
    return [d.source for d in lk.receive(now, 10_000)]


def test_no_destination_before_a_valid_packet(senders: list[socket.socket]) -> None:
    lk = link()
    addr = lk.local_address
    for _ in range(50):  # 50 new source ports, one byte each
        sender(senders).sendto(b"\x00", addr)
    got = drain(lk, 0.0)
    assert len(got) == 5 and lk.dropped == 45  # the crowd's burst, the rest dropped
    assert lk.destinations == [] and lk.peers == []
    lk.close()


def test_peers_are_bounded_and_expire(senders: list[socket.socket]) -> None:
    lk = link()
    a, b, c = (sender(senders) for _ in range(3))
    names = [s.getsockname() for s in (a, b, c)]
    assert lk.note_valid(names[0], 0.0) and lk.note_valid(names[1], 0.1)
    assert not lk.note_valid(names[2], 0.2)  # full: refused, counted
    assert lk.refused == 1 and lk.destinations == names[:2]
    assert lk.note_valid(names[0], 0.9)  # a keeps talking
    assert lk.note_valid(names[2], 1.5)  # b expired (silent 1.4 s): c takes its place
    assert sorted(lk.destinations) == sorted([names[0], names[2]])
    lk.expire(10.0)
    assert lk.destinations == []
    lk.close()


def test_a_flooding_source_cannot_take_a_peers_share(senders: list[socket.socket]) -> None:
    lk = link()
    addr = lk.local_address
    gcs, flood = sender(senders), sender(senders)
    lk.note_valid(gcs.getsockname(), 0.0)
    lk.note_valid(flood.getsockname(), 0.0)
    for _ in range(200):
        flood.sendto(b"x", addr)
    for _ in range(5):
        gcs.sendto(b"g", addr)
    got = drain(lk, 0.0)
    assert got.count(gcs.getsockname()) == 5  # all of the GCS's
    assert got.count(flood.getsockname()) == 10  # the flood's own burst, no more
    lk.close()


def test_udpout_sends_to_its_address_only(senders: list[socket.socket]) -> None:
    gcs = sender(senders)
    lk = open_link(f"udpout:127.0.0.1:{gcs.getsockname()[1]}", max_peers=2,
                   peer_timeout_s=1.0, peer_rate=10.0, peer_burst=10.0, crowd_rate=1.0,
                   crowd_burst=1.0, now=0.0)  # fmt: skip
    assert lk.destinations == [gcs.getsockname()]
    lk.expire(1e9)  # the configured GCS never expires
    assert lk.destinations == [gcs.getsockname()]
    lk.send(b"hello")
    gcs.settimeout(2.0)
    assert gcs.recvfrom(100)[0] == b"hello"
    lk.close()


@pytest.mark.parametrize("bad", ["udpout:127.0.0.1", "udpin::14550", "udpout:h:99999",
                                 "bogus:1:2", "udpin:no.such.host.invalid:1"])  # fmt: skip
def test_a_bad_address_is_a_clear_error(bad: str) -> None:
    with pytest.raises(LinkError):
        open_link(bad, max_peers=1, peer_timeout_s=1.0, peer_rate=1.0, peer_burst=1.0,
                  crowd_rate=1.0, crowd_burst=1.0, now=0.0)  # fmt: skip


# ---------------------------------------------------------------------------- signing


def signed(sysid: int, compid: int, link_id: int, ts: int) -> bytes:
    mav = M.MAVLink(None, sysid, compid)
    mav.signing.secret_key = KEY
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = ts
    return bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))


def test_one_timestamp_per_stream() -> None:
    now = 1.8e9  # s since 1970
    p = SigningPolicy(KEY, lambda: now)
    ts = signing_timestamp(now)
    gcs = signed(255, 190, 0, ts)
    assert p.check(gcs, 255, 190)
    assert not p.check(gcs, 255, 190)  # the same again: a replay
    # a key holder's stream a day ahead moves its own stream only
    ahead = signed(255, 191, 3, ts + 86400 * 100_000)
    assert p.check(ahead, 255, 191)
    assert p.check(signed(255, 190, 0, ts + 10), 255, 190)  # the GCS carries on
    assert p.check(signed(200, 1, 0, ts + 20), 200, 1)  # a new stream is let in
    assert p.next_timestamp() < ts + 1000  # ours follows our clock, not theirs
    # a new stream starting more than the window behind our clock: an old capture
    old = signed(254, 1, 0, ts - NEW_STREAM_WINDOW - 1)
    assert not p.check(old, 254, 1)
    assert p.stats.replay == 2 and p.stats.wrong_key == 0


def test_the_signature_is_checked_before_the_timestamp() -> None:
    now = 1.8e9
    p = SigningPolicy(KEY, lambda: now)
    forged = bytearray(signed(255, 190, 0, signing_timestamp(now) + 10**9))
    forged[-1] ^= 0xFF
    assert not p.check(bytes(forged), 255, 190)
    assert p.stats.wrong_key == 1 and not p.streams  # no stream recorded
    assert p.check(signed(255, 190, 0, signing_timestamp(now)), 255, 190)


def test_our_timestamps_increase_strictly() -> None:
    p = SigningPolicy(KEY, lambda: 1.8e9)
    ts = [p.next_timestamp() for _ in range(100)]
    assert all(b == a + 1 for a, b in itertools.pairwise(ts))


# ---------------------------------------------------------------------------- FTP

HDR = struct.Struct("<HBBBBBBI")


@pytest.mark.parametrize(("opcode", "reply", "error"), [
    (4, 129, 10),  # OpenFileRO: FileNotFound (MAVProxy's @PARAM/param.pck)
    (3, 129, 10),  # ListDirectory
    (6, 129, 9),  # CreateFile: FileProtected
    (5, 129, 4),  # ReadFile: InvalidSession
    (15, 129, 4),  # BurstReadFile
    (16, 129, 7),  # ListDirectoryWithTime: UnknownCommand
    (99, 129, 7),
    (1, 128, None),  # TerminateSession: ACK
    (2, 128, None),  # ResetSessions
])  # fmt: skip
def test_ftp_requests_get_their_nak(opcode: int, reply: int, error: int | None) -> None:
    name = b"@PARAM/param.pck"
    req = HDR.pack(41, 3, opcode, len(name), 0, 0, 0, 7) + name
    out = ftp_reply(req.ljust(251, b"\0"))
    assert out is not None and len(out) == 251
    seq, session, op, size, req_op, _b, _p, ofs = HDR.unpack_from(out)
    assert (seq, session, op, req_op, ofs) == (42, 3, reply, opcode, 7)
    if error is None:
        assert size == 0
    else:
        assert size == 1 and out[12] == error


def test_a_short_ftp_payload_is_not_answered() -> None:
    assert ftp_reply(b"\x01\x02") is None


# ---------------------------------------------------------------------------- tlog


def test_the_tlog_is_what_pymavlink_reads_and_stops_at_its_limit(tmp_path: Path) -> None:
    from controller.gcs.tlog import TlogWriter
    from tests.mavlink.gcs import mavutil

    mav = M.MAVLink(None, 1, 1)
    pkts = [bytes(mav.heartbeat_encode(12, 3, 0, 19, 3).pack(mav)) for _ in range(10)]
    t = TlogWriter(tmp_path / "v.tlog", max_bytes=5 * (8 + len(pkts[0])))
    for i, p in enumerate(pkts):
        t.write(1.8e9 + i, p)
    t.close()
    assert t.packets == 5 and t.dropped == 5
    log = mavutil.mavlink_connection(str(tmp_path / "v.tlog"), dialect="ardupilotmega")
    got = []
    while (m := log.recv_match()) is not None:
        got.append((m.get_type(), round(m._timestamp)))
    log.close()
    assert got == [("HEARTBEAT", round(1.8e9 + i)) for i in range(5)]
    t.write(0.0, pkts[0])  # after close: counted, no error
    assert t.dropped == 6
