"""The control service's end of the ground-station boundary (:mod:`controller.gcs.channel`).

:class:`LoopPort` lives in the service's process. On the loop's thread it runs two hooks
and nothing else: the cycle hook copies the cycle into the shared snapshot (never
waiting: a copy the bridge's read holds up is skipped and counted) and the event hook
appends the event to a bounded deque. One thread of its own (``gcs-port``) turns the
bridge's requests into the service's thread-safe requests (``submit``, ``request_*``),
answers them when the loop ran them, forwards the events and, once a second, the loop's
figures. A request the loop has not run by its deadline is dropped there, never run
late. The bridge's work (its link, parsing, telemetry) happens on the other side of the
pipe: in its own process by default, so a flood of packets costs the loop neither CPU
time on its core's share nor the GIL.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from controller.estimation import Source
from controller.gcs.channel import (
    Arm,
    Disarm,
    Event,
    GcsState,
    LoopInfo,
    Pilot,
    Reply,
    ReportFailsafe,
    SetGain,
    SetMode,
    SetTarget,
)
from controller.gcs.params import GainTable
from controller.gcs.snapshot import (
    CYCLE_CODE,
    FAILSAFE_BIT,
    LAW_SIGNALS,
    MODE_CODE,
    SOURCE_CODE,
    SharedSnapshot,
    pack_header,
)
from controller.guidance.references import SetpointFollower
from controller.service.loop import ControlService
from controller.supervision.failsafes import Failsafe, FailsafeEvent
from controller.supervision.modes import (
    MODES,
    CommandResult,
    ModeEvent,
    ResultCode,
    VehicleMode,
)

__all__ = ["HOOK_WINDOW", "HookStats", "LoopPort"]

log = logging.getLogger("rov.gcs")

#: The port thread wakes at least this often (answers, events), s.
PORT_POLL_S = 0.01
#: Requests taken from the pipe per wake-up (the bridge keeps at most 16 in flight).
MAX_REQUESTS_PER_WAKE = 64
#: The hook keeps its last this many call times for percentiles.
HOOK_WINDOW = 1024
#: Events kept for the bridge while it does not read them (oldest dropped).
MAX_EVENTS = 512
#: LoopInfo period, s.
LOOP_INFO_PERIOD_S = 1.0


@dataclass(frozen=True)
class HookStats:
    """Cost of the cycle hook on the loop's thread."""

    calls: int
    copies: int  # cycles whose state was copied into the snapshot
    skipped: int  # copies skipped because the bridge held the snapshot lock
    mean_us: float  # over all calls
    max_us: float
    p50_us: float  # over the last HOOK_WINDOW calls
    p99_us: float


@dataclass
class _Pending:
    id: int
    future: Future[Any]
    kind: str  # "arm" …, for the reply
    gain: str = ""


_EXPIRED = object()


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class LoopPort:
    """Hooks into ``service`` and serves the bridge at the other end of ``conn``.

    Args:
        service: the control service.
        shared: the snapshot the hook writes.
        conn: this side of the duplex pipe to the bridge.
        gains: the live gains (applied on the loop's thread).
        copy_period_s: the hook copies at most this often (loop time, s).
        clock: monotonic clock shared with the bridge (s): request deadlines, snapshot
            age, pilot input age. ``time.monotonic`` across processes.
    """

    def __init__(
        self,
        service: ControlService,
        shared: SharedSnapshot,
        conn: Connection,
        gains: GainTable,
        copy_period_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.service = service
        self.shared = shared
        self.conn = conn
        self.gains = gains
        self.clock = clock
        self.copy_period_s = copy_period_s
        self._last_copy_t = -math.inf
        snap = shared.snap
        self._buf = snap.buf
        self._arrays = snap.arrays
        est = service.estimator.output
        self._est = est
        law = service.pipeline.law
        sig = law.signals
        zeros = np.zeros(6)
        self._sources: tuple[np.ndarray, ...] = (
            est.eta, est.eta_dot, est.valid, service.eta_d, service.eta_d_dot,
            est.raw[Source.PRESSURE, 1:3],
            *(
                service.pipeline.tau_bar if name == "tau_bar" else sig.get(name, zeros)
                for name, _ in LAW_SIGNALS
            ),
            service.pipeline.speeds, service.drivers.voltage_V, service.drivers.current_A,
        )  # fmt: skip
        if sum(a.size for a in self._sources) != self._arrays.size:
            raise AssertionError("snapshot layout does not match the service's arrays")
        self._hook_calls = 0
        self._hook_copies = 0
        self._hook_skipped = 0
        self._hook_ns_total = 0
        self._hook_ns_max = 0
        self._hook_ns_ring = [0] * HOOK_WINDOW
        self._events: deque[Event] = deque(maxlen=MAX_EVENTS)
        self._pending: list[_Pending] = []
        self._pilot: tuple[float, ...] = (0.0,) * 6
        self._pilot_t = -math.inf
        self._pilot_future: Future[Any] | None = None
        self._failsafe_reported = False
        self._gcs_connected = False
        self._peer_gone = False
        self._closing = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._attached = False

    # ------------------------------------------------------------------ lifecycle

    def attach(self) -> None:
        """Hook into the service and start the port thread (idempotent)."""
        if self._attached:
            return
        self._attached = True
        self.service.event_hooks.append(self.on_event)
        self.service.cycle_hooks.append(self.on_cycle)
        self._thread = threading.Thread(target=self._run, name="gcs-port", daemon=True)
        self._thread.start()

    def closing(self) -> None:
        """The bridge is being stopped on purpose: its end of the pipe closing is no
        failure (no GCS-link failsafe, no error)."""
        self._closing = True

    def detach(self) -> None:
        """Unhook, stop the thread, clear a reported GCS failsafe; idempotent."""
        if not self._attached:
            return
        self._attached = False
        with contextlib.suppress(ValueError):
            self.service.cycle_hooks.remove(self.on_cycle)
        with contextlib.suppress(ValueError):
            self.service.event_hooks.remove(self.on_event)
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if self._failsafe_reported:
            self._failsafe_reported = False
            self.service.report_failsafe(Failsafe.GCS_LINK, False)  # cleared after the hold-off
        # the views into shared memory must go before the segment can be released
        self._buf = self._arrays = np.zeros(0)

    @property
    def hooked(self) -> bool:
        """The cycle hook is in the service's hooks."""
        return self.on_cycle in self.service.cycle_hooks

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ loop thread

    def on_cycle(self, t: float) -> None:
        """The cycle hook (loop thread): copy the cycle; never waits."""
        t_ns = time.perf_counter_ns()
        self._hook_calls += 1
        # (1 µs of slack: cycle times are floats, 0.01 − 0.005 − 0.005 need not be ≥ 0)
        if t - self._last_copy_t >= self.copy_period_s - 1e-6 or t < self._last_copy_t:
            lock = self.shared.lock
            if lock.acquire(False):
                try:
                    svc = self.service
                    bits = 0
                    for f in svc.failsafes.active:
                        bits |= FAILSAFE_BIT[f]
                    st = self._est.status
                    pack_header(self._buf, (
                        t, self.clock(), MODE_CODE[svc.modes.mode],
                        1.0 if svc.modes.armed else 0.0, CYCLE_CODE[svc.cycle_status],
                        float(bits), SOURCE_CODE[st[0]], SOURCE_CODE[st[1]],
                        SOURCE_CODE[st[2]], SOURCE_CODE[st[3]], SOURCE_CODE[st[4]],
                        SOURCE_CODE[st[5]], self._est.surface_pressure_Pa,
                    ))  # fmt: skip
                    np.concatenate(self._sources, out=self._arrays)
                finally:
                    lock.release()
                self._last_copy_t = t
                self._hook_copies += 1
            else:
                self._hook_skipped += 1
        dt = time.perf_counter_ns() - t_ns
        self._hook_ns_total += dt
        self._hook_ns_ring[self._hook_calls % HOOK_WINDOW] = dt
        if dt > self._hook_ns_max:
            self._hook_ns_max = dt

    def on_event(self, ev: FailsafeEvent | ModeEvent) -> None:
        """The event hook (loop thread): queue the event for a STATUSTEXT."""
        self._events.append(Event(int(ev.severity), ev.text))

    @property
    def hook_stats(self) -> HookStats:
        calls = self._hook_calls
        ring = np.array(self._hook_ns_ring[: min(calls, HOOK_WINDOW)], dtype=float) / 1e3
        p50, p99 = np.percentile(ring, [50, 99]) if ring.size else (0.0, 0.0)
        return HookStats(
            calls,
            self._hook_copies,
            self._hook_skipped,
            self._hook_ns_total / calls / 1e3 if calls else 0.0,
            self._hook_ns_max / 1e3,
            float(p50),
            float(p99),
        )

    # ------------------------------------------------------------------ port thread

    def _run(self) -> None:
        next_info = 0.0
        while not self._stop.is_set():
            try:
                if not self._peer_gone and self.conn.poll(PORT_POLL_S):
                    self._receive()
                elif self._peer_gone:
                    self._stop.wait(PORT_POLL_S)
                self._answer()
                self._flush_events()
                now = time.monotonic()
                if now >= next_info:
                    next_info = now + LOOP_INFO_PERIOD_S
                    self._send(LoopInfo(self._load_permille()))
            except Exception:  # the port must outlive any one bad request
                log.exception("MAVLink port: unexpected error")
                self._stop.wait(PORT_POLL_S)

    def _send(self, msg: Any) -> None:
        if self._peer_gone:
            return
        try:
            self.conn.send(msg)
        except (OSError, EOFError, ValueError):
            self._on_peer_gone()

    def _on_peer_gone(self) -> None:
        if self._peer_gone:
            return
        self._peer_gone = True
        if self._closing:
            return
        log.error("MAVLink: the ground-station bridge stopped")
        if self._gcs_connected and not self._failsafe_reported:
            self._failsafe_reported = True
            self.service.report_failsafe(
                Failsafe.GCS_LINK, True, "the ground-station bridge stopped"
            )

    def _load_permille(self) -> int:
        f = self.service.stats.snapshot()
        if not f.cycles or not math.isfinite(f.cycle_us_p50):
            return 0
        return max(0, min(1000, round(f.cycle_us_p50 / (1e6 * self.service.dt) * 1000.0)))

    def _flush_events(self) -> None:
        while self._events and not self._peer_gone:
            self._send(self._events.popleft())

    def _receive(self) -> None:
        for _ in range(MAX_REQUESTS_PER_WAKE):
            try:
                msg = self.conn.recv()
            except (EOFError, OSError):
                self._on_peer_gone()
                return
            self._handle(msg)
            if not self.conn.poll():
                return

    def _handle(self, msg: Any) -> None:
        svc = self.service
        if isinstance(msg, Pilot):
            self._on_pilot(msg)
        elif isinstance(msg, ReportFailsafe):
            self._failsafe_reported = msg.active
            svc.report_failsafe(Failsafe.GCS_LINK, msg.active, msg.detail)
        elif isinstance(msg, GcsState):
            self._gcs_connected = msg.connected
        elif isinstance(msg, Arm):
            mode = msg.mode
            self._guarded(msg.id, msg.deadline, "arm", lambda t: svc.request_arm(mode))
        elif isinstance(msg, Disarm):
            self._guarded(msg.id, msg.deadline, "disarm", lambda t: svc.request_disarm())
        elif isinstance(msg, SetMode):
            self._guarded(msg.id, msg.deadline, "mode", self._set_mode_fn(msg.mode))
        elif isinstance(msg, SetTarget):
            self._guarded(msg.id, msg.deadline, "target", self._target_fn(msg.eta, msg.mask))
        elif isinstance(msg, SetGain):
            p = self.gains.find(msg.name)
            if p is None:
                self._send(Reply(msg.id, False, f"{msg.name}: no such gain",
                                 ResultCode.DENIED_BAD_REQUEST.value))  # fmt: skip
                return
            value = msg.value
            table = self.gains
            self._guarded(msg.id, msg.deadline, "gain", lambda t: table.apply(p, value), p.name)
        else:
            log.warning("MAVLink port: unknown request %r ignored", type(msg).__name__)

    def _set_mode_fn(self, mode: VehicleMode) -> Callable[[float], Any]:
        svc = self.service

        def run(t: float) -> Any:
            if not svc.modes.armed:
                if not MODES[mode].allows_arming:
                    why = f"{mode.name} cannot be armed into: arm, then change to it"
                    self._events.append(Event(4, why))  # MAV_SEVERITY_WARNING
                    return CommandResult(False, why, ResultCode.DENIED_BAD_REQUEST)
                return CommandResult(True, f"{mode.name} selected", ResultCode.ACCEPTED), True
            return svc.request_mode(mode)

        return run

    def _target_fn(self, eta: tuple[float, ...], mask: tuple[bool, ...]) -> Callable[[float], Any]:
        svc = self.service

        def run(t: float) -> Any:
            ref = svc.reference
            if isinstance(ref, SetpointFollower) and svc.modes.mode is VehicleMode.TRACK:
                cur = ref.target
                same = all(
                    not mk or abs(_wrap_pi(a - b) if i == 5 else a - b) < 1e-6
                    for i, (mk, a, b) in enumerate(zip(mask, eta, cur, strict=True))
                )
                if same:  # a GCS streaming the same target: no replanning
                    return CommandResult(True, "target unchanged", ResultCode.UNCHANGED)
            return svc.set_target(eta, mask)

        return run

    def _guarded(
        self, rid: int, deadline: float, kind: str, fn: Callable[[float], Any], gain: str = ""
    ) -> None:
        """``service.submit(fn)``, dropped on the loop (never run) after ``deadline``."""
        clock = self.clock
        if clock() > deadline:
            self._send(Reply(rid, False, "dropped: it reached the vehicle too late", "expired"))
            return

        def run(t: float) -> Any:
            if clock() > deadline:
                return _EXPIRED
            return fn(t)

        self._pending.append(_Pending(rid, self.service.submit(run), kind, gain))

    def _answer(self) -> None:
        keep: list[_Pending] = []
        for p in self._pending:
            fut = p.future
            selected = False
            while fut.done():
                try:
                    r = fut.result()
                except Exception as exc:
                    self._send(Reply(p.id, False, f"failed on the control loop: {exc}", "failed"))
                    break
                if isinstance(r, Future):  # a request queued by the guarded function
                    fut = p.future = r
                    continue
                if isinstance(r, tuple):  # (result, selected): SetMode while disarmed
                    r, selected = r
                if r is _EXPIRED:
                    self._send(Reply(p.id, False, "dropped: the control loop did not run it "
                                     "in time", "expired"))  # fmt: skip
                elif isinstance(r, CommandResult):
                    value = math.nan
                    if p.gain:
                        gp = self.gains.find(p.gain)
                        value = self.gains.value(gp) if gp is not None else math.nan
                    self._send(Reply(p.id, r.accepted, r.reason, r.code.value, selected, value))
                else:
                    self._send(Reply(p.id, True, "done", ResultCode.ACCEPTED.value))
                break
            else:
                keep.append(p)
        self._pending = keep

    # ---- pilot input: coalesced, the newest one only, never older than the pilot timeout

    def _on_pilot(self, msg: Pilot) -> None:
        self._pilot = msg.inputs
        self._pilot_t = self.clock()
        if self._pilot_future is None or self._pilot_future.done():
            self._pilot_future = self.service.submit(self._apply_pilot)

    def _apply_pilot(self, t: float) -> Any:
        """Loop thread: the newest pilot input, unless it is older than the pilot timeout."""
        if self.clock() - self._pilot_t > self.service.cfg.failsafe.pilot_input_timeout_s:
            return None
        return self.service.set_pilot(self._pilot)

