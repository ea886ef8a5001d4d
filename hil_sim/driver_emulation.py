"""The eight thruster drivers, emulated on a python-can bus (docs/protocol.md §2).

Each emulated driver runs the firmware's acceptance and watchdog logic
(:class:`firmware_iface.thruster_protocol.DriverCommandGate`): rolling counter,
checksum, disarm → arm sequence, 250 ms command watchdog. Its rotor follows the
accepted set-point with a first-order lag, thrust is T = C_T n|n| (forward and reverse
coefficients) clipped to the thruster's force limits, and it sends THR_STATUS_n at
20 Hz. Faults can be injected: a driver that goes silent, a hardware fault, a dead
thruster. Time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can
import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.config import ThrusterConfig
from firmware_iface.thruster_protocol import (
    DriverCommandGate,
    DriverFault,
    DriverStatus,
    DriverStatusEncoder,
    ThrusterBusDecoder,
    ThrusterCommand,
    TopsideHeartbeat,
    load_database,
)

FloatArray = NDArray[np.float64]

STATUS_PERIOD_S = 0.05  # THR_STATUS_n period (docs/protocol.md §2.2)
BUS_VOLTAGE_V = 24.0  # six 24 V sealed lead-acid batteries (paper Section II)


@dataclass
class DriverFaults:
    """Injected faults per node (1-based node ids)."""

    silent: set[int] = field(default_factory=set)  # sends nothing, ignores nothing
    dead: set[int] = field(default_factory=set)  # answers, but the propeller gives no thrust
    hardware: dict[int, DriverFault] = field(default_factory=dict)  # reported, motor stopped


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


class DriverEmulation:
    """All drivers on one bus. Call :meth:`step` every simulation step."""

    def __init__(
        self, bus: can.BusABC, thrusters: tuple[ThrusterConfig, ...], send_timeout_s: float = 0.01
    ) -> None:
        self.bus = bus
        self.thrusters = thrusters
        self.n = len(thrusters)
        db = load_database()
        self.decoder = ThrusterBusDecoder(db)
        self.status_encoder = DriverStatusEncoder(db)
        self.nodes = [t.node_id for t in thrusters]
        self.gates = {t.node_id: DriverCommandGate(t.node_id) for t in thrusters}
        self._gate_list = [(i, node, self.gates[node]) for i, node in enumerate(self.nodes)]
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
        self._counter = 0
        self.commands_seen = 0
        self.send_errors = 0
        self.last_commands: list[ThrusterCommand] = []
        self.verdicts: dict[str, int] = {}
        self._alpha = np.zeros(self.n)  # 1 − exp(−dt/τ) for the last dt seen
        self._alpha_dt = math.nan
        _rotors_nb(np.zeros(self.n), self._alpha, self._alpha, self.ct_fwd, self.ct_rev,
                   self.f_min, self.f_max, np.zeros(self.n))  # compile or load now  # fmt: skip

    def _receive(self, now: float) -> None:
        self.last_commands = []
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                return
            m = self.decoder.decode(msg.arbitration_id, bytes(msg.data))
            if isinstance(m, ThrusterCommand):
                self.commands_seen += 1
                self.last_commands.append(m)
                for node in range(m.first_node, m.first_node + 4):
                    gate = self.gates.get(node)
                    if gate is None or node in self.faults.silent:
                        continue
                    v = gate.on_command(m, now)
                    self.verdicts[v.value] = self.verdicts.get(v.value, 0) + 1
            elif isinstance(m, TopsideHeartbeat):
                for node, gate in self.gates.items():
                    if node not in self.faults.silent:
                        gate.on_heartbeat(m, now)

    def step(self, now: float, dt: float) -> FloatArray:
        """Advance to ``now`` (s) over ``dt`` (s); returns the thrust per thruster (N)."""
        self._receive(now)
        hardware = self.faults.hardware
        sp = self.setpoint_rps
        for i, node, gate in self._gate_list:
            if hardware:
                hw = hardware.get(node)
                if hw is not None and not (gate.faults & hw):
                    gate.raise_fault(hw)
            sp[i] = gate.setpoint_rps(now)
        if dt > 0.0:
            if dt != self._alpha_dt:
                self._alpha_dt = dt
                self._alpha[:] = 1.0 - np.exp(-dt / self.tau_s)
            alpha = self._alpha
        else:
            alpha = np.zeros(self.n)
        _rotors_nb(self.speed_rps, sp, alpha, self.ct_fwd, self.ct_rev, self.f_min, self.f_max,
                   self.thrust_N)  # fmt: skip
        dead = self.faults.dead
        if dead:
            for i, node in enumerate(self.nodes):
                if node in dead:
                    self.thrust_N[i] = 0.0
        if now >= self._next_status:
            self._next_status = now + STATUS_PERIOD_S
            self._send_status()
        return self.thrust_N

    def _send_status(self) -> None:
        self._counter = (self._counter + 1) % 16
        for i, node in enumerate(self.nodes):
            if node in self.faults.silent:
                continue
            gate = self.gates[node]
            current = 0.02 * abs(self.thrust_N[i]) ** 1.5  # A, a plausible BLDC curve
            st = DriverStatus(
                node=node,
                speed_rps=float(self.speed_rps[i]),
                current_A=float(current),
                voltage_V=BUS_VOLTAGE_V,
                temperature_C=25.0 + 0.5 * current,
                faults=gate.faults,
                state=gate.state,
                counter=self._counter,
            )
            frame = self.status_encoder.encode(st)
            try:
                self.bus.send(
                    can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                                is_extended_id=False),
                    timeout=self.send_timeout_s,
                )  # fmt: skip
            except can.CanError:
                self.send_errors += 1
