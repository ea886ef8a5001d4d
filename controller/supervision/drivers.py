"""What the thruster drivers really do, against what the service told them (docs/protocol.md
§2.6, §2.8, version 2).

Each driver sends THR_STATUS_n at 20 Hz. :class:`DriverMonitor` keeps, per driver:

* **freshness**: a status counts only when its COUNTER advanced by 1..3
  (:class:`~firmware_iface.thruster_protocol.StatusValidator`); a driver without a counted
  status for ``timeout_s`` is *silent* (a replayed or second sender's status keeps nobody
  alive);
* **its arming sequence** (:class:`Phase`): while the service is armed, a driver that
  reports anything but ARMED gets its own ARM = 0 cycles
  (:data:`~firmware_iface.thruster_protocol.ARM_SEQUENCE_CYCLES`, counted once a status
  saying DISARMED, WATCHDOG or FAULT-without-hardware-bit was received), then ARM = 1, and is
  out of the allocation until it reports ARMED;
* **its speed**: a first-order model of the speed actually commanded (the thruster's
  ``time_constant_s``) against the reported speed; a departure beyond
  ``tol_rps + tol_frac·|model|`` for ``fault_after_s`` is a speed fault (the driver is
  stopped and retried after :data:`SPEED_RETRY_S`);
* **what went wrong** (:class:`Problem`), the DRIVER failsafe's trigger and text;
* **another commander**: a topside frame the service did not send, a driver ARMED after the
  service sent it ARM = 0 for :data:`ARMED_GRACE_S`, or one spinning beyond the model while
  the service is disarmed.

The service calls :meth:`on_status` / :meth:`on_foreign_frame` for what it received,
:meth:`update` once a cycle (then reads :attr:`arm_cmd` and :attr:`available`) and
:meth:`after_send` with what it put on the bus. Buffers are preallocated; texts are built
only when asked (a failsafe is raised or its set of drivers changed).
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from firmware_iface.thruster_protocol import (
    ARM_SEQUENCE_CYCLES,
    BusMessage,
    DriverFault,
    DriverState,
    DriverStatus,
    StatusValidator,
    ThrusterCommand,
    TopsideHeartbeat,
)

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]

_HARDWARE = ~(DriverFault.WATCHDOG | DriverFault.CMD_REJECTED)

#: ARM = 1 for this long without the driver reporting ARMED: the sequence is run again (s).
#: Covers the heartbeat turning ACTIVE (≤ 100 ms), one status period and frame losses.
ARMING_TIMEOUT_S = 0.5
#: A driver still reporting ARMED this long after the service began sending it ARM = 0 was
#: armed by someone else (s): one status period (50 ms) + the frames in flight, doubled.
ARMED_GRACE_S = 0.12
#: A driver stopped for a speed fault is re-armed after this long (s).
SPEED_RETRY_S = 2.0
_REARMABLE = (DriverState.DISARMED, DriverState.WATCHDOG, DriverState.FAULT)


@njit("boolean(float64[::1], float64[::1], float64[::1], float64[::1], boolean, boolean)",
      cache=True)  # one signature, compiled at import: nothing compiles in the loop
def _speed_model_nb(cmd_rps: FloatArray, sent_rps: FloatArray, model_rps: FloatArray,
                    alpha: FloatArray, sent: bool, step: bool) -> bool:  # fmt: skip
    """The speed model's cycle: the command ← what was sent (if it went out), then one
    first-order step ``model += (cmd − model)·α`` (if ``step``), in numpy's order. False
    (nothing changed) unless the four vectors have one length."""
    n = cmd_rps.shape[0]
    if sent_rps.shape[0] != n or model_rps.shape[0] != n or alpha.shape[0] != n:
        return False
    if sent:
        for i in range(n):
            cmd_rps[i] = sent_rps[i]
    if step:
        for i in range(n):
            model_rps[i] += (cmd_rps[i] - model_rps[i]) * alpha[i]
    return True


class Phase(enum.IntEnum):
    """Where a driver is in the service's arming of it."""

    IDLE = 0  # the service is disarmed: ARM = 0
    SEQUENCE = 1  # ARM = 0 cycles of the arming sequence
    ARMING = 2  # ARM = 1 sent, waiting for the driver to report ARMED
    RUNNING = 3  # ARMED reported: in the allocation
    HOLD_OFF = 4  # stopped after a speed fault (ARM = 0) until SPEED_RETRY_S has passed


class Problem(enum.IntEnum):
    """Why a driver is out of the allocation (the DRIVER failsafe's trigger)."""

    NONE = 0
    SILENT = 1  # no counted status for timeout_s
    FAULT = 2  # a hardware fault bit reported
    DROPPED = 3  # it was ARMED under the service's command and now reports another state
    NOT_ARMING = 4  # ARM = 1 for ARMING_TIMEOUT_S without ARMED
    SPEED = 5  # the reported speed departs from the commanded one beyond the rotor's lag


class Foreign(enum.IntEnum):
    """What showed another commander."""

    NONE = 0
    FRAME = 1  # a topside frame on the bus that this service did not send
    ARMED = 2  # a driver ARMED although the service sends it ARM = 0
    SPINNING = 3  # a driver spinning beyond the model while the service is disarmed


class DriverMonitor:
    """Per-driver freshness, state, faults, arming sequence and speed for nodes 1..n.

    Args:
        node_ids: the nodes, in the order of the speed vector.
        timeout_s: no counted status for longer: silent (s).
        time_constants_s: each rotor's first-order time constant (s); None: 0.05 s each.
        speed_tol_rps: the speed check's absolute band (rev/s).
        speed_tol_frac: its band relative to the model speed (1).
        speed_fault_after_s: a departure lasting this long is a fault (s).
    """

    def __init__(
        self,
        node_ids: tuple[int, ...],
        timeout_s: float,
        time_constants_s: tuple[float, ...] | None = None,
        speed_tol_rps: float = 3.0,
        speed_tol_frac: float = 0.25,
        speed_fault_after_s: float = 0.2,
    ) -> None:
        self.node_ids = node_ids
        self.index = {n: i for i, n in enumerate(node_ids)}
        self.timeout_s = timeout_s
        n = len(node_ids)
        self.n = n
        self.last_seen = np.full(n, -math.inf)
        self.state: list[DriverState] = [DriverState.BOOT] * n
        self.faults: list[DriverFault] = [DriverFault.NONE] * n
        self.speed_rps = np.zeros(n)  # reported (rev/s)
        self.current_A = np.zeros(n)
        self.temperature_C = np.zeros(n)
        self.voltage_V = np.zeros(n)
        self.unknown_nodes = 0
        self.statuses_rejected = 0  # status frames whose counter did not count
        self.validators = [StatusValidator() for _ in range(n)]
        self._silent = np.ones(n, dtype=bool)
        self._all_true = np.ones(n, dtype=bool).tobytes()  # a bool array's all(): its bytes
        self._all_false = np.zeros(n, dtype=bool).tobytes()  # … and its any()
        self._any_answering = False  # not _silent.all(), kept wherever _silent is written
        self._oldest_seen = -math.inf  # ≤ every last_seen when the arrays were last redone (s)
        self._age = np.zeros(n)
        self._faulted = np.zeros(n, dtype=bool)
        # arming sequence
        self.phase: list[Phase] = [Phase.IDLE] * n
        self.problem: list[Problem] = [Problem.NONE] * n
        self._ready = [False] * n  # a re-armable state was reported during this sequence
        self._seq_frames = [0] * n  # ARM = 0 cycles sent since ready
        self._arming_since = [math.inf] * n
        self._retry_at = [math.inf] * n
        self._off_since = np.full(n, math.inf)  # first ARM = 0 sent in the current run of them
        self._drop_state: list[DriverState] = [DriverState.BOOT] * n
        self.arm_cmd = np.zeros(n, dtype=bool)  # this cycle's ARM bits
        self._available = np.ones(n, dtype=bool)
        self.available_changes = 0  # counts every change of :attr:`available`
        self._neutral_sent = False
        self.problem_code = 0  # bits 3i..3i+2: driver i's Problem (0: nothing wrong)
        # speed model
        tau = np.array(time_constants_s if time_constants_s is not None else (0.05,) * n)
        self._tau = tau
        self._alpha = np.zeros(n)
        self._alpha_dt = math.nan
        self.model_rps = np.zeros(n)  # expected rotor speed (rev/s)
        self._cmd_rps = np.zeros(n)  # last speed sent (rev/s), 0 when ARM = 0
        self._model_init = [False] * n
        self._depart_since = [math.inf] * n
        self._depart_rps = [0.0] * n  # reported speed at the departure (for the text)
        self.speed_tol_rps = speed_tol_rps
        self.speed_tol_frac = speed_tol_frac
        self.speed_fault_after_s = speed_fault_after_s
        self.speed_faults = 0
        # another commander
        self._foreign_frame = False  # seen since the last update
        self.foreign = Foreign.NONE  # this cycle's evidence
        self.foreign_frames = 0
        self._foreign_msg: BusMessage | None = None
        self._foreign_node = 0
        self._spin_since = [math.inf] * n
        self._armed = False  # the service's state at the last update
        # update()'s fast path: nothing changed since the last full pass, nobody in transit
        self._dirty = True
        self._transient = True  # some driver in SEQUENCE, ARMING or HOLD_OFF
        self._silent_prev = np.ones(n, dtype=bool)
        self._scratch = np.zeros(n, dtype=bool)
        self._state_armed = np.zeros(n, dtype=bool)  # it reports ARMED
        self._all_arm = False  # arm_cmd is all True (ARM = 0 sent to nobody)
        self._off_set = False  # every _off_since is set (all ARM = 0 since then)

    # ------------------------------------------------------------------ inputs

    def start(self, now: float) -> None:
        """A start-up grace of one timeout: nobody is silent before ``now + timeout_s``."""
        self.last_seen[:] = now
        self._silent[:] = False
        self._any_answering = True
        self._oldest_seen = -math.inf

    def on_status(self, t: float, st: DriverStatus) -> None:
        """A THR_STATUS_n received at ``t`` (s)."""
        i = self.index.get(st.node)
        if i is None:
            self.unknown_nodes += 1
            return
        if not self.validators[i].check(st.counter):
            self.statuses_rejected += 1
            return  # a repeated or out-of-order counter: as if nothing came
        was_silent = self._silent[i]
        prev = (self.state[i], self._faulted[i], self.phase[i], self.problem[i],
                self._ready[i], self._spin_since[i])  # fmt: skip
        self.last_seen[i] = t
        self._silent[i] = False
        self._any_answering = True
        state = st.state
        self.state[i] = state
        self.faults[i] = st.faults
        self.speed_rps[i] = st.speed_rps
        self.current_A[i] = st.current_A
        self.temperature_C[i] = st.temperature_C
        self.voltage_V[i] = st.voltage_V
        hw = bool(st.faults) and bool(st.faults & _HARDWARE)  # (Flag & is slow: NONE skips it)
        # FAULT with no hardware bit left is recoverable (re-armable), not a lost thruster
        self._faulted[i] = hw
        if was_silent or not self._model_init[i]:
            self.model_rps[i] = st.speed_rps  # the model starts from what the rotor does
            self._model_init[i] = True
        ph = self.phase[i]
        if state is DriverState.ARMED:
            if ph is Phase.ARMING:
                self.phase[i] = Phase.RUNNING
                self._arming_since[i] = math.inf
                self.problem[i] = Problem.NONE
        elif ph is Phase.RUNNING:  # it was armed under our command: it reset or tripped
            self.problem[i] = Problem.FAULT if hw else Problem.DROPPED
            self._drop_state[i] = state
            self._resequence(i)
        if self.phase[i] is Phase.SEQUENCE and not self._ready[i]:
            self._ready[i] = state in _REARMABLE and not hw
        self._check_speed(i, t)
        self._state_armed[i] = state is DriverState.ARMED
        if was_silent or prev != (state, hw, self.phase[i], self.problem[i], self._ready[i],
                                  self._spin_since[i]):  # fmt: skip
            self._dirty = True  # update() has work: a state, phase or problem changed

    def on_foreign_frame(self, t: float, msg: BusMessage) -> None:
        """A topside frame (THR_CMD, heartbeat) this service did not send, seen at ``t``."""
        if isinstance(msg, ThrusterCommand | TopsideHeartbeat):
            self.foreign_frames += 1
            if not self._foreign_frame:
                self._foreign_frame = True
                self._foreign_msg = msg

    def on_neutral_sent(self) -> None:
        """Disarmed frames were sent outside the loop (stall watchdog, shutdown): the drivers
        will report DISARMED, which is no fault of theirs. Any thread."""
        self._neutral_sent = True

    def _resequence(self, i: int) -> None:
        self.phase[i] = Phase.SEQUENCE
        self._ready[i] = False
        self._seq_frames[i] = 0
        self._arming_since[i] = math.inf

    def _check_speed(self, i: int, t: float) -> None:
        """The reported speed against the model, at a status."""
        m = float(self.model_rps[i])  # (Python floats: numpy scalars' arithmetic is slower)
        err = abs(float(self.speed_rps[i]) - m)
        if err <= self.speed_tol_rps + self.speed_tol_frac * abs(m):
            self._depart_since[i] = math.inf
            self._spin_since[i] = math.inf
            return
        if self._depart_since[i] == math.inf:
            self._depart_since[i] = t
            self._depart_rps[i] = float(self.speed_rps[i])
            return
        if t - self._depart_since[i] < self.speed_fault_after_s - 1e-9:  # (status-grid times)
            return
        ph = self.phase[i]
        if ph is Phase.RUNNING:
            self.speed_faults += 1
            self.problem[i] = Problem.SPEED
            self.phase[i] = Phase.HOLD_OFF
            self._retry_at[i] = t + SPEED_RETRY_S
        elif not self._armed and self._spin_since[i] == math.inf:
            self._spin_since[i] = t  # spinning while the service is disarmed

    # ------------------------------------------------------------------ each cycle

    def update(self, t: float, service_armed: bool) -> None:
        """Silence, the arming sequence and the foreign-commander evidence at ``t`` (s);
        fills :attr:`arm_cmd` (this cycle's ARM bits) and :attr:`available`."""
        # silence by age: nobody can have fallen silent while the oldest status is not older
        # than the timeout (last_seen only grows, and a status clears its driver's flag
        # itself), so the arrays are redone only once it is. The test is the arrays' own,
        # t − oldest > timeout, so it rounds as they do (t > oldest + timeout did not: a
        # status exactly one timeout old on the cycle grid went silent a cycle late)
        silence_changed = False
        if t - self._oldest_seen > self.timeout_s:
            np.subtract(t, self.last_seen, out=self._age)
            np.greater(self._age, self.timeout_s, out=self._silent)
            self._any_answering = not self._silent.all()
            np.not_equal(self._silent, self._silent_prev, out=self._scratch)
            silence_changed = bool(self._scratch.any())
            self._oldest_seen = float(self.last_seen.min())
        neutral, self._neutral_sent = self._neutral_sent, False
        was_armed, self._armed = self._armed, service_armed
        foreign = Foreign.FRAME if self._foreign_frame else Foreign.NONE
        self._foreign_frame = False
        if not (self._dirty or self._transient or neutral or was_armed != service_armed
                or silence_changed):  # fmt: skip
            # the fast path: ARM bits, allocation and problems as they were
            if foreign is Foreign.NONE and not self._all_arm:
                foreign = self._foreign_state(t, service_armed)
            self.foreign = foreign
            return
        self._dirty = False
        self._silent_prev[:] = self._silent
        mask = 0
        transient = False
        for i in range(self.n):
            silent = bool(self._silent[i])
            hw = bool(self._faulted[i])
            ph = self.phase[i]
            if not service_armed:
                if ph is not Phase.IDLE:
                    self.phase[i] = ph = Phase.IDLE
                    self._retry_at[i] = math.inf
                prob = Problem.SILENT if silent else Problem.FAULT if hw else Problem.NONE
                self.problem[i] = prob
            else:
                if not was_armed or neutral:
                    if ph is not Phase.SEQUENCE:
                        self._resequence(i)
                        self._ready[i] = self.state[i] in _REARMABLE and not hw
                    ph = Phase.SEQUENCE
                if silent:
                    if ph is not Phase.SEQUENCE and ph is not Phase.HOLD_OFF:
                        self._resequence(i)
                        ph = Phase.SEQUENCE
                    self._ready[i] = False
                    self.problem[i] = Problem.SILENT
                elif hw:
                    if ph is not Phase.SEQUENCE:
                        self._resequence(i)
                        ph = Phase.SEQUENCE
                    self._ready[i] = False
                    self.problem[i] = Problem.FAULT
                elif ph is Phase.SEQUENCE:
                    if self.problem[i] is Problem.SILENT or self.problem[i] is Problem.FAULT:
                        self.problem[i] = Problem.DROPPED  # back: out until ARMED again
                        self._drop_state[i] = self.state[i]
                    if self._ready[i] and self._seq_frames[i] >= ARM_SEQUENCE_CYCLES:
                        self.phase[i] = ph = Phase.ARMING
                        self._arming_since[i] = t
                elif ph is Phase.ARMING:
                    if t - self._arming_since[i] > ARMING_TIMEOUT_S:
                        self.problem[i] = Problem.NOT_ARMING
                        self._resequence(i)
                        self._ready[i] = self.state[i] in _REARMABLE
                        ph = Phase.SEQUENCE
                elif ph is Phase.HOLD_OFF and t >= self._retry_at[i]:
                    self._retry_at[i] = math.inf
                    self._resequence(i)
                    self._ready[i] = self.state[i] in _REARMABLE
                    ph = Phase.SEQUENCE
            arm = ph is Phase.ARMING or ph is Phase.RUNNING
            self.arm_cmd[i] = arm
            if ph is Phase.SEQUENCE or ph is Phase.ARMING or ph is Phase.HOLD_OFF:
                transient = True
            if service_armed:
                av = ph is Phase.RUNNING and not silent and not hw
            else:
                av = not silent and not hw
            if self._available[i] != av:
                self._available[i] = av
                self.available_changes += 1
            mask |= int(self.problem[i]) << (3 * i)
        self.problem_code = mask
        self._transient = transient
        self._all_arm = bool(self.arm_cmd.all())
        if foreign is Foreign.NONE and not self._all_arm:
            foreign = self._foreign_state(t, service_armed)
        self.foreign = foreign

    def _foreign_state(self, t: float, service_armed: bool) -> Foreign:
        """Another commander seen in what the drivers do: ARMED (or spinning while the
        service is disarmed) after the service sent them ARM = 0 for long enough."""
        for i in range(self.n):
            if self.arm_cmd[i] or self._silent[i]:
                continue
            if self._state_armed[i] and t - self._off_since[i] > ARMED_GRACE_S:
                self._foreign_node = i
                return Foreign.ARMED
            if not service_armed and self._spin_since[i] != math.inf:
                self._foreign_node = i
                return Foreign.SPINNING
        return Foreign.NONE

    def after_send(self, t: float, dt: float, speeds_rps: FloatArray, arm: BoolArray,
                   sent: bool) -> None:  # fmt: skip
        """What the service put on the bus at ``t`` (s): the speeds (rev/s, 0 where ARM = 0)
        and ARM bits; ``sent``: the frames went out. Advances the speed model by ``dt`` (s)."""
        if sent:
            arm_bytes = arm.tobytes()
            if not self._transient and arm_bytes == self._all_true:  # arm.all(), 15× faster
                self._off_since.fill(math.inf)  # everybody armed: nothing to count
                self._off_set = False
            elif self._transient or not self._off_set or arm_bytes != self._all_false:
                off_set = True
                for i in range(self.n):
                    if arm[i]:
                        self._off_since[i] = math.inf
                        off_set = False
                    else:
                        if self._off_since[i] == math.inf:
                            self._off_since[i] = t
                        if self.phase[i] is Phase.SEQUENCE and self._ready[i]:
                            self._seq_frames[i] += 1
                self._off_set = off_set
        if dt > 0.0 and dt != self._alpha_dt:
            self._alpha_dt = dt
            self._alpha[:] = 1.0 - np.exp(-dt / self._tau)
        if not _speed_model_nb(self._cmd_rps, speeds_rps, self.model_rps, self._alpha, sent,
                               dt > 0.0):  # fmt: skip
            raise ValueError(f"after_send: {speeds_rps.shape[0]} speeds for {self.n} drivers")

    # ------------------------------------------------------------------ views

    @property
    def silent(self) -> BoolArray:
        return self._silent

    @property
    def faulted(self) -> BoolArray:
        return self._faulted

    @property
    def available(self) -> BoolArray:
        """Drivers the allocation may use (armed: those running under the service's command)."""
        return self._available

    def all_answering(self) -> bool:
        return not self._silent.any()

    def any_answering(self) -> bool:
        return self._any_answering

    def all_armed(self) -> bool:
        """Every driver runs under the service's command."""
        return all(p is Phase.RUNNING for p in self.phase)

    # ------------------------------------------------------------------ texts (not per cycle)

    def problem_text(self) -> str:
        """What is wrong with which driver, and what the service does about it."""
        parts = []
        for i, n in enumerate(self.node_ids):
            p = self.problem[i]
            if p is Problem.SILENT:
                parts.append(f"T{n} silent")
            elif p is Problem.FAULT:
                hw = self.faults[i] & _HARDWARE
                parts.append(f"T{n} fault {hw!s}".replace("DriverFault.", ""))
            elif p is Problem.DROPPED:
                what = "reset" if self._drop_state[i] is DriverState.BOOT else "dropped out"
                parts.append(f"T{n} {self._drop_state[i].name} while armed ({what}): re-arming")
            elif p is Problem.NOT_ARMING:
                parts.append(f"T{n} not ARMED {ARMING_TIMEOUT_S:g} s after ARM = 1 "
                             f"(reports {self.state[i].name}): re-arming")  # fmt: skip
            elif p is Problem.SPEED:
                parts.append(f"T{n} speed {self._depart_rps[i]:.1f} rev/s, commanded "
                             f"{self._cmd_rps[i]:.1f}: stopped, retried in {SPEED_RETRY_S:g} s")
        if not parts:
            return ""
        out = [self.node_ids[i] for i in range(self.n) if self.problem[i] is not Problem.NONE]
        names = ", ".join(f"T{n}" for n in out)
        return "; ".join(parts) + f" ({names} out of the allocation)"

    def foreign_text(self) -> str:
        """What showed another commander, and what the service does about it."""
        f = self.foreign
        if f is Foreign.FRAME:
            m = self._foreign_msg
            if isinstance(m, ThrusterCommand):
                arms = "".join("1" if a else "0" for a in m.arm)
                what = (f"THR_CMD_{'A' if m.first_node == 1 else 'B'} (counter {m.counter}, "
                        f"ARM {arms}) not sent by this service")  # fmt: skip
            elif isinstance(m, TopsideHeartbeat):
                state = m.state.name if m.state is not None else str(m.state_raw)
                what = f"TOPSIDE_HEARTBEAT ({state}, version {m.protocol_version}) not sent " \
                       "by this service"
            else:
                what = "a topside frame not sent by this service"
        elif f is Foreign.ARMED:
            what = f"T{self.node_ids[self._foreign_node]} ARMED although this service sends " \
                   "it ARM = 0"
        elif f is Foreign.SPINNING:
            i = self._foreign_node
            what = f"T{self.node_ids[i]} spinning at {self.speed_rps[i]:.1f} rev/s while " \
                   "this service is disarmed"
        else:
            return ""
        return f"another commander on the bus: {what}; arming refused while it lasts"
