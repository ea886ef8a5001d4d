"""The thruster driver's acceptance, arming and watchdog logic (docs/protocol.md §2.5-2.6,
protocol version 2), compiled, over a bank of drivers' states.

A :class:`GateBank` holds the state of one or more drivers, a row each, in one float64
array; the compiled functions below are the only implementation of the rules. A
:class:`DriverCommandGate` is one row of a bank, with the methods a driver's firmware
runs (its own bank of one when none is given). The HIL's eight emulated drivers share one
bank (:mod:`hil_sim.driver_emulation`): a command frame, decoded from its payload by the
DBC's layout (:class:`CommandLayout`), goes through its four drivers in one compiled call
(:func:`take_command_nb`), 400 times a simulated second.

No I/O and no clock: times are arguments (s, any monotonic origin).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from firmware_iface.thruster_protocol import (
    _CRC8_TABLE,
    _SPEED_CHECK_RPS,
    BOOT_MAX_S,
    CMD_A_ID,
    CMD_B_ID,
    COMMAND_WATCHDOG_S,
    COUNTER_MODULUS,
    DRIVER_RATING_RPS,
    HEARTBEAT_TIMEOUT_S,
    MAX_COUNTER_STEP,
    NUM_THRUSTERS,
    CommandVerdict,
    DriverFault,
    DriverState,
    ThrusterBusDecoder,
    ThrusterCommand,
    TopsideHeartbeat,
)

__all__ = ["VERDICTS", "CommandLayout", "DriverCommandGate", "GateBank", "take_command_nb"]

FloatArray = npt.NDArray[np.float64]

# Every kernel has one signature, compiled (or loaded from numba's cache) at import: the
# emulated drivers' first frame in a real-time run must not wait for a compilation (a
# cold cache's would hold the simulator's thread for seconds, and the service's sends
# would time out on the full bus).

# a bank's columns (one row a driver); flags and codes as exact small floats
STATE, FAULTS, SETPOINT, LAST_VALID, ARMABLE, BOOT_UNTIL, HB_T, HB_ACTIVE, HB_STOP = range(9)
LAST_COUNTER, WATCHDOG_S, HB_TIMEOUT_S, RATING, MAX_STEP = range(9, 14)
N_COLUMNS = 14

# DriverState's values
_BOOT, _DISARMED, _ARMED, _WATCHDOG, _FAULT = (int(s) for s in (
    DriverState.BOOT, DriverState.DISARMED, DriverState.ARMED, DriverState.WATCHDOG,
    DriverState.FAULT))  # fmt: skip
_F_WATCHDOG = DriverFault.WATCHDOG.value
_F_CMD_REJECTED = DriverFault.CMD_REJECTED.value
#: every fault bit but WATCHDOG and CMD_REJECTED: the power stage's own
_F_HARDWARE = (~(DriverFault.WATCHDOG | DriverFault.CMD_REJECTED)).value

#: a verdict's code (the compiled functions' return) → the verdict
VERDICTS: tuple[CommandVerdict, ...] = (
    CommandVerdict.ACCEPT, CommandVerdict.SYNC, CommandVerdict.REJECT_REPEAT,
    CommandVerdict.REJECT_STALE, CommandVerdict.REJECT_CHECKSUM,
    CommandVerdict.IGNORED)  # fmt: skip
_V_ACCEPT, _V_SYNC, _V_REPEAT, _V_STALE, _V_CHECKSUM, _V_IGNORED = range(6)
_STATES: tuple[DriverState, ...] = tuple(sorted(DriverState, key=int))
_CRC8 = np.array(_CRC8_TABLE, dtype=np.int64)


@njit("void(float64[:, ::1], int64)", cache=True)
def _trip(b: FloatArray, i: int) -> None:
    """Motor stopped, WATCHDOG latched until an accepted ARM = 0 frame."""
    b[i, SETPOINT] = 0.0
    b[i, STATE] = _WATCHDOG
    b[i, FAULTS] = float(int(b[i, FAULTS]) | _F_WATCHDOG)
    b[i, ARMABLE] = 0.0


@njit("void(float64[:, ::1], int64, float64)", cache=True)
def gate_update(b: FloatArray, i: int, now: float) -> None:
    """Row ``i``'s boot timer and watchdogs advanced to ``now`` (s)."""
    st = b[i, STATE]
    if st == _BOOT:
        if now >= b[i, BOOT_UNTIL]:
            b[i, STATE] = _DISARMED
        return
    if st == _ARMED and (now - b[i, LAST_VALID] > b[i, WATCHDOG_S]
                         or now - b[i, HB_T] > b[i, HB_TIMEOUT_S]):  # fmt: skip
        _trip(b, i)


@njit("int64(float64[:, ::1], int64, float64, boolean, boolean, int64, boolean, float64)",
      cache=True)  # fmt: skip
def gate_on_command(b: FloatArray, i: int, now: float, checksum_ok: bool, in_range: bool,
                    counter: int, arm: bool, speed: float) -> int:  # fmt: skip
    """One THR_CMD frame for row ``i``'s node at ``now`` (s): its checksum's verdict, the
    frame's four speeds within ±100 rev/s (``in_range``), its COUNTER, the node's ARM bit
    and speed (rev/s). Returns the verdict's code (:data:`VERDICTS`)."""
    gate_update(b, i, now)
    if b[i, STATE] == _BOOT:
        return _V_IGNORED
    # the counter and checksum check (CommandValidator's rules)
    if not checksum_ok or not in_range:
        v = _V_CHECKSUM  # the counter reference is unchanged
    else:
        last = b[i, LAST_COUNTER]
        b[i, LAST_COUNTER] = counter
        if last < 0.0:
            v = _V_SYNC
        else:
            delta = (counter - int(last)) % COUNTER_MODULUS
            if delta == 0:
                v = _V_REPEAT
            elif delta <= b[i, MAX_STEP]:
                v = _V_ACCEPT
            else:
                v = _V_STALE
    faults = int(b[i, FAULTS])
    if v != _V_ACCEPT:
        if v != _V_SYNC:
            b[i, FAULTS] = float(faults | _F_CMD_REJECTED)
        return v
    faults &= ~_F_CMD_REJECTED
    b[i, FAULTS] = float(faults)
    state = b[i, STATE]
    if not arm:
        b[i, SETPOINT] = 0.0
        if state == _FAULT and faults & _F_HARDWARE:
            return v
        if b[i, HB_STOP] != 0.0:  # an ESTOP (or another version) still holds
            _trip(b, i)
            return v
        b[i, STATE] = _DISARMED
        b[i, FAULTS] = float(faults & ~_F_WATCHDOG)
        b[i, ARMABLE] = 1.0
    elif state == _ARMED or (state == _DISARMED and b[i, ARMABLE] != 0.0
                             and b[i, HB_ACTIVE] != 0.0
                             and now - b[i, HB_T] <= b[i, HB_TIMEOUT_S]):  # fmt: skip
        b[i, STATE] = _ARMED
        r = b[i, RATING]
        b[i, SETPOINT] = min(max(speed, -r), r)
        b[i, LAST_VALID] = now
    return v


@njit("void(float64[:, ::1], int64, float64, boolean, boolean, boolean)", cache=True)
def gate_on_heartbeat(b: FloatArray, i: int, now: float, checksum_ok: bool, stops: bool,
                      runs: bool) -> None:  # fmt: skip
    """A TOPSIDE_HEARTBEAT for row ``i`` at ``now`` (s): its checksum's verdict, whether it
    stops drivers (ESTOP, BOOT, FAULT, 5..15, another version) and whether it lets them run
    (ACTIVE, this version)."""
    gate_update(b, i, now)
    if b[i, STATE] == _BOOT or not checksum_ok:
        return
    b[i, HB_T] = now
    b[i, HB_STOP] = 1.0 if stops else 0.0
    b[i, HB_ACTIVE] = 1.0 if runs else 0.0
    if stops:
        if b[i, STATE] != _FAULT:
            _trip(b, i)
    elif not runs and b[i, STATE] == _ARMED:
        _trip(b, i)  # STANDBY: the topside is not commanding motion


@njit("void(float64[:, ::1], int64, float64, float64)", cache=True)
def gate_reset(b: FloatArray, i: int, now: float, boot_s: float) -> None:
    """Power-up or reset of row ``i`` at ``now`` (s): BOOT for ``boot_s`` (s), all forgotten."""
    b[i, LAST_COUNTER] = -1.0
    b[i, STATE] = _BOOT if boot_s > 0.0 else _DISARMED
    b[i, FAULTS] = 0.0
    b[i, SETPOINT] = 0.0
    b[i, LAST_VALID] = -math.inf
    b[i, ARMABLE] = 0.0
    b[i, BOOT_UNTIL] = now + boot_s
    b[i, HB_T] = -math.inf
    b[i, HB_ACTIVE] = 0.0
    b[i, HB_STOP] = 0.0


@njit("void(float64[:, ::1], int64, int64)", cache=True)
def gate_raise_fault(b: FloatArray, i: int, bits: int) -> None:
    """Hardware fault ``bits`` on row ``i`` (not WATCHDOG or CMD_REJECTED): motor stopped,
    FAULT."""
    if b[i, STATE] == _BOOT:
        return
    b[i, FAULTS] = float(int(b[i, FAULTS]) | (bits & _F_HARDWARE))
    b[i, SETPOINT] = 0.0
    b[i, STATE] = _FAULT
    b[i, ARMABLE] = 0.0


@njit("float64(float64[:, ::1], int64)", cache=True)
def gate_next_event(b: FloatArray, i: int) -> float:
    """When (s) row ``i``'s :func:`gate_update` may change its state by itself: inf when
    only a frame, a reset or a fault can."""
    st = b[i, STATE]
    if st == _BOOT:
        return b[i, BOOT_UNTIL]
    if st == _ARMED:
        return min(b[i, LAST_VALID] + b[i, WATCHDOG_S], b[i, HB_T] + b[i, HB_TIMEOUT_S])
    return math.inf


@njit("float64(float64[:, ::1], int64, float64)", cache=True)
def gate_setpoint(b: FloatArray, i: int, now: float) -> float:
    """Row ``i``'s propeller speed set-point at ``now`` (rev/s): 0 unless ARMED."""
    gate_update(b, i, now)
    return b[i, SETPOINT] if b[i, STATE] == _ARMED else 0.0


@njit("float64(float64[:, ::1], float64, boolean[::1], float64[::1])", cache=True)
def setpoints_nb(b: FloatArray, now: float, off: npt.NDArray[np.bool_], out: FloatArray) -> float:
    """Every row's set-point at ``now`` (s) into ``out`` (rev/s; 0 for a row ``off``, whose
    timers are not advanced); returns the earliest :func:`gate_next_event` of them all."""
    quiet = math.inf
    for i in range(b.shape[0]):
        out[i] = 0.0 if off[i] else gate_setpoint(b, i, now)
        quiet = min(quiet, gate_next_event(b, i))
    return quiet


@njit("int64(float64[:, ::1])", cache=True)
def armed_count_nb(b: FloatArray) -> int:
    """How many rows are ARMED."""
    n = 0
    for i in range(b.shape[0]):
        if b[i, STATE] == _ARMED:
            n += 1
    return n


@njit("int64(uint64, int64, int64)", cache=True)
def _field(w: int, start: int, mask: int) -> int:  # (w: a uint64 inside the kernels)
    return int((w >> np.uint64(start)) & np.uint64(mask))


#: one signature, compiled (or loaded) at import: the payload a uint64 (a Python int ≥ 2⁶³
#: would not fit the int64 numba infers for it)
@njit("void(float64[:, ::1], int64[::1], int64, uint64, int64[::1], float64[::1], int64[::1], "
      "float64, int64[::1])", cache=True)  # fmt: skip
def take_command_nb(b: FloatArray, rows: npt.NDArray[np.int64], arbitration_id: int,
                    w: int, lay: npt.NDArray[np.int64], scale: FloatArray,
                    crc8: npt.NDArray[np.int64], now: float,
                    verdicts: npt.NDArray[np.int64]) -> None:  # fmt: skip
    """One 8-byte THR_CMD frame, its payload ``w`` (little-endian), through the four rows
    ``rows`` (−1: a node that does not hear it) at ``now`` (s); each verdict counted in
    ``verdicts`` by code. ``lay``: the four speeds' (start, mask, sign bit), the four ARM
    bits', COUNTER's and CHECKSUM's (start, mask), from the DBC (:class:`CommandLayout`);
    ``scale``: the speeds' (scale, offset)."""
    speeds = np.empty(4)
    in_range = True
    for k in range(4):
        r = _field(w, lay[3 * k], lay[3 * k + 1])
        sign = lay[3 * k + 2]
        if sign != 0 and r & sign:
            r -= lay[3 * k + 1] + 1
        v = float(r) * scale[2 * k] + scale[2 * k + 1]
        speeds[k] = v
        if not -_SPEED_CHECK_RPS <= v <= _SPEED_CHECK_RPS:
            in_range = False
    counter = _field(w, lay[20], lay[21])
    checksum = _field(w, lay[22], lay[23])
    crc = crc8[0xFF ^ (arbitration_id & 0xFF)]
    crc = crc8[crc ^ ((arbitration_id >> 8) & 0xFF)]
    for k in range(7):
        crc = crc8[crc ^ _field(w, 8 * k, 0xFF)]
    ok = checksum == (crc ^ 0xFF)
    for k in range(4):
        i = rows[k]
        if i < 0:
            continue
        arm = _field(w, lay[12 + 2 * k], lay[13 + 2 * k]) != 0
        verdicts[gate_on_command(b, i, now, ok, in_range, counter, arm, speeds[k])] += 1


class CommandLayout:
    """THR_CMD_A's and THR_CMD_B's fields as :func:`take_command_nb` reads them, from the
    DBC through ``decoder`` (:class:`ThrusterBusDecoder`'s own precompiled layout)."""

    def __init__(self, decoder: ThrusterBusDecoder) -> None:
        self.lay: dict[int, npt.NDArray[np.int64]] = {}
        self.scale: dict[int, FloatArray] = {}
        for fid, flat in decoder._cmd_flat.items():
            _first, four, *bits = flat
            self.lay[fid] = np.array([x for k in range(4) for x in four[5 * k : 5 * k + 3]]
                                     + list(bits), dtype=np.int64)  # fmt: skip
            self.scale[fid] = np.array([x for k in range(4) for x in four[5 * k + 3 : 5 * k + 5]],
                                       dtype=np.float64)  # fmt: skip
        self.crc8 = _CRC8


class GateBank:
    """The states of ``len(nodes)`` drivers, a row each (:data:`N_COLUMNS` columns), for
    the compiled gate functions."""

    def __init__(self, nodes: tuple[int, ...] | list[int], *,
                 watchdog_s: float = COMMAND_WATCHDOG_S,
                 heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
                 max_counter_step: int = MAX_COUNTER_STEP,
                 rating_rps: float = DRIVER_RATING_RPS) -> None:  # fmt: skip
        for node in nodes:
            if not 1 <= node <= NUM_THRUSTERS:
                raise ValueError(f"node {node} not in 1..{NUM_THRUSTERS}")
        if not 1 <= max_counter_step < COUNTER_MODULUS // 2:
            raise ValueError("max_counter_step must be in 1..7")
        self.nodes = tuple(nodes)
        b = np.zeros((len(self.nodes), N_COLUMNS))
        b[:, STATE] = _DISARMED
        b[:, LAST_VALID] = -math.inf
        b[:, BOOT_UNTIL] = -math.inf
        b[:, HB_T] = -math.inf
        b[:, LAST_COUNTER] = -1.0
        b[:, WATCHDOG_S] = float(watchdog_s)
        b[:, HB_TIMEOUT_S] = float(heartbeat_timeout_s)
        b[:, RATING] = float(rating_rps)
        b[:, MAX_STEP] = float(max_counter_step)
        self.b = b

    def gate(self, row: int) -> DriverCommandGate:
        """Row ``row`` as a :class:`DriverCommandGate`."""
        return DriverCommandGate(self.nodes[row], bank=self, row=row)

    def armed_count(self) -> int:
        return int(armed_count_nb(self.b))


class DriverCommandGate:
    """Driver-side states, arming rules and watchdogs (docs/protocol.md §2.5-2.6, version 2):
    one row of a :class:`GateBank` (its own when ``bank`` is None).

    The simulator's driver emulation feeds it every THR_CMD frame for its node and every
    heartbeat, and reads :meth:`setpoint_rps` and :attr:`state`. Time ``now_s`` is in s.

    * BOOT (after :meth:`reset`, for ``boot_s``): motor off, every frame ignored; then
      DISARMED with no counter reference and not armable.
    * A frame's verdict: a bad CRC-8 or a speed beyond ±100 rev/s rejects it (the counter
      reference kept); the first frame after boot is a SYNC (its counter the reference);
      then a counter advanced by 1..``max_counter_step`` (mod 16) is ACCEPTed, a repeat
      or any other step rejected (and re-synced), as :class:`CommandValidator` says.
    * A *valid command* is an ACCEPTed frame with this node's ARM bit = 1 while ARMED.
    * ARMED requires an ACCEPTed frame with ARM = 0 first (after boot, a trip or an ESTOP),
      then an ACCEPTed ARM = 1 frame while the last good heartbeat (at most
      ``heartbeat_timeout_s`` old) says ACTIVE with this protocol's version.
    * No valid command for more than ``watchdog_s``, or no good heartbeat for more than
      ``heartbeat_timeout_s``, while ARMED → WATCHDOG: motor stopped, FLT_WATCHDOG latched,
      until an ACCEPTed ARM = 0 frame.
    * A good heartbeat that stops drivers (ESTOP, BOOT, FAULT, 5..15, another version)
      → the same latch at once, from DISARMED too, held while such heartbeats are the
      last good ones. STANDBY trips an ARMED driver only.
    * The set-point is clamped to ±``rating_rps`` (the motors' rating, 60 rev/s).
    * :meth:`raise_fault` (the emulated power stage found a fault) → FAULT, motor stopped;
      FAULT is left for DISARMED by an ACCEPTed ARM = 0 frame once :meth:`clear_fault`
      removed every hardware fault bit.
    """

    __slots__ = ("_b", "_i", "frame_id", "node")

    def __init__(self, node: int, *, watchdog_s: float = COMMAND_WATCHDOG_S,
                 heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
                 max_counter_step: int = MAX_COUNTER_STEP,
                 rating_rps: float = DRIVER_RATING_RPS, bank: GateBank | None = None,
                 row: int = 0) -> None:  # fmt: skip
        if bank is None:
            bank = GateBank((node,), watchdog_s=watchdog_s,
                            heartbeat_timeout_s=heartbeat_timeout_s,
                            max_counter_step=max_counter_step, rating_rps=rating_rps)  # fmt: skip
            row = 0
        elif bank.nodes[row] != node:
            raise ValueError(f"row {row} of the bank is node {bank.nodes[row]}, not {node}")
        self._b = bank.b
        self._i = row
        self.node = node
        self.frame_id = CMD_A_ID if node <= 4 else CMD_B_ID

    @property
    def state(self) -> DriverState:
        return _STATES[int(self._b[self._i, STATE])]

    @property
    def faults(self) -> DriverFault:
        return DriverFault(int(self._b[self._i, FAULTS]))

    @property
    def watchdog_s(self) -> float:
        return float(self._b[self._i, WATCHDOG_S])

    @property
    def heartbeat_timeout_s(self) -> float:
        return float(self._b[self._i, HB_TIMEOUT_S])

    @property
    def rating_rps(self) -> float:
        return float(self._b[self._i, RATING])

    def reset(self, now_s: float, boot_s: float = BOOT_MAX_S) -> None:
        """Power-up or reset at ``now_s`` (s): BOOT for ``boot_s`` (s), everything forgotten."""
        gate_reset(self._b, self._i, float(now_s), float(boot_s))

    def on_command(self, cmd: ThrusterCommand, now_s: float) -> CommandVerdict:
        """Process one THR_CMD frame for this node received at ``now_s`` (s); ValueError if
        ``cmd`` is not this node's frame (unless in BOOT, which ignores every frame)."""
        b, i = self._b, self._i
        if cmd.arbitration_id != self.frame_id:
            gate_update(b, i, float(now_s))
            if b[i, STATE] == _BOOT:
                return CommandVerdict.IGNORED
            raise ValueError(f"T{self.node} listens to 0x{self.frame_id:03X}, "
                             f"not 0x{cmd.arbitration_id:03X}")  # fmt: skip
        in_range = all(-_SPEED_CHECK_RPS <= v <= _SPEED_CHECK_RPS for v in cmd.speeds_rps)
        k = self.node - cmd.first_node
        return VERDICTS[gate_on_command(b, i, float(now_s), bool(cmd.checksum_ok), in_range,
                                        int(cmd.counter), bool(cmd.arm[k]),
                                        float(cmd.speeds_rps[k]))]  # fmt: skip

    def on_heartbeat(self, hb: TopsideHeartbeat, now_s: float) -> None:
        """Process a TOPSIDE_HEARTBEAT received at ``now_s`` (s)."""
        gate_on_heartbeat(self._b, self._i, float(now_s), bool(hb.checksum_ok),
                          bool(hb.stops_drivers), bool(hb.lets_drivers_run))  # fmt: skip

    def raise_fault(self, faults: DriverFault) -> None:
        """A hardware fault (not WATCHDOG/CMD_REJECTED): stop the motor, go to FAULT."""
        gate_raise_fault(self._b, self._i, int(faults.value))

    def clear_fault(self, faults: DriverFault) -> None:
        """The cause of ``faults`` is gone; the driver still waits for ARM = 0 to leave FAULT."""
        b, i = self._b, self._i
        b[i, FAULTS] = float(int(b[i, FAULTS]) & ~(int(faults.value) & _F_HARDWARE))

    def update(self, now_s: float) -> None:
        """Advance the boot timer and the watchdogs to ``now_s`` (s); call every control tick."""
        gate_update(self._b, self._i, float(now_s))

    def next_event_s(self) -> float:
        """The earliest time (s) at which :meth:`update` may change the state by itself: the
        end of BOOT, or (ARMED) the command watchdog's or the heartbeat's timeout; inf when
        only a frame, :meth:`reset` or :meth:`raise_fault` can change it."""
        return float(gate_next_event(self._b, self._i))

    def setpoint_rps(self, now_s: float) -> float:
        """Propeller speed the driver regulates to at ``now_s`` (rev/s); 0 unless ARMED."""
        return float(gate_setpoint(self._b, self._i, float(now_s)))
