"""What the topside knows of its thruster drivers, from their status frames.

Each driver sends THR_STATUS_n at 20 Hz (docs/protocol.md §2). A driver is *silent*
when no status arrived for ``timeout_s``, *faulted* when it reports a hardware fault or
the FAULT state, and *tripped* when it reports WATCHDOG (its 250 ms command watchdog
fired; it needs a disarm → arm sequence). Silent or faulted drivers are *unavailable*:
the allocation leaves their thrusters out.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from firmware_iface.thruster_protocol import DriverFault, DriverState, DriverStatus

BoolArray = NDArray[np.bool_]

_HARDWARE = ~(DriverFault.WATCHDOG | DriverFault.CMD_REJECTED)


class DriverMonitor:
    """Per-driver freshness, state and faults for nodes 1..n."""

    def __init__(self, node_ids: tuple[int, ...], timeout_s: float) -> None:
        self.node_ids = node_ids
        self.index = {n: i for i, n in enumerate(node_ids)}
        self.timeout_s = timeout_s
        n = len(node_ids)
        self.last_seen = np.full(n, -math.inf)
        self.state: list[DriverState] = [DriverState.BOOT] * n
        self.faults: list[DriverFault] = [DriverFault.NONE] * n
        self.speed_rps = np.zeros(n)
        self.current_A = np.zeros(n)
        self.temperature_C = np.zeros(n)
        self.voltage_V = np.zeros(n)
        self.unknown_nodes = 0
        self._silent = np.ones(n, dtype=bool)
        self._age = np.zeros(n)
        self._faulted = np.zeros(n, dtype=bool)

    def on_status(self, t: float, st: DriverStatus) -> None:
        i = self.index.get(st.node)
        if i is None:
            self.unknown_nodes += 1
            return
        self.last_seen[i] = t
        self.state[i] = st.state
        self.faults[i] = st.faults
        self.speed_rps[i] = st.speed_rps
        self.current_A[i] = st.current_A
        self.temperature_C[i] = st.temperature_C
        self.voltage_V[i] = st.voltage_V
        # FAULT with no hardware bit left is recoverable (tripped()), not a lost thruster
        self._faulted[i] = bool(st.faults & _HARDWARE)

    def update(self, t: float) -> None:
        np.subtract(t, self.last_seen, out=self._age)
        np.greater(self._age, self.timeout_s, out=self._silent)

    @property
    def silent(self) -> BoolArray:
        return self._silent

    @property
    def faulted(self) -> BoolArray:
        return self._faulted

    @property
    def available(self) -> BoolArray:
        return ~(self._silent | self._faulted)

    def tripped(self) -> bool:
        """Some answering driver needs a disarm → arm sequence: it sits in WATCHDOG, or in
        FAULT with the cause gone (no hardware fault bit any more)."""
        for i, s in enumerate(self.state):
            if self._silent[i]:
                continue
            if s is DriverState.WATCHDOG:
                return True
            if s is DriverState.FAULT and not self.faults[i] & _HARDWARE:
                return True
        return False

    def all_answering(self) -> bool:
        return not self._silent.any()

    def any_answering(self) -> bool:
        return not self._silent.all()
