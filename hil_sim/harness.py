"""A scripted board on a real pseudo-terminal and emulated drivers on a python-can
``virtual`` bus, around a real :class:`ControlService` on a stepped clock.

The tests drive the service with it and ``rov-bench`` times its cycle: the scripted board
writes exactly the frames a test asks for, where :class:`hil_sim.simulator.HilSimulator`
simulates a vehicle."""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import itertools
import math
import os
import termios
import time
import tty
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from controller.config import SystemConfig, load_system_config
from controller.service.loop import ControlService
from firmware_iface.board_protocol import (
    Accel,
    Attitude,
    BoardMessage,
    Heading,
    PositionFix,
    PositionSource,
    Pressure,
    encode,
)
from firmware_iface.can_link import CanLink
from firmware_iface.pair_bus import SocketPairBus, socket_pair
from firmware_iface.serial_link import SerialLink
from firmware_iface.thruster_protocol import CMD_A_ID, CMD_B_ID, ThrusterBusDecoder, ThrusterCommand
from hil_sim.driver_emulation import DriverEmulation, RogueCommander

_ids = itertools.count()
RHO_G = 1025.0 * 9.80665
P_SURFACE = 101325.0


class StepClock:
    """The service's clock, stepped by the test."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


class PtyBoard:
    """The board's end of a pseudo-terminal: frames written here reach the service's port.

    Its clock reads ``t − clock_origin_s + clock_jump_s`` (s) at harness time ``t``:
    :meth:`reset` restarts it (and ``seq``) at 0, ``clock_jump_s`` shifts it."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.seq = 0
        self.written = 0
        self.clock_origin_s = 0.0
        self.clock_jump_s = 0.0
        #: board stamp (µs) → harness time it was measured at, for the last frames sent
        self.measured: dict[int, float] = {}

    def board_us(self, t: float) -> int:
        """The board's clock (µs, u32) at harness time ``t`` (s)."""
        return round((t - self.clock_origin_s + self.clock_jump_s) * 1e6) & 0xFFFFFFFF

    def reset(self, t: float) -> None:
        """A board reset at ``t`` (s): seq and clock restart at 0, a 0x00 delimiter first."""
        self.seq = 0
        self.clock_origin_s = t
        self.clock_jump_s = 0.0
        os.write(self.master, b"\x00")

    def frame(self, msg: BoardMessage, t: float) -> bytes:
        """``msg`` encoded as the board sends it at ``t`` (s): its sequence number and its
        clock's timestamp taken; not written."""
        us = self.board_us(t)
        if len(self.measured) > 4096:
            self.measured.clear()
        self.measured[us] = t
        data = encode(msg, self.seq, us)
        self.seq = (self.seq + 1) & 0xFFFF
        return data

    def send(self, msg: BoardMessage, t: float) -> None:
        self.write(self.frame(msg, t))

    def write(self, data: bytes) -> None:
        """Encoded frames onto the pty, counted in :attr:`written`."""
        os.write(self.master, data)
        self.written += len(data)

    def send_raw(self, data: bytes) -> None:
        os.write(self.master, data)

    def pending(self) -> int:
        """Bytes waiting in the tty input queue (not yet read by the service)."""
        buf = fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, "little")

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@dataclass
class Truth:
    """What the scripted board reports (the 'vehicle')."""

    depth_m: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    heading: float = 0.0
    x: float = 0.0
    y: float = 0.0
    send: dict[str, bool] = field(
        default_factory=lambda: {
            "pressure": True, "attitude": True, "heading": True, "accel": True,
            "position": True,
        }
    )  # fmt: skip
    pressure_override_Pa: float | None = None
    # sensor noise (a real sensor never repeats itself exactly; the estimator rejects a stream
    # that does as frozen): Pa, rad, rad, m/s², m
    noise: tuple[float, float, float, float, float] = (5.0, 2e-4, 5e-4, 5e-3, 5e-3)


#: the CAN buses service and emulated drivers can share in one process: a point-to-point
#: socket pair (one system call a frame, nothing handed back to its sender, as SocketCAN)
#: or python-can's ``virtual`` (every node on one channel; a deep copy a frame per receiver)
IN_PROCESS_BUSES = ("socketpair", "virtual")


class Harness:
    """Service + board + drivers, advanced in lockstep by :meth:`step`."""

    def __init__(
        self, cfg: SystemConfig | None = None, *, sniff: bool = True, bus: str = "virtual",
        **service_overrides: Any,
    ) -> None:
        """``sniff``: a third bus that records the commands (tests); off for benchmarks,
        where it would double python-can virtual's per-receiver copy of every frame.
        ``bus``: one of :data:`IN_PROCESS_BUSES`; the sniffer needs ``"virtual"`` (a socket
        pair has two ends)."""
        if bus not in IN_PROCESS_BUSES:
            raise ValueError(f"Harness: bus {bus!r}: one of {', '.join(IN_PROCESS_BUSES)}")
        if bus == "socketpair" and sniff:
            raise ValueError("Harness: a socket pair is point to point: no sniffer on it "
                             "(sniff=False)")
        base = cfg or load_system_config()
        channel = f"svc-{os.getpid()}-{next(_ids)}"
        svc_cfg = dataclasses.replace(
            base.service, **{"capture_surface_pressure": False, **service_overrides}
        )
        self.cfg = dataclasses.replace(
            base,
            service=svc_cfg,
            can=dataclasses.replace(base.can, interface="virtual", channel=channel),
        )
        self.clock = StepClock()
        self.board = PtyBoard()
        self.serial = SerialLink(self.board.path, 921600)
        self.sniffer: can.BusABC | None = None
        if bus == "socketpair":
            a, b = socket_pair()
            # the drivers' end stamps what it receives in the kernel, as SocketCAN does
            svc_end, drv_end = SocketPairBus(a), SocketPairBus(b, kernel_timestamps=True)
            self.can = CanLink(bus=svc_end, send_timeout_s=0.01)
            self.driver_bus: can.BusABC = drv_end
        else:
            self.can = CanLink("virtual", channel, send_timeout_s=0.01)
            self.driver_bus = can.Bus(interface="virtual", channel=channel)
            if sniff:
                self.sniffer = can.Bus(interface="virtual", channel=channel)
        self.drivers = DriverEmulation(self.driver_bus, self.cfg.vehicle.thrusters)
        #: a second topside on the bus while set (the foreign-commander rows)
        self.rogue: RogueCommander | None = None
        self.service = ControlService(self.cfg, self.serial, self.can, self.clock)
        self.truth = Truth()
        self.decoder = ThrusterBusDecoder()
        self.commands: list[tuple[float, ThrusterCommand]] = []
        self.rng = np.random.default_rng(1234)
        self.k = 0  # board ticks (100 Hz)
        self.cycles = 0

    # the board's streams at 100 Hz (attitude, accel, position) and 50 Hz (pressure, heading)
    def _board_frames(self, t: float) -> None:
        tr, s = self.truth, self.truth.send
        n_p, n_a, n_h, n_acc, n_pos = tr.noise
        g = self.rng.standard_normal
        if s["attitude"]:
            self.board.send(Attitude(tr.roll + n_a * g(), tr.pitch + n_a * g()), t)
        if s["accel"]:
            self.board.send(Accel(n_acc * g(), n_acc * g(), -9.80665 + n_acc * g()), t)
        if s["position"] and self.k % 10 == 0:
            self.board.send(PositionFix(tr.x + n_pos * g(), tr.y + n_pos * g(), 0.1,
                                        PositionSource.USBL, 90), t)  # fmt: skip
        if self.k % 2 == 0:
            if s["pressure"]:
                p = tr.pressure_override_Pa
                if p is None:
                    p = P_SURFACE + RHO_G * tr.depth_m + n_p * g()
                self.board.send(Pressure(p, 12.0), t)
            if s["heading"]:
                self.board.send(Heading((tr.heading + n_h * g()) % (2 * math.pi)), t)

    def step(self, n: int = 1) -> None:
        """n control cycles at the service's rate, board at 100 Hz, drivers every cycle."""
        dt = self.service.dt
        every = max(1, round(self.service.rate_hz / 100.0))
        for _ in range(n):
            t = self.clock.t
            before = self.board.written
            if self.cycles % every == 0:
                self._board_frames(t)
                self.k += 1
            self.cycles += 1
            if self.board.written > before:
                self._wait_delivered()
            self.service.cycle()
            self.drivers.step(t, dt)
            if self.rogue is not None:
                self.rogue.step(t)
            self._sniff(t)
            self.clock.t = t + dt

    def _wait_delivered(self) -> None:
        t_end = time.monotonic() + 0.5
        # the pty hands bytes over asynchronously: wait until nothing is in flight
        while time.monotonic() < t_end:
            if self.board.pending() > 0:
                return
            time.sleep(0.0002)

    def _sniff(self, t: float) -> None:
        if self.sniffer is None:
            return
        while True:
            m = self.sniffer.recv(timeout=0.0)
            if m is None:
                return
            if m.arbitration_id in (CMD_A_ID, CMD_B_ID):
                c = self.decoder.decode(m.arbitration_id, bytes(m.data))
                if isinstance(c, ThrusterCommand):
                    self.commands.append((t, c))

    def last_speeds(self) -> tuple[np.ndarray, bool]:
        """The speeds (rev/s, T1..T8) of the last cycle's two frames, and whether the
        service armed any driver in each (protocol version 2: one ARM bit per node)."""
        a, b = self.last_frames()
        return np.array(a.speeds_rps + b.speeds_rps), a.armed and b.armed

    def last_frames(self) -> tuple[ThrusterCommand, ThrusterCommand]:
        """The last THR_CMD_A and THR_CMD_B on the bus."""
        a = next(c for _, c in reversed(self.commands) if c.arbitration_id == CMD_A_ID)
        b = next(c for _, c in reversed(self.commands) if c.arbitration_id == CMD_B_ID)
        return a, b

    def last_arm(self) -> np.ndarray:
        """The ARM bits (T1..T8) of the last cycle's two frames."""
        a, b = self.last_frames()
        return np.array(a.arm + b.arm)

    def settle(self, seconds: float = 1.0) -> None:
        self.step(round(seconds * self.service.rate_hz))

    def arm(self, mode_name: str = "manual") -> None:
        from controller.supervision.modes import VehicleMode

        fut = self.service.request_arm(VehicleMode(mode_name))
        self.step()
        res = fut.result(timeout=1.0)
        assert res.accepted, res.reason

    def close(self) -> None:
        self.service.shutdown()
        self._sniff(self.clock.t)
        self.can.shutdown()
        self.driver_bus.shutdown()
        if self.sniffer is not None:
            self.sniffer.shutdown()
        self.serial.close()
        self.board.close()
