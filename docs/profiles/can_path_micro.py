"""docs/benchmarks.md's table of the CAN path with and without a can.Message a frame.

Hot, one call at a time: ``time.perf_counter_ns`` around each call, the median of 5,000,
the peer's queue emptied (or refilled) between calls, outside the timing.

    python docs/profiles/can_path_micro.py          # a few seconds
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import numpy as np

from firmware_iface.can_link import CanLink
from firmware_iface.pair_bus import SocketPairBus
from firmware_iface.thruster_protocol import (
    DriverFault,
    DriverState,
    DriverStatus,
    DriverStatusEncoder,
    TopsideHeartbeatEncoder,
    TopsideState,
)


def median_us(f: Callable[[], object], between: Callable[[], object], reps: int = 5000) -> float:
    pc = time.perf_counter_ns
    s = np.empty(reps)
    for i in range(reps):
        t0 = pc()
        f()
        s[i] = pc() - t0
        between()
    return float(np.median(s)) / 1e3


def main() -> None:
    a, b = SocketPairBus.pair()
    link = CanLink(bus=a)
    speeds, arm = np.full(8, 10.0), np.ones(8, dtype=bool)

    def drain() -> None:
        while b.recv_raw() is not None:
            pass

    frame = DriverStatusEncoder().encode(
        DriverStatus(1, 10.0, 1.0, 24.0, 30.0, DriverFault.NONE, DriverState.ARMED, 1))
    status = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                         is_extended_id=False)  # fmt: skip

    def put() -> None:
        b.send(status)

    msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
    hb = TopsideHeartbeatEncoder()
    rows: list[tuple[str, float, float]] = []
    rows.append(("one frame sent on the pair", median_us(lambda: a.send(msg, 0.005), drain),
                 median_us(lambda: a.send_classic(0x100, bytes(8), 0.005), drain)))
    raw_cmd = median_us(lambda: link.send_command(speeds, arm), drain)
    put()
    raw_poll = median_us(lambda: link.poll(0.0), put)
    while a.recv_raw() is not None:
        pass
    a.set_filters([{"can_id": 0, "can_mask": 0, "extended": False}])  # passes every frame …
    assert not a.raw_frames  # … and sends the link through python-can's send and recv
    msg_cmd = median_us(lambda: link.send_command(speeds, arm), drain)
    put()
    msg_poll = median_us(lambda: link.poll(0.0), put)
    rows.append(("CanLink.send_command (both frames)", msg_cmd, raw_cmd))
    rows.append(("CanLink.poll, one status waiting", msg_poll, raw_poll))
    rows.append(("the heartbeat's encoding (cantools / table)",
                 median_us(lambda: hb.encode_with_cantools(TopsideState.ACTIVE, 3), lambda: None),
                 median_us(lambda: hb.encode(TopsideState.ACTIVE), lambda: None)))
    link.shutdown()
    b.shutdown()
    print(f"{'call':46s} {'Message':>9s} {'without':>9s}")
    for name, with_, without in rows:
        print(f"{name:46s} {with_:7.2f} µs {without:7.2f} µs")


if __name__ == "__main__":
    main()
