"""The control service: a fixed-rate loop from board frames to thruster commands.

Each cycle, on the injected clock (docs/service.md):

1. run the commands queued by other threads (arm, mode, target, pilot input);
2. take the newest board frames (serial) and map them to the estimator;
3. take the drivers' status frames (CAN);
4. estimate the state at the cycle time;
5. evaluate the failsafes;
6. sample the reference, run the pipeline (law → Jᵀ → allocation → speeds);
7. send the command frames (and the 10 Hz heartbeat);
8. hand a record row to the writer thread, ping systemd's watchdog.

Nothing on this path waits on disk or telemetry. A stall watchdog thread outside the
loop sends disarmed neutral commands when no cycle completed within
``service.stall_timeout_s``; SIGINT/SIGTERM make :meth:`ControlService.run` return
after sending neutral commands.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol, TypeVar

import numpy as np

from controller.config import FailsafeAction, SystemConfig
from controller.dof import DOF_NAMES
from controller.estimation import (
    NominalModel,
    SourceStatus,
    StateEstimator,
    SurfaceCaptureError,
)
from controller.estimation.board_input import BoardInput
from controller.guidance.references import (
    Hold,
    Reference,
    SetpointFollower,
    SetpointOutOfBoundsError,
    warm_reference_kernels,
)
from controller.service.pipeline import ControlPipeline, CycleStatus
from controller.service.realtime import (
    Clock,
    FixedRateScheduler,
    LoopStats,
    MonotonicClock,
    TuningReport,
    WakeRelay,
    restore_thread_scheduling,
    save_thread_scheduling,
    thread_cpus,
    tune_thread,
)
from controller.service.systemd import SdNotifier
from controller.supervision.drivers import DriverMonitor, Foreign
from controller.supervision.failsafes import (
    FAILSAFES,
    Failsafe,
    FailsafeEvent,
    FailsafeMonitor,
    action_in,
)
from controller.supervision.modes import (
    MODES,
    CommandResult,
    ModeEvent,
    ModeManager,
    ModeReference,
    PreArmChecks,
    ResultCode,
    VehicleMode,
)
from firmware_iface.board_protocol import Attitude, BoardDecoder, BoardMessage, Pressure, encode
from firmware_iface.can_link import CanLink, SendResult
from firmware_iface.serial_link import SerialLink
from firmware_iface.thruster_protocol import HEARTBEAT_PERIOD_S as HEARTBEAT_PERIOD
from firmware_iface.thruster_protocol import DriverStatus, TopsideState

log = logging.getLogger("rov.service")

T = TypeVar("T")

#: No valid board frame for this long: the board link is lost (docs/protocol.md §1.7).
BOARD_LINK_TIMEOUT_S = 0.5
#: A closed port is reopened at most this often.
REOPEN_PERIOD_S = 1.0
#: TOPSIDE_HEARTBEAT period (docs/protocol.md §2.2), on its own deadlines t0 + k·period.
HEARTBEAT_PERIOD_S = HEARTBEAT_PERIOD
#: The loop sleeps until this long before a heartbeat deadline and spins the rest (s).
HEARTBEAT_SPIN_S = 0.0015
#: A heartbeat deadline this close ahead counts as reached (float sums of cycle periods), s.
_HB_EPS_S = 1e-6
#: The interpreter's thread switch interval while the loop runs (s; CPython's default 5 ms
#: let another thread hold the loop off between THR_CMD_A and THR_CMD_B for that long).
GIL_SWITCH_INTERVAL_S = 0.0005
#: The loop's sleepers on the other CPUs (WakeRelay) wake this long after the one that ran
#: the last cycle, at most a quarter period: they take over only from a CPU the host held
#: that long, and do not wake beside every cycle (s).
RELAY_BACKUP_S = 0.0005
#: Consecutive failed command sends before the CAN_SEND failsafe is raised.
CAN_FAIL_LIMIT = 3
#: Commands waiting for the loop at most (a stalled loop must not grow a queue).
MAX_QUEUED_COMMANDS = 64


#: Run-record columns, in order (units in docs/service.md).
def _per_dof(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}_{n}" for n in DOF_NAMES)


RECORD_COLUMNS: tuple[str, ...] = (
    "t", "mode", "armed", "status", "lateness_us",
    *_per_dof("eta"), *_per_dof("eta_dot"), *_per_dof("valid"),
    *_per_dof("eta_d"), *_per_dof("eta_d_dot"),
    *_per_dof("tau_bar"), *_per_dof("tau_body"),
    *_per_dof("s"), *_per_dof("f_hat"), *_per_dof("g_hat"), *_per_dof("sigma"),
    *(f"force_T{i + 1}" for i in range(8)), *(f"speed_T{i + 1}" for i in range(8)),
    "failsafes",
)  # fmt: skip


def _dof_units(lin: str, ang: str) -> tuple[str, ...]:
    return (lin,) * 3 + (ang,) * 3


#: The unit of every record column (the CSV's ``# units:`` line; codes: docs/service.md).
RECORD_UNITS: dict[str, str] = dict(zip(RECORD_COLUMNS, (
    "s", "code", "bool", "code", "us",
    *_dof_units("m", "rad"), *_dof_units("m/s", "rad/s"), *("bool",) * 6,
    *_dof_units("m", "rad"), *_dof_units("m/s", "rad/s"),
    *_dof_units("N", "N·m"), *_dof_units("N", "N·m"),
    *_dof_units("m/s", "rad/s"), *_dof_units("m/s²", "rad/s²"),
    *_dof_units("1/kg", "1/(kg·m²)"), *("1",) * 6,
    *("N",) * 8, *("rev/s",) * 8,
    "bitmask",
), strict=True))  # fmt: skip

_MODE_CODE = {m: i for i, m in enumerate(VehicleMode)}
#: (failsafe, estimator source index, stream name) of the three essential streams.
_SENSOR_FAILSAFES = (
    (Failsafe.DEPTH, 0, "pressure"),
    (Failsafe.ATTITUDE, 1, "attitude"),
    (Failsafe.HEADING, 2, "heading"),
)
#: Source states that make a stream's failsafe fire (NEVER_SEEN only while armed).
_LOST = (SourceStatus.STALE, SourceStatus.OUT_OF_RANGE, SourceStatus.FROZEN)
#: Failsafes raised through report_failsafe (watched outside the loop).
_REPORTED = (Failsafe.GCS_LINK,)
_Z_ONLY = (False, False, True, False, False, False)
_STATUS_CODE = {s: i for i, s in enumerate(CycleStatus)}
_NON_FINITE, _SINGULAR = CycleStatus.NON_FINITE, CycleStatus.SINGULAR
#: What each action does, appended to the event of a failsafe raised while armed.
_ACTION_TEXT = {
    FailsafeAction.WARN: "",
    FailsafeAction.NEUTRAL: "every thruster at zero, still armed",
    FailsafeAction.ASCEND: "heave pushes up, no diving",
    FailsafeAction.HOLD: "depth hold",
    FailsafeAction.SURFACE: "surfacing",
    FailsafeAction.DISARM: "disarming",
}
_FS_BIT = {fs: 1 << i for i, fs in enumerate(Failsafe)}


def _status_text(name: str, status: SourceStatus, more: str) -> str:
    return f"{name} {status.value}{more}"


class RecordSink(Protocol):
    """Where record rows go (controller.service.records.RunRecorder has this shape)."""

    def record(self, row: np.ndarray) -> bool: ...


@dataclass(frozen=True)
class ServiceStatus:
    """A snapshot for telemetry and tests (built off the hot path)."""

    t: float
    mode: VehicleMode
    armed: bool
    failsafes: tuple[Failsafe, ...]
    eta: tuple[float, ...]
    eta_dot: tuple[float, ...]
    valid: tuple[bool, ...]
    eta_d: tuple[float, ...]
    speeds_rps: tuple[float, ...]
    cycle_status: CycleStatus


class ControlService:
    """The onboard loop. Links and clock are injected: hardware, HIL simulator or tests."""

    def __init__(
        self,
        cfg: SystemConfig,
        board: SerialLink,
        can_link: CanLink,
        clock: Clock | None = None,
        recorder: RecordSink | None = None,
        notifier: SdNotifier | None = None,
        on_can_frame: Callable[[int, bytes, float], None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.board = board
        self.can = can_link
        self.clock: Clock = clock or MonotonicClock()
        self.recorder = recorder
        self.notifier = notifier or SdNotifier({})
        self.rate_hz = cfg.service.rate_hz
        self.dt = 1.0 / self.rate_hz
        self.stats = LoopStats(late_threshold_us=0.25e6 * self.dt)
        self.estimator = StateEstimator(cfg.estimator, NominalModel.from_vehicle(cfg.vehicle))
        self.pipeline = ControlPipeline(cfg)
        self.modes = ModeManager(degrade_on_sensor_loss=False, disarm_on_failsafe=False)
        self.failsafes = FailsafeMonitor(cfg.failsafe.clear_after_s)
        self.failsafes.action_text = self._action_text
        node_ids = tuple(t.node_id for t in cfg.vehicle.thrusters)
        fcfg = cfg.failsafe
        self.drivers = DriverMonitor(
            node_ids, fcfg.driver_timeout_s,
            tuple(t.time_constant_s for t in cfg.vehicle.thrusters),
            fcfg.driver_speed_tolerance_rps, fcfg.driver_speed_tolerance_frac,
            fcfg.driver_speed_fault_after_s,
        )  # fmt: skip
        self._arm_sent = np.zeros(len(node_ids), dtype=bool)  # the ARM bits put on the bus
        self._speeds_sent = np.zeros(len(node_ids))  # rev/s, 0 where ARM = 0
        self._driver_code = 0  # what the DRIVER failsafe's text says (DriverMonitor.problem_code)
        self.board_input = BoardInput(self.estimator, cfg.serial.board_clock_jump_s,
                                      cfg.estimator.magnetic_declination_rad)
        self.last_board_frame_t = -math.inf
        self._reopen_t = -math.inf
        self.reference: Reference = Hold(np.zeros(6))
        self.eta_d = np.zeros(6)
        self.eta_d_dot = np.zeros(6)
        self.eta_d_ddot = np.zeros(6)
        self.pilot = np.zeros(6)
        self.pilot_t = -math.inf
        self.cycle_status = CycleStatus.DISARMED
        self.armed_on_bus = False
        self._available = np.ones(len(node_ids), dtype=bool)
        self._available_changes = 0  # drivers.available_changes when _available was taken
        self._commands: deque[tuple[Callable[[float], Any], Future[Any]]] = deque()
        self.commands_refused = 0
        self._next_heartbeat = -math.inf  # the heartbeat's next deadline (s)
        self.heartbeats_late = 0  # heartbeat deadlines passed by more than 1 ms
        self._send_failures = 0
        self._cycle_dt = 0.0
        self._last_cycle_t = -math.inf
        #: the surface pressure is known: set in the config, or captured at the surface
        self.surface_known = not cfg.service.capture_surface_pressure
        self.surface_reason = "being captured (the vehicle must float still at the surface)"
        self._surface_try_t = -math.inf
        self._surface_log_t = -math.inf
        self._ever_armed = False
        self._start_t = math.nan
        self._row = np.zeros(len(RECORD_COLUMNS))
        self._zero6 = np.zeros(6)
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._stall_thread: threading.Thread | None = None
        self._last_done_mono = time.monotonic()
        self.stall_events = 0
        self._status_log_t = -math.inf
        self.last_lateness_us = 0.0  # wake-up lateness of the current cycle, µs
        self.last_deadline_s = math.nan  # the current cycle's deadline in run() (clock s)
        self.on_can_frame = on_can_frame
        self.event_log: deque[FailsafeEvent | ModeEvent] = deque(maxlen=1024)
        #: called at the end of every cycle with the cycle time, on the loop's thread: an
        #: observer (telemetry) copies what it needs and returns; it must never block.
        self.cycle_hooks: list[Callable[[float], None]] = []
        #: called with each new failsafe or mode event, on the loop's thread (never block).
        self.event_hooks: list[Callable[[FailsafeEvent | ModeEvent], None]] = []
        self._dof_notice_logged = False
        self._actions = cfg.failsafe.actions
        self.tuning: TuningReport | None = None  # what the loop's thread got (run())
        self.relay: WakeRelay | None = None  # the loop's sleepers, one per CPU (run())
        #: failsafes other parts of the service watch (report_failsafe), with their text
        self._reported: dict[Failsafe, str] = {}
        # the failsafes on flags: their texts as bound methods made once (no closure a cycle)
        self._fs_seen = 0.0
        self._fs_z = 0.0
        self._max_depth_m = cfg.failsafe.max_depth_m
        self._max_depth_hyst_m = cfg.failsafe.max_depth_hysteresis_m
        self._sensor_texts = tuple(partial(self._sensor_text, k) for k in range(3))
        self._neutral_dof = np.zeros(6, dtype=bool)
        self._neutral_of = b""  # the validity's bytes _neutral_dof was made from
        # ModeManager.update runs only when what it looks at changed (mode, validity,
        # drivers answering, neutral) or a command or failsafe action ran (_mode_dirty)
        self._mode_dirty = True
        self._upd_mode = VehicleMode.DISARMED
        self._upd_valid = b""  # the validity's bytes at the last update
        self._upd_answering = False
        self._upd_neutral = False
        self._ref_mode: VehicleMode | None = None  # the mode _ref_on was looked up for
        self._ref_on = False
        self._none_armed = bytes(len(self._arm_sent))  # every ARM bit 0
        self._pilot_timeout_s = cfg.failsafe.pilot_input_timeout_s

    # ------------------------------------------------------------------ commands (any thread)

    def submit(self, fn: Callable[[float], T]) -> Future[T]:
        """Queue ``fn(t)`` to run at the start of the next cycle, on the loop's thread.

        At most :data:`MAX_QUEUED_COMMANDS` wait; beyond that the future fails at once.
        """
        fut: Future[T] = Future()
        if len(self._commands) >= MAX_QUEUED_COMMANDS:
            self.commands_refused += 1
            fut.set_exception(RuntimeError("command queue full: the loop is not running"))
            return fut
        self._commands.append((fn, fut))
        return fut

    def _checks(self, t: float, for_arming: bool) -> PreArmChecks:
        """Pre-arm checks (``for_arming``), or the per-cycle checks ModeManager.update needs."""
        est = self.estimator.output
        answering = self.drivers.all_answering() if for_arming else self.drivers.any_answering()
        blocking = [fs for fs in self.failsafes.active if FAILSAFES[fs].blocks_arming]
        return PreArmChecks.from_mask(
            est.valid,
            answering,
            failsafe_active=bool(blocking),
            failsafe_reason=self.failsafes.reason() if for_arming and blocking else "",
            surface_known=self.surface_known,
            surface_reason=self.surface_reason if for_arming else "",
        )

    def request_arm(self, mode: VehicleMode = VehicleMode.MANUAL) -> Future[CommandResult]:
        def run(t: float) -> CommandResult:
            res = self.modes.request_arm(t, self._checks(t, True), mode)
            if res.accepted and res.code is ResultCode.ACCEPTED:
                self.pipeline.reset()
                self._enter_mode(t, mode)
            return res

        return self.submit(run)

    def request_disarm(self) -> Future[CommandResult]:
        return self.submit(lambda t: self.modes.request_disarm(t))

    def request_mode(self, mode: VehicleMode) -> Future[CommandResult]:
        def run(t: float) -> CommandResult:
            res = self.modes.request_mode(t, mode, self._checks(t, True))
            if res.accepted and res.code is ResultCode.ACCEPTED:
                self._enter_mode(t, mode)
            return res

        return self.submit(run)

    def set_reference(self, ref: Reference) -> Future[CommandResult]:
        """Use ``ref`` (η_d, η̇_d, η̈_d) in TRACK from the next cycle."""

        def run(t: float) -> CommandResult:
            self.reference = ref
            return CommandResult(True, f"reference {type(ref).__name__}", ResultCode.ACCEPTED)

        return self.submit(run)

    def set_target(
        self, eta: tuple[float, ...], mask: tuple[bool, ...] | None = None
    ) -> Future[CommandResult]:
        """A new TRACK target, reached smoothly; refused (not clamped) outside the bounds."""

        def run(t: float) -> CommandResult:
            if self.modes.mode is not VehicleMode.TRACK:
                return CommandResult(False, "target refused: not in TRACK", ResultCode.DENIED_MODE)
            ref = self.reference
            if not isinstance(ref, SetpointFollower):
                ref = SetpointFollower(self.cfg.setpoint, self.eta_d, t)
                self.reference = ref
            try:
                dur = ref.set_target(t, np.asarray(eta, dtype=float), mask)
            except SetpointOutOfBoundsError as exc:
                why = str(exc).removeprefix("setpoint refused: ")
                return CommandResult(False, f"target refused: {why}", ResultCode.DENIED_BAD_REQUEST)
            return CommandResult(
                True, f"target accepted, arrival in {dur:.1f} s", ResultCode.ACCEPTED
            )

        return self.submit(run)

    def set_pilot(self, inputs: tuple[float, ...]) -> Future[CommandResult]:
        """Pilot inputs in [-1, 1] for surge, sway, heave, roll, pitch, yaw (body frame)."""
        v = np.asarray(inputs, dtype=float)
        if v.shape != (6,) or not np.isfinite(v).all() or (np.abs(v) > 1.0).any():
            fut: Future[CommandResult] = Future()
            fut.set_result(
                CommandResult(
                    False,
                    "pilot input refused: need 6 finite values in [-1, 1]",
                    ResultCode.DENIED_BAD_REQUEST,
                )
            )
            return fut

        def run(t: float) -> CommandResult:
            self.pilot[:] = v
            self.pilot_t = t
            return CommandResult(True, "pilot input", ResultCode.ACCEPTED)

        return self.submit(run)

    def report_failsafe(self, fs: Failsafe, active: bool, detail: str = "") -> None:
        """A failsafe another part of the service watches (the ground-station link): raised
        or cleared from the next cycle, its configured action applied there. Any thread."""

        def run(t: float) -> None:
            if active:
                self._reported[fs] = detail
            else:
                self._reported.pop(fs, None)

        self.submit(run)

    def _enter_mode(self, t: float, mode: VehicleMode) -> None:
        est = self.estimator.output
        ref_kind = MODES[mode].reference
        if ref_kind is ModeReference.HOLD:
            hold = np.zeros(6)
            hold[2] = est.eta[2]
            hold[5] = est.eta[5]
            if MODES[mode].closed_loop[0]:  # POSHOLD: x and y held too
                hold[:2] = est.eta[:2]
            self.reference = Hold(hold)
        elif ref_kind is ModeReference.SURFACE:  # SURFACE: from here up to 0 m
            self.reference = SetpointFollower(self.cfg.setpoint, self._start_pose(), t)
            self._surface(t)
        elif ref_kind is ModeReference.TRACK and isinstance(self.reference, Hold):
            self.reference = SetpointFollower(self.cfg.setpoint, self._start_pose(), t)
        if MODES[mode].needs_any_dof:
            bad = self.estimator.invalid_dofs(t)
            if bad:
                log.warning(
                    "TRACK: %s not tracked: %s", ", ".join(bad), self.estimator.invalid_reason(t)
                )

    def _start_pose(self) -> np.ndarray:
        """The estimate, level, as a setpoint follower's start (m, rad)."""
        start = self.estimator.output.eta.copy()
        start[3:5] = 0.0
        # a pose a hair outside the bounds (depth −2 mm at the surface) starts on them
        sp = self.cfg.setpoint
        start[:3] = np.clip(start[:3], sp.position_min_m, sp.position_max_m)
        return start

    def _run_commands(self, t: float) -> None:
        if not self._commands:
            return
        self._mode_dirty = True  # a command may have changed what the mode logic sees
        while self._commands:
            fn, fut = self._commands.popleft()
            if not fut.set_running_or_notify_cancel():
                continue  # cancelled by its sender
            try:
                fut.set_result(fn(t))
            except Exception as exc:  # a command must never take the loop down
                log.exception("command failed")
                fut.set_exception(exc)

    # ------------------------------------------------------------------ inputs

    def _poll_board(self, now: float) -> None:
        if not self.board.link_up:
            if now - self._reopen_t >= REOPEN_PERIOD_S:
                self._reopen_t = now
                if self.board.reopen():
                    log.info("board link: port reopened")
            return
        n = self.board.poll_arrays()  # the frames as the decoder's arrays: no object each
        if n:
            dec = self.board.decoder
            self.board_input.on_arrays(now, n, dec.header, dec.fields)
        if self.board_input.last_frame_t > self.last_board_frame_t:
            self.last_board_frame_t = self.board_input.last_frame_t

    def _receive_can(self, now: float) -> None:
        """The drivers' frames that came in since the last call, stamped ``now`` (s): run
        after this cycle's commands are out (a status burst, eight drivers' 20-Hz statuses
        at once, costs ≈ 100 µs that would otherwise lie between the board's frame and the
        motors' command); the next cycle's :meth:`_update_drivers` acts on them."""
        drivers = self.drivers
        for host_t, msg in self.can.poll(now):
            if isinstance(msg, DriverStatus):
                drivers.on_status(host_t, msg)
            else:  # a command or heartbeat on the bus: CanLink drops its own, so not ours
                drivers.on_foreign_frame(host_t, msg)

    def _update_drivers(self, now: float) -> None:
        """Silence, arming sequence, foreign commander and availability at ``now`` (s), from
        every frame received up to the end of the last cycle."""
        drivers = self.drivers
        drivers.update(now, self.modes.armed)
        if drivers.available_changes != self._available_changes:
            self._available_changes = drivers.available_changes
            avail = drivers.available
            self._available[:] = avail
            self.pipeline.set_available(avail if avail.any() else np.ones_like(avail))

    # ------------------------------------------------------------------ failsafes

    def _evaluate_failsafes(self, now: float) -> None:
        """Every trigger, every cycle, as flags: no text and no closure is built unless a
        failsafe is raised (the texts are bound methods made once, called on a raise)."""
        est = self.estimator.output
        fs = self.failsafes
        active = fs.active
        observe = fs.observe
        up = self.board.link_up
        self._fs_seen = seen = now - self.last_board_frame_t
        bad = (not up) or seen > BOARD_LINK_TIMEOUT_S
        if bad or (active and Failsafe.BOARD_LINK in active):
            observe(now, Failsafe.BOARD_LINK, bad, self._text_board_link)
        st = est.status
        armed = self.modes.armed
        texts = self._sensor_texts
        for k in range(3):
            f, src, _name = _SENSOR_FAILSAFES[k]
            s_ = st[src]
            # a stream never seen is no failsafe while disarmed: arming refuses it anyway
            bad = s_ in _LOST or (armed and s_ is SourceStatus.NEVER_SEEN)
            if bad or (active and f in active):
                observe(now, f, bad, texts[k])
        bad = st[3] in _LOST
        if bad or (active and Failsafe.ACCEL in active):
            observe(now, Failsafe.ACCEL, bad, self._text_accel)
        bad = st[5] in _LOST
        if bad or (active and Failsafe.POSITION in active):
            observe(now, Failsafe.POSITION, bad, self._text_position)
        drivers = self.drivers
        code = drivers.problem_code
        if code or (active and Failsafe.DRIVER in active):
            observe(now, Failsafe.DRIVER, code != 0, drivers.problem_text)
        if code != self._driver_code:
            if code and self._driver_code:  # another driver or another problem
                fs.restate(now, Failsafe.DRIVER, drivers.problem_text())
            self._driver_code = code
        bad = drivers.foreign is not Foreign.NONE
        if bad or (active and Failsafe.FOREIGN_COMMANDER in active):
            observe(now, Failsafe.FOREIGN_COMMANDER, bad, drivers.foreign_text)
        bad = self._send_failures >= CAN_FAIL_LIMIT
        if bad or (active and Failsafe.CAN_SEND in active):
            observe(now, Failsafe.CAN_SEND, bad, self._text_can_send)
        if self._reported:
            for rf, detail in self._reported.items():
                observe(now, rf, True, detail)
        if active:
            for rf in _REPORTED:
                if rf in active and rf not in self._reported:
                    observe(now, rf, False)
        limit = self._max_depth_m
        z = est.eta[2]
        if z > limit - self._max_depth_hyst_m and est.valid[2]:
            self._fs_z = z = float(z)
            bad = z > limit or (bool(active) and Failsafe.MAX_DEPTH in active
                                and z > limit - self._max_depth_hyst_m)
        else:
            bad = False
        if bad or (active and Failsafe.MAX_DEPTH in active):
            observe(now, Failsafe.MAX_DEPTH, bad, self._text_max_depth)

    # the failsafes' texts, built only when one is raised (bound once in __init__)

    def _text_board_link(self) -> str:
        if not self.board.link_up:
            return "serial port down"
        return f"no valid board frame for {self._fs_seen:.2f} s"

    def _sensor_text(self, k: int) -> str:
        _f, src, name = _SENSOR_FAILSAFES[k]
        return _status_text(name, self.estimator.output.status[src], "")

    def _text_accel(self) -> str:
        st = self.estimator.output.status[3]
        return _status_text("accelerometer", st, ": depth rate from pressure")

    def _text_position(self) -> str:
        return _status_text("position", self.estimator.output.status[5], "")

    def _text_can_send(self) -> str:
        return f"{self._send_failures} consecutive sends failed ({self.can.fault.value})"

    def _text_max_depth(self) -> str:
        return f"depth {self._fs_z:.2f} m > {self._max_depth_m:.2f} m"

    # ------------------------------------------------------------------ the cycle

    def cycle(self, lateness_us: float = 0.0) -> CycleStatus:
        """One control cycle at ``clock.now()``."""
        now = self.clock.now()
        self.last_lateness_us = lateness_us
        if math.isnan(self._start_t):
            self._start_t = now
            self.drivers.start(now)  # a start-up grace of one driver timeout
            self.last_board_frame_t = now  # and of one board-link timeout
        dt = self.dt if math.isfinite(self._last_cycle_t) else 0.0
        dt = min(max(now - self._last_cycle_t, 0.0), 5.0 * self.dt) if dt else 0.0
        self._cycle_dt = dt
        self._last_cycle_t = now
        self._run_commands(now)
        self._poll_board(now)
        self._update_drivers(now)
        est = self.estimator.estimate(now)
        self._maybe_capture_surface(now)
        self._evaluate_failsafes(now)
        if self.modes.armed:
            self._update_mode(now, est.valid)
        raised = self.failsafes.take_raised()
        if raised and self.modes.armed:
            self._mode_dirty = True
            self._failsafe_actions(now, raised)
        mode = self.modes.mode
        if mode is not self._ref_mode:  # (an enum's hash is a Python call: once a mode)
            self._ref_mode = mode
            self._ref_on = MODES[mode].reference is not ModeReference.NONE
        if self._ref_on:
            self.reference.sample(now, self.eta_d, self.eta_d_dot, self.eta_d_ddot)
        else:
            self.eta_d[:] = est.eta
            self.eta_d_dot[:] = 0.0
            self.eta_d_ddot[:] = 0.0
        neutral_all = False
        ascend = False
        if self.failsafes.active:
            neutral_all = self._neutral_now(mode)
            for f in self.failsafes.active:
                if action_in(f, mode, self._actions) is FailsafeAction.ASCEND:
                    ascend = True
        neutral_dof = self._neutral_dof
        vb = est.valid.tobytes()
        if vb != self._neutral_of:  # not valid → neutral, redone when the validity changes
            self._neutral_of = vb
            np.logical_not(est.valid, out=neutral_dof)
        pilot_fresh = now - self.pilot_t <= self._pilot_timeout_s
        status = self.pipeline.compute(
            now,
            dt,
            mode,
            est.eta,
            est.eta_dot,
            est.valid,
            self.eta_d,
            self.eta_d_dot,
            self.eta_d_ddot,
            self.pilot,
            pilot_fresh,
            neutral_dof,
            neutral_all,
            ascend,
            est.disturbance,
        )
        if status is _NON_FINITE or status is _SINGULAR:  # (an enum class's attribute: 88 ns)
            self.failsafes.raise_once(
                now,
                Failsafe.NON_FINITE if status is _NON_FINITE else Failsafe.SINGULAR,
                "speeds forced to zero",
            )
        self.cycle_status = status
        self._send(now, self.modes.armed)
        # the estimator's process model: the wrench these speeds ask of the water from now
        self.estimator.on_command(now, self.pipeline.wrench if self.armed_on_bus else self._zero6)
        self._receive_can(now)  # the drivers' statuses: after the commands (the next cycle acts)
        self._record(now, status, lateness_us)
        self._drain_events()
        for cycle_hook in self.cycle_hooks:
            cycle_hook(now)
        self.notifier.watchdog(now)
        self._last_done_mono = time.monotonic()
        return status

    def _update_mode(self, now: float, valid: np.ndarray) -> None:
        """ModeManager.update (drivers not answering → disarm; TRACK's uncontrolled DOF),
        called only when one of its inputs changed: the mode, the validity, the drivers
        answering, the neutral flag, or a command or failsafe action ran since."""
        mode = self.modes.mode
        answering = self.drivers.any_answering()
        neutral = bool(self.failsafes.active) and self._neutral_now(mode)
        v = valid.tobytes()
        if not (self._mode_dirty or mode is not self._upd_mode or v != self._upd_valid
                or answering != self._upd_answering or neutral != self._upd_neutral):
            return
        self._mode_dirty = False
        self._upd_valid = v
        self._upd_answering = answering
        self._upd_neutral = neutral
        checks = self._checks(now, False)
        if neutral:  # every thruster at zero: nothing controlled
            checks = dataclasses.replace(checks, neutral=True)
        self.modes.update(now, checks)
        self._upd_mode = self.modes.mode

    def _neutral_now(self, mode: VehicleMode) -> bool:
        """An active failsafe holds every thruster at zero in ``mode``."""
        for f in self.failsafes.active:
            if action_in(f, mode, self._actions) is FailsafeAction.NEUTRAL:
                return True
        return False

    def _action_text(self, fs: Failsafe) -> str:
        """What ``fs`` does now, for its event (built only when it is raised)."""
        if not self.modes.armed:
            return ""
        return _ACTION_TEXT[action_in(fs, self.modes.mode, self._actions)]

    def _failsafe_actions(self, now: float, raised: list[Failsafe]) -> None:
        """The mode changes the newly raised failsafes ask for (armed only): HOLD enters
        DEPTH_HOLD, SURFACE enters SURFACE (needs depth and attitude only, as ArduSub's),
        DISARM disarms; a mode change that is refused disarms (as ArduSub does). WARN,
        NEUTRAL and ASCEND act each cycle."""
        for f in raised:
            action = action_in(f, self.modes.mode, self._actions)
            if action is FailsafeAction.DISARM:
                self.modes.request_disarm(now)
            elif action in (FailsafeAction.HOLD, FailsafeAction.SURFACE):
                target = (VehicleMode.DEPTH_HOLD if action is FailsafeAction.HOLD
                          else VehicleMode.SURFACE)  # fmt: skip
                res = self.modes.failsafe_mode(now, target, self._checks(now, False))
                if not res.accepted:
                    log.error("FAILSAFE %s: %s; disarming", f.value, res.reason)
                    self.modes.request_disarm(now)
                    continue
                if res.code is ResultCode.ACCEPTED:
                    self._enter_mode(now, target)  # SURFACE's reference: up to 0 m from here
            if not self.modes.armed:
                return

    def _surface(self, now: float) -> None:
        """Depth target 0 m in TRACK, the other DOF where they are (the setpoint speed)."""
        ref = self.reference
        if not isinstance(ref, SetpointFollower):
            ref = SetpointFollower(self.cfg.setpoint, self.eta_d, now)
            self.reference = ref
        target = ref.target.copy()
        target[2] = 0.0
        ref.set_target(now, target, _Z_ONLY)

    def _maybe_capture_surface(self, now: float) -> None:
        """Capture the surface pressure while disarmed before the first arming (the vehicle
        floats at the surface then), one try per capture window; never a fallback: until it
        succeeds, depth-controlling modes are refused with the reason."""
        if self.surface_known:
            return
        if self.modes.armed:
            if not self._ever_armed:
                self._ever_armed = True
                self.surface_reason = (
                    "not captured before the first arming, the vehicle may have left the "
                    "surface: restart the service at the surface, or set [estimator] "
                    "surface_pressure_Pa with [service] capture_surface_pressure = false"
                )
                log.warning("surface pressure %s", self.surface_reason)
            return
        if self._ever_armed:
            return
        w = self.cfg.estimator.surface_capture_window_s
        if now - self._start_t < w or now - self._surface_try_t < w:
            return
        self._surface_try_t = now
        try:
            p = self.estimator.capture_surface_pressure(now)
        except SurfaceCaptureError as exc:
            self.surface_reason = str(exc)
            if now - self._surface_log_t >= 10.0:
                self._surface_log_t = now
                log.warning("surface pressure not captured yet: %s", exc)
            return
        self.surface_known = True
        self.surface_reason = ""
        log.info("surface pressure captured: %.0f Pa", p)

    def _send(self, now: float, armed: bool) -> None:
        """This cycle's two command frames, back to back: each driver's ARM bit from its
        arming sequence (all 0 while disarmed), a disarmed driver's speed 0."""
        arm = self._arm_sent
        sent = self._speeds_sent
        can_ = self.can
        with self._send_lock:
            if self._stop.is_set():
                return
            # the ARM bits, the speeds × ARM and both payloads in one compiled call
            res = can_.send_masked(self.pipeline.speeds, self.drivers.arm_cmd, armed, sent, arm)
            # arm.any(), 15× faster: a bool array's bytes are 0 or 1
            self.armed_on_bus = arm.tobytes() != self._none_armed and res is SendResult.OK
        if now >= self._next_heartbeat - _HB_EPS_S:  # (run() sends it on time when it can)
            self._heartbeat(now)
        ok = res is SendResult.OK
        self.drivers.after_send(now, self._cycle_dt, sent, arm, ok)
        self._send_failures = 0 if ok else self._send_failures + 1

    def _heartbeat_wake_at(self) -> float:
        """The loop sleeps until :data:`HEARTBEAT_SPIN_S` before the heartbeat's deadline,
        then spins to it (:meth:`_spin_to_heartbeat`): a wake-up on a loaded machine is often
        a millisecond or more late, the ± 1 ms of the deadline is not (10 spins of at most
        1.5 ms a second: < 1.5 % of a core). A simulated clock: to the deadline, no spin."""
        if not isinstance(self.clock, MonotonicClock):
            return self._next_heartbeat
        return self._next_heartbeat - HEARTBEAT_SPIN_S

    def _spin_to_heartbeat(self) -> None:
        t = self._next_heartbeat
        clock = self.clock
        if isinstance(clock, MonotonicClock):
            while clock.now() < t:
                pass

    def _heartbeat(self, now: float) -> None:
        """TOPSIDE_HEARTBEAT (ACTIVE while armed: the drivers run only under it), and its next
        deadline on its own grid t0 + k·100 ms, skipping any already passed."""
        nxt = self._next_heartbeat
        if math.isinf(nxt):
            nxt = now
        elif now - nxt > 0.001:
            self.heartbeats_late += 1
        state = TopsideState.ACTIVE if self.modes.armed else TopsideState.STANDBY
        with self._send_lock:
            if self._stop.is_set():
                return
            self.can.send_heartbeat(state)
        nxt += HEARTBEAT_PERIOD_S
        while nxt <= now + _HB_EPS_S:
            nxt += HEARTBEAT_PERIOD_S
        self._next_heartbeat = nxt

    def _record(self, now: float, status: CycleStatus, lateness_us: float) -> None:
        if self.recorder is None:
            return
        est = self.estimator.output
        sig = self.pipeline.law.signals
        r = self._row
        r[0] = now
        r[1] = _MODE_CODE[self.modes.mode]
        r[2] = 1.0 if self.modes.armed else 0.0
        r[3] = _STATUS_CODE[status]
        r[4] = lateness_us
        r[5:11] = est.eta
        r[11:17] = est.eta_dot
        r[17:23] = est.valid
        r[23:29] = self.eta_d
        r[29:35] = self.eta_d_dot
        r[35:41] = self.pipeline.tau_bar
        r[41:47] = self.pipeline.tau_body
        r[47:53] = sig["s"]
        r[53:59] = sig.get("f_hat", 0.0)
        r[59:65] = sig.get("g_hat", 0.0)
        r[65:71] = sig.get("sigma", 0.0)
        r[71:79] = self.pipeline.alloc.forces
        r[79:87] = self.pipeline.speeds
        bits = 0
        for f in self.failsafes.active:
            bits |= _FS_BIT[f]
        r[87] = bits
        self.recorder.record(r)

    def _drain_events(self) -> None:
        if not (self.failsafes.has_pending or self.modes.has_events):
            return
        for ev in self.failsafes.drain():
            self.event_log.append(ev)
            (log.warning if ev.active else log.info)("%s", ev.text)
            for hook in self.event_hooks:
                hook(ev)
        for mev in self.modes.drain_events():
            self.event_log.append(mev)
            log.info("%s", mev.text)
            for hook in self.event_hooks:
                hook(mev)

    # ------------------------------------------------------------------ status

    def status(self) -> ServiceStatus:
        est = self.estimator.output
        return ServiceStatus(
            t=self._last_cycle_t,
            mode=self.modes.mode,
            armed=self.modes.armed,
            failsafes=tuple(self.failsafes.active),
            eta=tuple(float(x) for x in est.eta),
            eta_dot=tuple(float(x) for x in est.eta_dot),
            valid=tuple(bool(x) for x in est.valid),
            eta_d=tuple(float(x) for x in self.eta_d),
            speeds_rps=tuple(float(x) for x in self.pipeline.speeds),
            cycle_status=self.cycle_status,
        )

    # ------------------------------------------------------------------ running

    def send_neutral(self, repeats: int = 3) -> None:
        """Disarmed zero-speed commands (shutdown, stall watchdog)."""
        with self._send_lock:
            for _ in range(repeats):
                self.can.send_command(np.zeros(len(self._available)), False)
            self.can.send_heartbeat(TopsideState.STANDBY)
        self.armed_on_bus = False
        self.drivers.on_neutral_sent()

    def _stall_watchdog(self) -> None:
        timeout = self.cfg.service.stall_timeout_s
        stalled = False
        while not self._stop.wait(timeout / 4.0):
            late = time.monotonic() - self._last_done_mono
            if late > timeout:
                if not stalled:
                    stalled = True
                    self.stall_events += 1
                    log.error(
                        "FAILSAFE loop_stall: no cycle for %.3f s, neutral commands sent "
                        "by the stall watchdog",
                        late,
                    )
                    self.failsafes.raise_once(
                        self._last_cycle_t, Failsafe.LOOP_STALL, f"no cycle for {late:.3f} s"
                    )
                self.send_neutral(1)
            elif stalled:
                stalled = False
                log.info("loop_stall cleared: cycles resumed")

    def start_watchdog(self) -> None:
        if self._stall_thread is None:
            self._last_done_mono = time.monotonic()
            self._stall_thread = threading.Thread(
                target=self._stall_watchdog, name="stall-watchdog", daemon=True
            )
            self._stall_thread.start()

    def warm_up(self) -> None:
        """Run every kernel of the cycle once (numba compilation or cache load) off the loop.

        Leaves no trace: the law's adaptation does not run at dt = 0 and is reset after.
        """
        z = np.zeros(6)
        on = np.ones(6, dtype=bool)
        t0 = time.perf_counter()
        self.pipeline.law.step(0.0, 0.0, z, z, z, z, z, on)
        self.pipeline.law.reset()
        self.pipeline.alloc.allocate(z)
        self.pipeline.alloc.forces_to_speeds()
        self.pipeline.alloc.speeds[:] = 0.0
        self.pipeline.alloc.forces[:] = 0.0
        self.estimator.estimate(self.clock.now())
        # every estimator kernel (each sensor's update, the prediction, the command model)
        # on a throwaway estimator, and the reference's: a numba compile in the loop holds
        # the GIL for 0.1-0.5 s (a cold cache on a fresh install: stalls and stale sensors)
        est = StateEstimator(self.cfg.estimator, NominalModel.from_vehicle(self.cfg.vehicle))
        for k in range(3):
            t = 0.01 * k
            est.on_pressure(t, 101325.0, 10.0)
            est.on_attitude(t, 0.0, 0.0)
            est.on_heading(t, 0.0)
            est.on_angular_rate(t, 0.0, 0.0, 0.0)
            est.on_accel(t, 0.0, 0.0, 9.81)
            est.on_position(t, 0.0, 0.0)
            est.on_command(t, z)
            est.estimate(t + 0.005)
        # the serial path's: the decoder's scan and the frames into the estimator
        dec = BoardDecoder()
        bi = BoardInput(est, self.cfg.serial.board_clock_jump_s)
        msgs: tuple[BoardMessage, ...] = (Attitude(0.0, 0.0), Pressure(101325.0, 10.0))
        for k, msg in enumerate(msgs):
            n = dec.feed_arrays(encode(msg, k, 1000 * k))
            bi.on_arrays(0.1 + 0.001 * k, n, dec.header, dec.fields)
        warm_reference_kernels()
        log.info("warm-up: %.0f ms", (time.perf_counter() - t0) * 1e3)

    def run(
        self,
        stop: threading.Event | None = None,
        duration_s: float | None = None,
        on_start: Callable[[TuningReport], None] | None = None,
    ) -> None:
        """Run cycles at ``rate_hz`` until ``stop`` is set or ``duration_s`` elapsed.

        The calling thread asks for ``[service]`` fifo_priority and cpu_affinity first
        (refusals: one warning); ``on_start`` gets what it got.
        """
        stop = stop or threading.Event()
        svc = self.cfg.service
        # per thread: the loop's own, whichever thread runs it (given back when run returns)
        scheduling = save_thread_scheduling()
        tuning = tune_thread(svc.fifo_priority, svc.cpu_affinity)
        if tuning.refused:
            log.warning("real-time: %s; the loop runs on without (docs/service.md)",
                        tuning.detail)  # fmt: skip
        # a sleeper on each of the loop's CPUs, the first awake runs the cycle (WakeRelay:
        # a virtual machine's host stops one vCPU at a time, the timer armed on it with it)
        cpus: tuple[int, ...] = ()
        if svc.wake_on_every_cpu and isinstance(self.clock, MonotonicClock):
            cpus = thread_cpus()
        relay = WakeRelay(self.clock, cpus, tuning.sched_fifo_priority or 0,
                          backup_s=min(RELAY_BACKUP_S, 0.25 * self.dt))  # fmt: skip
        self.relay = relay
        self.tuning = dataclasses.replace(tuning, wake_cpus=relay.cpus)
        switch = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        self.warm_up()
        if on_start is not None:
            on_start(self.tuning)
        self.start_watchdog()
        self.notifier.ready(f"running at {self.rate_hz:g} Hz")
        # the deadlines' grid from here, after the start-up's last step (the first cycle
        # was 3.5-5 ms "late" in every demo run when it started before the watchdog)
        self._status_log_t = self.clock.now()
        sched = FixedRateScheduler(self.rate_hz, self.clock, self.stats, svc.spin_us * 1e-6)
        try:
            relay.run(self._steps(stop, sched, duration_s))
        finally:
            self.shutdown()
            sys.setswitchinterval(switch)
            restore_thread_scheduling(scheduling)

    def _steps(self, stop: threading.Event, sched: FixedRateScheduler,
               duration_s: float | None) -> Iterator[float]:  # fmt: skip
        """The loop as steps (:class:`WakeRelay`): each yields when it is next due."""
        clock = self.clock
        # the grid from the first step: the relay's sleepers are started and pinned by then
        # (threads made, SCHED_FIFO asked: the first cycle was 9.9 ms late beside 2 burners)
        sched.reset()
        t_end = math.inf if duration_s is None else sched.deadline + duration_s
        while not stop.is_set():
            # the heartbeat on its own deadlines, those due up to this cycle's first
            while self._next_heartbeat <= sched.deadline + _HB_EPS_S and not stop.is_set():
                yield self._heartbeat_wake_at()
                self._spin_to_heartbeat()
                self._heartbeat(clock.now())
            yield sched.wake_at()
            deadline, woke = sched.woken()
            if woke >= t_end:
                return
            self.last_deadline_s = deadline
            self.cycle((woke - deadline) * 1e6)
            sched.done(deadline, woke)
            if woke - self._status_log_t >= self.cfg.service.status_log_period_s:
                self._status_log_t = woke
                self._log_status()

    def _log_status(self) -> None:
        f = self.stats.snapshot()
        log.info(
            "loop: %d cycles, lateness p50 %.0f µs p99 %.0f µs max %.0f µs, cycle p99 "
            "%.0f µs, %d missed; mode %s%s",
            f.cycles,
            f.lateness_us_p50,
            f.lateness_us_p99,
            f.lateness_us_max,
            f.cycle_us_p99,
            f.missed_deadlines,
            self.modes.mode.name,
            f", failsafes: {self.failsafes.reason()}" if self.failsafes.any_active else "",
        )

    def shutdown(self) -> None:
        """Neutral commands first, then stop the watchdog; idempotent."""
        if self._stop.is_set():
            return
        self.notifier.stopping()
        self.send_neutral(3)
        self._stop.set()
        if self._stall_thread is not None:
            self._stall_thread.join(timeout=1.0)
        log.info("service stopped: neutral commands sent")
