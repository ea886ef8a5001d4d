"""Eight thruster drivers written from docs/protocol.md §2 alone (version 2): not from
``hil_sim`` nor ``firmware_iface``, to check the service against a reading of the document
that the simulator does not share. Bit packing, CRC-8, counters, states and watchdogs are
coded here from the page's tables and rules; only python-can carries the frames.

Its rotors are not the vehicle file's: a time constant of 70 ms (the config says 50 ms) and
a speed loop that settles 2 % short of the set-point, as a real driver might.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can

# --- §2.2, §2.3: identifiers and layouts -------------------------------------------------
HEARTBEAT = 0x010
CMD_A, CMD_B = 0x100, 0x101
STATUS0 = 0x180
VERSION = 2
BOOT, DISARMED, ARMED, WATCHDOG, FAULT = 0, 1, 2, 3, 4  # DRV_STATE
T_BOOT, T_STANDBY, T_ACTIVE, T_FAULT, T_ESTOP = 0, 1, 2, 3, 4  # TOP_STATE
FLT_WATCHDOG, FLT_CMD_REJECTED = 1 << 5, 1 << 6  # bits 53, 54 = fault byte bits 5, 6
# --- §2.6: times ---------------------------------------------------------------------------
BOOT_S = 0.200  # "at most 200 ms": the strictest reading is the longest
COMMAND_WATCHDOG_S = 0.250
HEARTBEAT_TIMEOUT_S = 0.350
STATUS_PERIOD_S = 0.050
RATING_RPS = 60.0
TAU_S = 0.070  # this driver's rotor (not the vehicle file's 50 ms)


def crc8_j1850(data: bytes, crc: int = 0xFF) -> int:
    """§2.4: poly 0x1D, init 0xFF, not reflected; the caller xors 0xFF."""
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def checksum(frame_id: int, data: bytes) -> int:
    return crc8_j1850(data[:7], crc8_j1850(frame_id.to_bytes(2, "little"))) ^ 0xFF


def bits(word: int, start: int, length: int, signed: bool = False) -> int:
    """Intel order: bit k of the payload is bit (k mod 8) of byte k // 8."""
    v = (word >> start) & ((1 << length) - 1)
    if signed and v >> (length - 1):
        v -= 1 << length
    return v


@dataclass
class Node:
    """One driver, §2.5-2.6."""

    node: int
    state: int = BOOT
    boot_until: float = BOOT_S
    reference: int | None = None  # counter reference (§2.5 step 2)
    armable: bool = False
    setpoint: float = 0.0  # rev/s
    last_valid: float = -math.inf
    hb_t: float = -math.inf  # last good heartbeat
    hb_runs: bool = False  # it let the driver run (ACTIVE, our version)
    hb_stop: bool = False  # it was a stop heartbeat
    faults: int = 0
    speed: float = 0.0  # rotor, rev/s
    counter: int = 0  # status COUNTER: 0 in the first status after a reset
    next_status: float = STATUS_PERIOD_S  # "every 50 ms from the first 50 ms after a reset"
    powered: bool = True
    accepted: int = 0
    log: list[str] = field(default_factory=list)

    def reset(self, now: float) -> None:
        self.state, self.boot_until = BOOT, now + BOOT_S
        self.reference, self.armable, self.setpoint = None, False, 0.0
        self.last_valid, self.hb_t, self.hb_runs, self.hb_stop = -math.inf, -math.inf, False, False
        self.faults, self.counter, self.next_status = 0, 0, now + STATUS_PERIOD_S

    def trip(self) -> None:
        self.setpoint = 0.0
        self.state = WATCHDOG
        self.faults |= FLT_WATCHDOG
        self.armable = False

    def tick(self, now: float) -> None:
        if self.state == BOOT:
            if now >= self.boot_until:
                self.state = DISARMED  # "no counter reference, not armable, no heartbeat"
            return
        if self.state == ARMED and (now - self.last_valid > COMMAND_WATCHDOG_S
                                    or now - self.hb_t > HEARTBEAT_TIMEOUT_S):  # fmt: skip
            self.trip()

    def heartbeat(self, data: bytes, now: float) -> None:
        self.tick(now)
        if self.state == BOOT or checksum(HEARTBEAT, data) != data[7]:
            return
        w = int.from_bytes(data, "little")
        state, version = bits(w, 0, 4), bits(w, 8, 8)
        self.hb_t = now
        self.hb_runs = state == T_ACTIVE and version == VERSION
        self.hb_stop = version != VERSION or state not in (T_STANDBY, T_ACTIVE)
        if self.hb_stop:
            if self.state != FAULT:
                self.trip()
        elif not self.hb_runs and self.state == ARMED:
            self.trip()  # STANDBY stops an armed driver

    def command(self, frame_id: int, data: bytes, now: float) -> None:
        self.tick(now)
        if self.state == BOOT:
            return  # "ignores every frame it receives"
        w = int.from_bytes(data, "little")
        k = (self.node - 1) % 4
        raws = [bits(w, 12 * j, 12, signed=True) for j in range(4)]
        bad_speed = any(abs(r) > 2000 for r in raws)
        if len(data) != 8 or checksum(frame_id, data) != data[7] or bad_speed:
            self.faults |= FLT_CMD_REJECTED  # step 1: the reference is not changed
            return
        counter = bits(w, 52, 4)
        if self.reference is None:
            self.reference = counter  # step 2: sync, not acted upon
            return
        d = (counter - self.reference) % 16
        self.reference = counter
        if not 1 <= d <= 3:
            self.faults |= FLT_CMD_REJECTED  # repeat or stale
            return
        self.faults &= ~FLT_CMD_REJECTED
        self.accepted += 1
        arm = bits(w, 48 + k, 1)
        speed = raws[k] * 0.05
        if not arm:
            self.setpoint = 0.0
            if self.state == FAULT and self.faults & ~(FLT_WATCHDOG | FLT_CMD_REJECTED):
                return
            if self.hb_stop:
                self.trip()
                return
            self.state = DISARMED
            self.faults &= ~FLT_WATCHDOG
            self.armable = True
        elif self.state == ARMED or (self.state == DISARMED and self.armable and self.hb_runs
                                     and now - self.hb_t <= HEARTBEAT_TIMEOUT_S):  # fmt: skip
            if self.state != ARMED:
                self.log.append(f"{now:.3f} ARMED")
            self.state = ARMED
            self.setpoint = max(-RATING_RPS, min(RATING_RPS, speed))
            self.last_valid = now

    def status(self) -> bytes:
        """§2.3 THR_STATUS_n (no checksum; bit 59 reserved, 0)."""
        raw_speed = max(-32768, min(32767, round(self.speed / 0.01)))
        current = 0.5 * abs(self.speed) / 10.0  # A, any plausible value
        w = raw_speed & 0xFFFF
        w |= (round(current / 0.02) & 0xFFF) << 16
        w |= (round(24.0 / 0.02) & 0xFFF) << 28
        w |= (25 + 40) << 40
        w |= (self.faults & 0xFF) << 48
        w |= (self.state & 0x7) << 56
        w |= (self.counter & 0xF) << 60
        self.counter = (self.counter + 1) % 16
        return w.to_bytes(8, "little")


class DocDrivers:
    """The eight drivers on ``bus``; :meth:`step` with the time (s) every millisecond or so.
    Powered up at the first step (BOOT)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.nodes = [Node(n) for n in range(1, 9)]
        self._t = math.nan

    def power(self, node: int, on: bool, now: float) -> None:
        """Cut or restore one driver's power (a reset when it returns)."""
        n = self.nodes[node - 1]
        if on and not n.powered:
            n.reset(now)
        n.powered = on
        if not on:
            n.setpoint = 0.0

    def states(self) -> list[int]:
        return [n.state if n.powered else -1 for n in self.nodes]

    def step(self, now: float, dt: float) -> None:
        if math.isnan(self._t):
            for n in self.nodes:
                n.reset(now)
        self._t = now
        while (m := self.bus.recv(timeout=0.0)) is not None:
            if m.is_extended_id or m.dlc != 8:
                continue
            data = bytes(m.data)
            for n in self.nodes:
                if not n.powered:
                    continue
                if m.arbitration_id == HEARTBEAT:
                    n.heartbeat(data, now)
                elif m.arbitration_id == (CMD_A if n.node <= 4 else CMD_B):
                    n.command(m.arbitration_id, data, now)
        a = 1.0 - math.exp(-dt / TAU_S) if dt > 0 else 0.0
        for n in self.nodes:
            if not n.powered:
                n.speed *= 1.0 - a  # freewheels down
                continue
            n.tick(now)
            target = 0.98 * n.setpoint if n.state == ARMED else 0.0
            n.speed += a * (target - n.speed)
            if now >= n.next_status - 1e-9:
                n.next_status += STATUS_PERIOD_S
                self.bus.send(can.Message(arbitration_id=STATUS0 + n.node, data=n.status(),
                                          is_extended_id=False), timeout=0.01)  # fmt: skip
