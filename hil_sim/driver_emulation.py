"""The eight thruster drivers, emulated on a python-can bus (docs/protocol.md §2).

Each emulated driver runs the firmware's acceptance, arming and watchdog logic
(:class:`firmware_iface.driver_gate.DriverCommandGate`, protocol version 2, read as
strictly as the text allows): BOOT after power-up (status sent, commands ignored), rolling
counter and checksum checks, the per-node disarm → arm sequence, the 250 ms command
watchdog, the heartbeat rules (runs only under a fresh ACTIVE heartbeat of its version),
set-points clamped to the motors' 60 rev/s rating. Its rotor follows the accepted
set-point with a first-order lag, thrust is T = C_T n|n| (forward and reverse
coefficients) clipped to the thruster's force limits, and it sends THR_STATUS_n at 20 Hz
with its own counter (restarting at 0 after a reset).

Faults can be injected: a driver that goes silent, a hardware fault, a dead thruster, a
jammed rotor it does not report, a power loss and reboot, another node replaying its
status frames; :class:`RogueCommander` is a second topside on the bus. Time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can
import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.config import ThrusterConfig
from firmware_iface.driver_gate import (
    FAULTS,
    STATE,
    VERDICTS,
    CommandLayout,
    GateBank,
    setpoints_nb,
    take_command_nb,
)
from firmware_iface.pair_bus import RawFrameBus
from firmware_iface.thruster_protocol import (
    BOOT_MAX_S,
    CMD_A_ID,
    CMD_B_ID,
    HEARTBEAT_PERIOD_S,
    STATUS_PERIOD_S,
    CanFrame,
    DriverFault,
    DriverState,
    DriverStatus,
    DriverStatusEncoder,
    ThrusterBusDecoder,
    ThrusterCommand,
    ThrusterCommandEncoder,
    TopsideHeartbeat,
    TopsideHeartbeatEncoder,
    TopsideState,
    _pack_status_nb,
    load_database,
    status_id,
)

FloatArray = NDArray[np.float64]

BUS_VOLTAGE_V = 24.0  # six 24 V sealed lead-acid batteries (paper Section II)

__all__ = ["STATUS_PERIOD_S", "DriverEmulation", "DriverFaults", "RogueCommander"]


@dataclass
class DriverFaults:
    """Injected faults per node (1-based node ids)."""

    silent: set[int] = field(default_factory=set)  # sends nothing, takes no command
    dead: set[int] = field(default_factory=set)  # answers, but the propeller gives no thrust
    hardware: dict[int, DriverFault] = field(default_factory=dict)  # reported, motor stopped
    jammed: set[int] = field(default_factory=set)  # rotor blocked, not reported: speed 0
    powered_off: set[int] = field(default_factory=set)  # no power; back: a reset (BOOT)
    spoofed: set[int] = field(default_factory=set)  # silent; another node replays its status


@njit(cache=True)
def _rotors_nb(speed: FloatArray, setpoint: FloatArray, alpha: FloatArray, ct_fwd: FloatArray,
               ct_rev: FloatArray, f_min: FloatArray, f_max: FloatArray,
               thrust: FloatArray) -> None:  # fmt: skip
    """First-order lag of each rotor towards its set-point, then T = C_T n|n| clipped (N)."""
    for i in range(speed.size):
        n = speed[i] + alpha[i] * (setpoint[i] - speed[i])
        speed[i] = n
        ct = ct_fwd[i] if n >= 0.0 else ct_rev[i]
        f = ct * n * abs(n)
        thrust[i] = min(max(f, f_min[i]), f_max[i])


#: a gate's timer and the statuses are looked at from this long before they are due (s):
#: ``now − t > timeout`` and ``now > t + timeout`` may differ in the last bit, and a
#: status due on a step's time came out just after it (252 of a 30-s default run's 600)
_EVENT_MARGIN_S = 1e-9


class DriverEmulation:
    """All drivers on one bus. Call :meth:`step` every simulation step.

    The drivers power up at the first :meth:`step` and stay in BOOT for ``boot_s`` (s).
    """

    def __init__(
        self, bus: can.BusABC, thrusters: tuple[ThrusterConfig, ...], send_timeout_s: float = 0.01,
        boot_s: float = BOOT_MAX_S,
    ) -> None:
        self.bus = bus
        # frames without a can.Message each (the socket pair, or a wrapper that keeps its path)
        self._raw_bus: RawFrameBus | None = bus if isinstance(bus, RawFrameBus) else None
        self.thrusters = thrusters
        self.n = len(thrusters)
        db = load_database()
        self.decoder = ThrusterBusDecoder(db)
        self.status_encoder = DriverStatusEncoder(db)
        self.nodes = [t.node_id for t in thrusters]
        #: every driver's state, a row each in the thrusters' order (firmware_iface.driver_gate)
        self.bank = GateBank(self.nodes)
        self.gates = {node: self.bank.gate(i) for i, node in enumerate(self.nodes)}
        self._gate_list = [(i, node, self.gates[node]) for i, node in enumerate(self.nodes)]
        # a command frame's four nodes as bank rows (−1: not on this bus), per frame id
        row_of = {node: i for i, node in enumerate(self.nodes)}
        self._rows = {fid: np.array([row_of.get(first + k, -1) for k in range(4)], dtype=np.int64)
                      for fid, first in ((CMD_A_ID, 1), (CMD_B_ID, 5))}  # fmt: skip
        self._layout = CommandLayout(self.decoder)
        self._off_mask = np.zeros(self.n, dtype=np.bool_)  # the nodes without power
        self._off_masked = False
        self._status_ids = [status_id(node) for node in self.nodes]
        self.boot_s = boot_s
        self.tau_s = np.array([t.time_constant_s for t in thrusters])
        self.ct_fwd = np.array([t.ct_forward_N_per_rps2 for t in thrusters])
        self.ct_rev = np.array([t.ct_reverse_N_per_rps2 for t in thrusters])
        self.f_min = np.array([t.force_min_N for t in thrusters])
        self.f_max = np.array([t.force_max_N for t in thrusters])
        self.speed_rps = np.zeros(self.n)  # rotor speed
        self.setpoint_rps = np.zeros(self.n)
        self.thrust_N = np.zeros(self.n)
        self.faults = DriverFaults()
        self.send_timeout_s = send_timeout_s
        self._next_status = 0.0
        self._counters = dict.fromkeys(self.nodes, 0)  # THR_STATUS_n.COUNTER, per node
        self._last_status: dict[int, CanFrame] = {}  # each node's last genuine status frame
        self._off: set[int] = set()  # nodes without power at the last step
        self._powered = False
        self.commands_seen = 0
        self.send_errors = 0
        self.resets = dict.fromkeys(self.nodes, 0)  # power-ups after the first
        # the command frames taken at the last step, as received (decoded when asked for)
        self._last_frames: list[tuple[int, bytes]] = []
        self._view_decoder = ThrusterBusDecoder(db)  # theirs: the drivers' stats stay theirs
        # frames per verdict, by its code (firmware_iface.driver_gate.VERDICTS)
        self._verdict_counts = np.zeros(len(VERDICTS), dtype=np.int64)
        # no gate's set-point changes before this time (s) unless a frame, a reset, a power
        # change or a hardware fault comes: step() skips the gates' update until then
        self._gates_quiet_until = -math.inf
        self._alpha = np.zeros(self.n)  # 1 − exp(−dt/τ) for the last dt seen
        self._alpha_dt = math.nan
        _rotors_nb(np.zeros(self.n), self._alpha, self._alpha, self.ct_fwd, self.ct_rev,
                   self.f_min, self.f_max, np.zeros(self.n))  # compile or load now  # fmt: skip

    def _deaf(self, node: int) -> bool:
        f = self.faults
        return node in f.silent or node in f.powered_off or node in f.spoofed

    @property
    def last_commands(self) -> list[ThrusterCommand]:
        """The command frames (THR_CMD_A/B) the drivers took at the last step, decoded."""
        out = []
        for arb, data in self._last_frames:
            m = self._view_decoder.decode(arb, data)
            if isinstance(m, ThrusterCommand):
                out.append(m)
        return out

    def forget_commands(self) -> None:
        """A step without the bus read: no command frame taken in it."""
        self._last_frames = []

    def _receive(self, now: float) -> None:
        self._last_frames = []
        raw = self._raw_bus
        if raw is not None and raw.raw_frames:
            # the HIL's socket pair: the frames without a can.Message each (the same
            # datagrams; a third of the emulation's step went to python-can's recv)
            while (frame := raw.recv_raw()) is not None:
                self._take_frame(frame[1], frame[4], now)
            return
        bus = self.bus
        while True:
            msg = bus.recv(timeout=0.0)
            if msg is None:
                return
            self.take(msg, now)

    def take(self, msg: can.Message, now: float) -> None:
        """One frame off the bus at ``now`` (s), as every driver sees it (a benchmark that
        reads the bus itself hands its frames on here before :meth:`step`)."""
        self._take_frame(msg.arbitration_id, bytes(msg.data), now)

    def _take_frame(self, arbitration_id: int, data: bytes, now: float, *,
                    own: bool = True) -> None:  # fmt: skip
        """One frame every driver hears at ``now`` (s); ``own``: one it received (a frame
        :meth:`inject` puts there is not one of :attr:`last_commands`)."""
        if arbitration_id in (CMD_A_ID, CMD_B_ID) and len(data) == 8:
            # decoded by the DBC's layout and judged by each of its four drivers in one
            # compiled call (the decoder's NamedTuple and four gate calls a frame before)
            if own:
                self._last_frames.append((arbitration_id, data))
            self.decoder.stats.commands += 1
            self.commands_seen += 1
            self._gates_quiet_until = -math.inf
            f = self.faults
            rows = self._rows[arbitration_id]
            if f.silent or f.powered_off or f.spoofed:
                rows = rows.copy()
                for k in range(4):
                    if rows[k] >= 0 and self._deaf(self.nodes[rows[k]]):
                        rows[k] = -1
            lay = self._layout
            take_command_nb(self.bank.b, rows, arbitration_id, int.from_bytes(data, "little"),
                            lay.lay[arbitration_id], lay.scale[arbitration_id], lay.crc8, now,
                            self._verdict_counts)  # fmt: skip
            return
        self._take(self.decoder.decode(arbitration_id, data), now)

    @property
    def verdicts(self) -> dict[str, int]:
        """How many command frames each driver judged so, by verdict."""
        return {VERDICTS[k].value: int(n) for k, n in enumerate(self._verdict_counts) if n}

    def _take(self, m: object, now: float) -> None:
        """A decoded frame other than an 8-byte command (a heartbeat; a malformed one is
        None, a status frame is no driver's business)."""
        f = self.faults
        deaf_any = bool(f.silent or f.powered_off or f.spoofed)
        if isinstance(m, TopsideHeartbeat):
            self._gates_quiet_until = -math.inf
            for node, gate in self.gates.items():
                if not (deaf_any and self._deaf(node)):
                    gate.on_heartbeat(m, now)

    def inject(self, frame: CanFrame, now: float) -> None:
        """A frame another node put on the bus (:class:`RogueCommander`): every driver sees
        it, as every node on a CAN bus does."""
        self._take_frame(frame.arbitration_id, bytes(frame.data), now, own=False)

    def _power(self, now: float) -> None:
        """Power-up at the first step; a node whose power returns resets (BOOT, counter 0)."""
        off = self.faults.powered_off
        if not self._powered:
            self._powered = True
            self._gates_quiet_until = -math.inf
            for gate in self.gates.values():
                gate.reset(now, self.boot_s)
        if off != self._off:
            self._gates_quiet_until = -math.inf
        if off or self._off:
            for node in self._off - off:  # power back: a reset
                self.gates[node].reset(now, self.boot_s)
                self._counters[node] = 0
                self.resets[node] += 1
            for node in off - self._off:  # power lost: the motor stops, state is lost
                self.gates[node].reset(now, 0.0)
            self._off = set(off)

    def step(self, now: float, dt: float, *, receive: bool = True) -> FloatArray:
        """Advance to ``now`` (s) over ``dt`` (s); returns the thrust per thruster (N).
        ``receive``: take the frames waiting on the bus first (False: the caller knows none
        came since the last step)."""
        self._power(now)
        if receive:
            self._receive(now)
        else:
            self._last_frames = []
        hardware = self.faults.hardware
        sp = self.setpoint_rps
        if hardware or now >= self._gates_quiet_until - _EVENT_MARGIN_S:
            # the set-points as the gates have them now (unchanged until the next frame or
            # the earliest of their own timers, which is when this runs again)
            off = self.faults.powered_off
            if hardware:
                for _i, node, gate in self._gate_list:
                    hw = hardware.get(node)
                    if hw is not None and not (gate.faults & hw):
                        gate.raise_fault(hw)
            mask = self._off_mask
            if off or self._off_masked:
                for i, node in enumerate(self.nodes):
                    mask[i] = node in off
                self._off_masked = bool(off)
            self._gates_quiet_until = setpoints_nb(self.bank.b, now, mask, sp)
        if dt > 0.0:
            if dt != self._alpha_dt:
                self._alpha_dt = dt
                self._alpha[:] = 1.0 - np.exp(-dt / self.tau_s)
            alpha = self._alpha
        else:
            alpha = np.zeros(self.n)
        _rotors_nb(self.speed_rps, sp, alpha, self.ct_fwd, self.ct_rev, self.f_min, self.f_max,
                   self.thrust_N)  # fmt: skip
        f = self.faults
        if f.dead or f.jammed:
            for i, node in enumerate(self.nodes):
                if node in f.jammed:
                    self.speed_rps[i] = 0.0
                    self.thrust_N[i] = 0.0
                elif node in f.dead:
                    self.thrust_N[i] = 0.0
        if now >= self._next_status - _EVENT_MARGIN_S:  # (the step's time is a float sum)
            self._next_status = now + STATUS_PERIOD_S
            self._send_status()
        return self.thrust_N

    @property
    def rotor_lag_gain(self) -> FloatArray:
        """1 − exp(−dt/τ) per rotor for the last step's dt (the lag :func:`_rotors_nb` takes)."""
        return self._alpha

    def quiet_before(self, dt: float) -> float:
        """The time (s) before which a step of ``dt`` (s) without reading the bus is only the
        rotors' lag (:func:`_rotors_nb` on the set-points held): powered, no fault injected,
        ``dt`` the last step's, no gate's timer and no status due. −inf when not so."""
        f = self.faults
        if (not self._powered or dt != self._alpha_dt or not dt > 0.0 or self._off or f.silent
                or f.dead or f.hardware or f.jammed or f.powered_off or f.spoofed):
            return -math.inf
        return min(self._gates_quiet_until, self._next_status) - _EVENT_MARGIN_S

    def _send(self, frame: CanFrame) -> None:
        self._send_raw(frame.arbitration_id, frame.data)

    def _send_raw(self, arbitration_id: int, data: bytes) -> None:
        raw = self._raw_bus
        try:
            if raw is not None and raw.raw_frames:
                raw.send_classic(arbitration_id, data, self.send_timeout_s)
            else:
                self.bus.send(can.Message(arbitration_id=arbitration_id, data=data,
                                          is_extended_id=False),
                              timeout=self.send_timeout_s)  # fmt: skip
        except can.CanError:
            self.send_errors += 1

    def _send_status(self) -> None:
        """Every powered, talking driver's THR_STATUS_n, packed by the DBC's layout in one
        compiled call each (:func:`~firmware_iface.thruster_protocol._pack_status_nb`, the
        status encoder's own); a spoofed node's last genuine frame replayed instead."""
        f = self.faults
        b = self.bank.b
        layouts = self.status_encoder.layouts_nb
        counters = self._counters
        for i, node in enumerate(self.nodes):
            if node in f.spoofed:
                replay = self._last_status.get(node)
                if replay is not None:
                    self._send(replay)  # the same bytes again: a repeated COUNTER
                continue
            if node in f.silent or node in f.powered_off:
                continue
            speed = float(self.speed_rps[i])
            current = float(0.02 * abs(self.thrust_N[i]) ** 1.5)  # A, a plausible BLDC curve
            temperature = 25.0 + 0.5 * current
            counter = counters[node]
            counters[node] = (counter + 1) % 16
            if math.isfinite(speed) and math.isfinite(current):
                li, lf = layouts[node]
                word = _pack_status_nb(speed, current, BUS_VOLTAGE_V, temperature,
                                       int(b[i, FAULTS]), int(b[i, STATE]), counter, li, lf)
                frame = CanFrame(self._status_ids[i], int(word).to_bytes(8, "little"))
            else:  # the encoder refuses it, with the reason (EncodeError)
                gate = self.gates[node]
                frame = self.status_encoder.encode(DriverStatus(
                    node=node, speed_rps=speed, current_A=current, voltage_V=BUS_VOLTAGE_V,
                    temperature_C=temperature, faults=gate.faults, state=gate.state,
                    counter=counter))  # fmt: skip
            self._last_status[node] = frame
            self._send_raw(frame.arbitration_id, frame.data)

    def states(self) -> list[DriverState]:
        """Each driver's state (T1..T8)."""
        return [self.gates[n].state for n in self.nodes]

    def armed_count(self) -> int:
        """How many drivers are ARMED."""
        return self.bank.armed_count()


class RogueCommander:
    """Another topside on the bus: after each THR_CMD_A of the service it sends its own
    THR_CMD_A and THR_CMD_B with the next counter (good checksums, every node armed at
    ``speed_rps``), and ACTIVE heartbeats at 10 Hz. The service's next frames then carry a
    counter the drivers have just seen: they are rejected as repeats."""

    def __init__(self, bus: can.BusABC, drivers: DriverEmulation, speed_rps: float) -> None:
        db = load_database()
        self.bus = bus
        self.drivers = drivers
        self.speeds = np.full(8, speed_rps)
        self.encoder = ThrusterCommandEncoder(db)
        self.heartbeat = TopsideHeartbeatEncoder(db)
        self._next_hb = -math.inf
        self.frames_sent = 0

    def step(self, now: float) -> None:
        """Answer the service's commands seen in the drivers' last step; time ``now`` (s)."""
        for cmd in self.drivers.last_commands:
            if cmd.arbitration_id == CMD_A_ID:
                self.encoder.counter = cmd.counter + 1
                for frame in self.encoder.encode(self.speeds, True):
                    self._put(frame, now)
        if now >= self._next_hb:
            self._next_hb = now + HEARTBEAT_PERIOD_S
            self._put(self.heartbeat.encode(TopsideState.ACTIVE), now)

    def _put(self, frame: CanFrame, now: float) -> None:
        self.drivers._send(frame)  # the service hears it …
        self.drivers.inject(frame, now)  # … and so does every driver
        self.frames_sent += 1
