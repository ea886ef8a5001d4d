"""``rov-hil demo``: the simulator and the real control service over a real pty and a
python-can bus, one scenario, a summary and plots in ``runs/<timestamp>/``.

Two clocks:

* **real time** (default): the simulator runs in its own thread on the wall clock, the
  service runs its own fixed-rate loop (``ControlService.run``) in another; they meet only
  through the pseudo-terminal and the CAN bus;
* **lockstep** (``--lockstep``): one simulated clock; each control period the simulator
  advances its physics steps, the bytes it wrote are let through the pty, then the
  service runs one cycle. As fast as the CPU allows, and deterministic for a seed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import itertools
import json
import logging
import math
import os
import select
import sys
import termios
import threading
import time
import tty
from concurrent.futures import Future
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.config import (
    CONFIG_DIR,
    DEFAULT_VEHICLE_CONFIG,
    SystemConfig,
    load_system_config,
)
from controller.dof import DOF_NAMES
from controller.guidance.mission import make_reference
from controller.kinematics import STATUS_OK, jacobian_into, jacobian_into_nb
from controller.service.logging_bus import LoggingBus
from controller.service.loop import RECORD_COLUMNS, ControlService
from controller.service.realtime import (
    FixedRateScheduler,
    MonotonicClock,
    TuningReport,
    merge,
    release_cpu_latency,
    restore_helper_threads,
    tune_helpers_below,
    tune_process,
)
from controller.service.records import CanTrafficLog, make_run_recorder
from controller.supervision.failsafes import FailsafeEvent
from controller.supervision.modes import CommandResult, ModeEvent, VehicleMode
from firmware_iface.can_link import CanLink
from firmware_iface.pair_bus import SocketPairBus
from firmware_iface.serial_link import SerialLink
from hil_sim.harness import IN_PROCESS_BUSES
from hil_sim.plant import Plant
from hil_sim.scenario import (
    HilConfig,
    ScenarioConfig,
    load_hil_config,
    load_scenario,
)
from hil_sim.simulator import FaultyBus, HilSimulator, _matvec_nb

log = logging.getLogger("rov.hil.demo")
FloatArray = NDArray[np.float64]
_ids = itertools.count()
#: A refused arm request is asked again this much later (s), as a pilot would.
ARM_RETRY_S = 1.0


class AdaptiveBounds:
    """The range each adaptive state of the law took over a run, against its projection set
    (RAFSMC: Θ̂_f in [−Θ_f,max, Θ_f,max], the ĝ rules in [g_min, g_max], σ in [σ_min, σ(0)];
    AFSMC2: Θ̂_f). Sampled every cycle (min/max in place)."""

    def __init__(self) -> None:
        self.ranges: dict[str, FloatArray] = {}  # name -> (2, 6): per-DOF min, max
        self.bounds: dict[str, tuple[FloatArray, FloatArray]] = {}
        self._tmp = np.zeros(6)
        self._law: Any = None
        self._states: list[tuple[str, FloatArray, FloatArray, FloatArray]] = []
        # compiled (or loaded) now for both layouts (a rule table, σ's column view), not in
        # the first cycle: a real-time demo calls observe() inside the loop's cycle
        r = np.zeros((2, 6))
        _range_nb(np.zeros((6, 2)), r)
        _range_nb(np.zeros(6)[:, None], r)

    def observe(self, law: Any) -> None:
        if law is not self._law:  # the states and their sets, once per law
            self._law = law
            self._states = self._states_of(law)
        for name, x, lo, hi in self._states:
            r = self.ranges.get(name)
            if r is None:
                r = self.ranges[name] = np.array([np.full(6, np.inf), np.full(6, -np.inf)])
                self.bounds[name] = (lo, hi)
            _range_nb(x, r)

    @staticmethod
    def _states_of(law: Any) -> list[tuple[str, FloatArray, FloatArray, FloatArray]]:
        """(name, the law's state array, its lower and upper bounds per DOF)."""
        states = []
        if hasattr(law, "theta_f"):
            lim = np.full(6, float(law.cfg.theta_f_max))
            states.append(("theta_f", law.theta_f, -lim, lim))
        if hasattr(law, "theta_m") and hasattr(law, "sigma"):
            c = law.cfg
            states.append(("theta_m", law.theta_m, np.array(c.g_min), np.array(c.g_max)))
            states.append(("sigma", law.sigma[:, None], np.array(c.sigma_min), np.array(c.sigma0)))
        return states

    def inside(self, tol: float = 1e-12) -> bool:
        """Every state stayed within its projection set."""
        for name, r in self.ranges.items():
            lo, hi = self.bounds[name]
            if (r[0] < lo - tol).any() or (r[1] > hi + tol).any():
                return False
        return True


@njit(cache=True)
def _range_nb(x: FloatArray, r: FloatArray) -> None:
    """``r[0, i]`` = min(``r[0, i]``, min of row i of ``x``), ``r[1, i]`` the same for max;
    a NaN stays, as numpy's minimum and maximum keep it."""
    for i in range(x.shape[0]):
        lo, hi = r[0, i], r[1, i]
        for j in range(x.shape[1]):
            v = x[i, j]
            if math.isnan(v):
                lo = hi = v
            elif v < lo:
                lo = v
            if v > hi:
                hi = v
        r[0, i], r[1, i] = lo, hi


class SimClock:
    """The lockstep clock: the service reads the simulator's time."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


@njit(cache=True)
def _truth_row_nb(i: int, t: float, x: FloatArray, dist: FloatArray, thrust: FloatArray,
                  rotor: FloatArray, drv_armed: float, J: FloatArray, tt: FloatArray,
                  eta: FloatArray, eta_dot: FloatArray, dist_c: FloatArray,
                  thrust_c: FloatArray, rotor_c: FloatArray, armed_c: FloatArray) -> int:
    """Row ``i`` of the truth trace: t, η, η̇ = J(η) ν (``J`` a (6, 6) scratch), the sea's
    acceleration, the thrust and the rotor speed per thruster, the drivers armed; returns
    J's STATUS_* code (η̇ not written unless STATUS_OK)."""
    tt[i] = t
    for k in range(6):
        eta[i, k] = x[k]
        dist_c[i, k] = dist[k]
    for k in range(thrust.shape[0]):
        thrust_c[i, k] = thrust[k]
        rotor_c[i, k] = rotor[k]
    armed_c[i, 0] = drv_armed
    status = jacobian_into_nb(x[3], x[4], x[5], J)
    if status != STATUS_OK:
        return status
    _matvec_nb(J, x[6:], eta_dot[i])
    return status


@dataclass
class Trace:
    """Preallocated time series; rows beyond capacity are counted, not stored."""

    t: FloatArray
    cols: dict[str, FloatArray]
    n: int = 0
    dropped: int = 0

    @classmethod
    def empty(cls, capacity: int, widths: dict[str, int]) -> Trace:
        return cls(np.full(capacity, np.nan), {k: np.full((capacity, w), np.nan)
                                               for k, w in widths.items()})  # fmt: skip

    def add(self, t: float, **values: Any) -> None:
        i = self.n
        if i >= self.t.size:
            self.dropped += 1
            return
        self.t[i] = t
        for k, v in values.items():
            self.cols[k][i] = v
        self.n = i + 1

    def view(self, key: str) -> FloatArray:
        return self.cols[key][: self.n]

    @property
    def times(self) -> FloatArray:
        return self.t[: self.n]


def vehicle_config_path(sc: ScenarioConfig) -> Path:
    """The vehicle config a scenario runs with: its controller file, or the shipped one."""
    if sc.controller_file:
        return CONFIG_DIR / sc.controller_file
    return DEFAULT_VEHICLE_CONFIG


def service_config(system: SystemConfig, sc: ScenarioConfig) -> SystemConfig:
    """The service's config for a run: surface capture only if the vehicle starts there."""
    at_surface = abs(sc.initial_eta[2]) < 0.05
    return dataclasses.replace(
        system, service=dataclasses.replace(system.service, capture_surface_pressure=at_surface)
    )


#: a lockstep run hands its record's rows to the writer this many at a time (≈ 180 KB:
#: well inside the writer process's pipe, so the loop never waits for it)
LOCKSTEP_HAND_OVER_ROWS = 256

class HilRun:
    """One scenario run: simulator + service wired over a pty and a CAN bus."""

    def __init__(
        self,
        scenario: ScenarioConfig,
        out_dir: Path,
        *,
        lockstep: bool,
        duration_s: float | None = None,
        system: SystemConfig | None = None,
        hil: HilConfig | None = None,
        progress: bool = True,
        can_log: bool = True,
        mavlink: bool | None = None,
        mavlink_tlog: bool = True,
        bus: str = "socketpair",
    ) -> None:
        """``system``: the vehicle config (default: the scenario's controller file or the
        shipped one); ``mavlink``: the ground-station link on (True) or off (False), or
        as the config says in real time (None); ``mavlink_tlog``: the bridge writes
        ``vehicle.tlog`` into ``out_dir`` unless the config names its own; ``bus``: the CAN
        bus between service and simulator, one of :data:`~hil_sim.harness.IN_PROCESS_BUSES`."""
        if bus not in IN_PROCESS_BUSES:
            raise ValueError(f"HilRun: bus {bus!r}: one of {', '.join(IN_PROCESS_BUSES)}")
        self.sc = scenario
        self.duration = duration_s if duration_s is not None else scenario.duration_s
        self.out = out_dir
        self.lockstep = lockstep
        self.progress = progress
        base = system if system is not None else load_system_config(vehicle_config_path(scenario))
        if mavlink_tlog and base.mavlink.enabled and not base.mavlink.tlog:
            # the vehicle's own telemetry log, with the run (pymavlink/MAVExplorer read it)
            tlog = str(out_dir / "vehicle.tlog")
            base = dataclasses.replace(base, mavlink=dataclasses.replace(base.mavlink, tlog=tlog))
        self.system = service_config(base, scenario)
        self.hil = hil or load_hil_config()
        out_dir.mkdir(parents=True, exist_ok=True)
        # serial: a real pseudo-terminal
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.pty_path = os.ttyname(self.slave)
        # CAN in one process: a socket pair (one system call a frame, nothing handed back
        # to its sender, as SocketCAN), or python-can's virtual bus (a deep copy a frame)
        svc_bus: can.BusABC
        self.driver_bus: can.BusABC
        if bus == "socketpair":
            svc_bus, self.driver_bus = SocketPairBus.pair()
        else:
            channel = f"hil-{os.getpid()}-{next(_ids)}"
            self.driver_bus = can.Bus(interface="virtual", channel=channel)
            svc_bus = can.Bus(interface="virtual", channel=channel)
        self.can_log = CanTrafficLog(out_dir / "can.log") if can_log else None
        if self.can_log is not None:
            self.can_log.start()
        self.clock: SimClock | MonotonicClock = SimClock() if lockstep else MonotonicClock()
        self._t0_wall = time.monotonic()
        if self.can_log is not None:
            svc_bus = LoggingBus(svc_bus, self.can_log, self._now)
        self.sim = HilSimulator(self.system, self.hil, scenario, self._write_board,
                                self.driver_bus)  # fmt: skip
        svc_bus = FaultyBus(svc_bus, lambda: self.sim.can_send_failing)
        self.serial = SerialLink(self.pty_path, self.system.serial.baudrate)
        self.can = CanLink(bus=svc_bus, send_timeout_s=self.system.can.send_timeout_s)
        # lockstep: the loop itself hands the rows over every LOCKSTEP_HAND_OVER_ROWS (no
        # writer thread competing for the GIL; the writer process formats them on the
        # other core meanwhile); real time: the writer thread, every flush period
        flush_s = 3600.0 if lockstep else self.system.records.flush_period_s
        self.recorder = make_run_recorder(self.system.records.writer, out_dir / "run.csv",
                                          RECORD_COLUMNS, ring_rows=self.system.records.ring_rows,
                                          flush_period_s=flush_s)  # fmt: skip
        self.recorder.start()
        self.service = ControlService(self.system, self.serial, self.can, self.clock,
                                      recorder=self.recorder)  # fmt: skip
        rate = self.system.service.rate_hz
        cap = int(self.duration * rate * 1.2) + 1000
        self.svc_trace = Trace.empty(cap, {"eta_d": 6, "eta_d_dot": 6, "eta_d_ddot": 6,
                                           "eta": 6, "eta_dot": 6, "valid": 6, "closed": 6,
                                           "s": 6, "f_hat": 6, "g_hat": 6, "sigma": 6,
                                           "tau_bar": 6, "force": 8, "speed": 8,
                                           "lateness": 1, "armed": 1})  # fmt: skip
        self.truth = Trace.empty(cap, {"eta": 6, "eta_dot": 6, "dist_accel": 6, "thrust": 8,
                                       "rotor": 8, "drv_armed": 1})  # fmt: skip
        self._bound_law: Any = None  # the law _on_cycle's sources are bound to
        self._bound: list[tuple[FloatArray, Any]] = []
        self.adaptive = AdaptiveBounds()
        self.events: list[FailsafeEvent | ModeEvent] = []
        # telemetry to a ground station on this machine (real time only: a GCS cannot make
        # sense of a lockstep clock running many times faster than the wall)
        self.bridge = None
        if (mavlink if mavlink is not None else not lockstep) and self.system.mavlink.enabled:
            from controller.gcs.bridge import MavlinkBridge

            self.bridge = MavlinkBridge(self.service, self.system.mavlink)
            try:
                self.bridge.start()
            except Exception:
                self.bridge = None
                self.close()  # what was opened so far
                raise
        self.service.cycle_hooks.append(self._on_cycle)
        self.service.event_hooks.append(self.events.append)
        self.armed_at = math.nan  # when the service accepted the arm (s, simulated)
        self._arm_future: Future[CommandResult] | None = None
        self._arm_t = math.nan
        self._next_arm_t = scenario.mission.arm_at_s
        self.arm_refusals: list[str] = []
        self._process_tuning: TuningReport | None = None
        self._J = np.zeros((6, 6))
        c = self.truth.cols
        self._truth_cols = (self.truth.t, c["eta"], c["eta_dot"], c["dist_accel"], c["thrust"],
                            c["rotor"], c["drv_armed"])  # fmt: skip
        # compiled (or loaded) now, on a scratch row: the real-time demo records the truth in
        # its simulator thread
        _truth_row_nb(0, 0.0, np.zeros(12), np.zeros(6), np.zeros(8), np.zeros(8), 0.0,
                      self._J, *(np.zeros_like(a[:1]) for a in self._truth_cols))  # fmt: skip
        if scenario.held_until_armed:
            self.sim.release_s = math.inf  # held until the service accepts the arm (_arm_step)

    # ------------------------------------------------------------------ wiring

    def _now(self) -> float:
        return self.clock.now() if self.lockstep else time.monotonic() - self._t0_wall

    def _write_board(self, data: bytes) -> None:
        with contextlib.suppress(OSError):  # the service end closed: the run is over
            os.write(self.master, data)

    def hand_over(self, written: int, timeout_s: float = 0.2) -> None:
        """Lockstep: wait until the ``written`` bytes the board just wrote are readable on the
        pty's slave end (the kernel hands them over asynchronously), at most ``timeout_s``.
        Almost always (98 % of a default run's) they are there at the first look; else it
        waits in select() on the slave, woken when they come (a 50-µs sleep between looks
        took 138 µs each here, the timer's slack; a pty's hand-over ≈ 20 µs)."""
        if self._pending() >= written:
            return
        t_end = time.monotonic() + timeout_s
        slave = self.slave
        while self._pending() < written:
            left = t_end - time.monotonic()
            if left <= 0.0:
                return
            # readable at once while part of the bytes are there: a short spin on FIONREAD
            select.select((slave,), (), (), left)

    def _pending(self) -> int:
        buf = fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, "little")

    def _svc_sources(self) -> list[tuple[FloatArray, Any]]:
        """(trace column, the service's array it copies) for :meth:`_on_cycle`: the arrays
        the service and its law fill in place every cycle, bound once per law."""
        svc = self.service
        est = svc.estimator.output
        sig = svc.pipeline.law.signals
        src = {"eta_d": svc.eta_d, "eta_d_dot": svc.eta_d_dot, "eta_d_ddot": svc.eta_d_ddot,
               "eta": est.eta, "eta_dot": est.eta_dot, "valid": est.valid,
               "closed": svc.pipeline.closed, "s": sig["s"], "f_hat": sig.get("f_hat", 0.0),
               "g_hat": sig.get("g_hat", 0.0), "sigma": sig.get("sigma", 0.0),
               "tau_bar": svc.pipeline.tau_bar, "force": svc.pipeline.alloc.forces,
               "speed": svc.pipeline.speeds}  # fmt: skip
        return [(self.svc_trace.cols[k], v) for k, v in src.items()]

    def _on_cycle(self, t: float) -> None:
        svc = self.service
        law = svc.pipeline.law
        if law is not self._bound_law:
            self._bound_law = law
            self._bound = self._svc_sources()
        tr = self.svc_trace
        i = tr.n
        if i >= tr.t.size:
            tr.dropped += 1
        else:  # Trace.add, on the bound arrays
            tr.t[i] = self._sim_time_of(t)
            for col, v in self._bound:
                col[i] = v
            tr.cols["lateness"][i] = svc.last_lateness_us
            tr.cols["armed"][i] = 1.0 if svc.modes.armed else 0.0
            tr.n = i + 1
        self.adaptive.observe(law)
        if self.lockstep:
            self._record_truth()

    def _sim_time_of(self, svc_t: float) -> float:
        return svc_t if self.lockstep else svc_t - self._t0_wall

    def _record_truth(self) -> None:
        s = self.sim
        tr = self.truth
        i = tr.n
        if i >= tr.t.size:
            tr.dropped += 1
            return
        drv = s.drivers
        armed = float(drv.armed_count())
        if _truth_row_nb(i, s.t, s.x, s.disturbance_accel, drv.thrust_N, drv.speed_rps, armed,
                         self._J, *self._truth_cols) != STATUS_OK:  # fmt: skip
            jacobian_into(s.x[:6], self._J)  # raises the singularity's error
        tr.n = i + 1

    def _arm_step(self, t_sim: float) -> None:
        """Arm at the mission's time; a refused request is asked again after ARM_RETRY_S."""
        fut = self._arm_future
        if fut is not None:
            if not fut.done():
                return
            self._arm_future = None
            res = fut.result()
            if res.accepted:
                self.armed_at = self._arm_t
                if self.sc.held_until_armed:
                    self.sim.release_s = min(self.sim.release_s, t_sim)  # off the launch frame
                return
            self.arm_refusals.append(res.reason)
            self._next_arm_t = t_sim + ARM_RETRY_S
        if math.isnan(self.armed_at) and t_sim >= self._next_arm_t:
            self._arm(t_sim)

    def _arm(self, t_sim: float) -> None:
        mode = VehicleMode(self.sc.mission.mode.value)
        self._arm_future = self.service.request_arm(mode)
        self._arm_t = t_sim
        ref = make_reference(self.sc.mission, self._svc_time(t_sim))
        if ref is not None and mode is VehicleMode.TRACK:
            self.service.set_reference(ref)

    def _svc_time(self, t_sim: float) -> float:
        return t_sim if self.lockstep else t_sim + self._t0_wall

    def _report(self, t: float) -> None:
        st = self.service.status()
        fs = ", ".join(f.value for f in st.failsafes) or "none"
        print(f"  t = {t:6.1f} / {self.duration:.0f} s   {st.mode.name:<10} "
              f"z = {self.sim.depth_m:6.2f} m  yaw = {math.degrees(self.sim.x[5]):7.1f}°  "
              f"failsafes: {fs}", file=sys.stderr, flush=True)  # fmt: skip

    # ------------------------------------------------------------------ clocks

    def run(self) -> dict[str, Any]:
        wall0 = time.monotonic()
        try:
            if self.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.close()
        wall = time.monotonic() - wall0
        return self._summary(wall)

    def _run_lockstep(self) -> None:
        svc = self.service
        assert isinstance(self.clock, SimClock)
        svc.warm_up()
        sched = FixedRateScheduler(svc.rate_hz, self.clock, svc.stats)
        dt_c = svc.dt
        n_sub = max(1, round(dt_c / self.hil.physics_dt_s))
        dt_p = dt_c / n_sub
        n = round(self.duration / dt_c)
        report_every = max(1, n // 10)
        hand_over_rows = min(LOCKSTEP_HAND_OVER_ROWS, self.recorder.ring_rows // 2)
        for k in range(n):
            before = self.sim.board.bytes_sent + self.sim.board.garbage_sent
            self.sim.advance(dt_p, n_sub)
            written = self.sim.board.bytes_sent + self.sim.board.garbage_sent - before
            if written:
                self.hand_over(written)
            self.clock.t = self.sim.t
            self._arm_step(self.sim.t)
            deadline, woke = sched.wait()
            svc.cycle(0.0)
            sched.done(deadline, woke)
            if self.recorder.pending_rows >= hand_over_rows:
                self.recorder.hand_over()  # lockstep outruns the writer thread: help it
            if self.progress and k % report_every == 0:
                self._report(self.sim.t)

    def _say_tuning(self, rep: TuningReport) -> None:
        if self.progress:
            rep = merge(rep, self._process_tuning) if self._process_tuning else rep
            print(f"  real-time loop: {rep.describe()}", file=sys.stderr, flush=True)

    def _run_realtime(self) -> None:
        svc = self.service
        stop = threading.Event()
        sim_err: list[BaseException] = []

        def simulate() -> None:
            clock = MonotonicClock()
            dt = self.hil.physics_dt_s * 2  # two physics steps per wake-up
            sched = FixedRateScheduler(1.0 / dt, clock)
            rec_every = max(1, round(svc.dt / dt))
            k = 0
            try:
                t0 = time.monotonic()
                while not stop.is_set():
                    deadline, woke = sched.wait()
                    # simulated time follows the wall clock: catch up after a late wake-up
                    behind = woke - t0 - self.sim.t
                    for _ in range(min(max(1, round(behind / (dt / 2))), 50)):
                        self.sim.step(dt / 2)
                    if k % rec_every == 0:
                        self._record_truth()
                    k += 1
                    sched.done(deadline, woke)
            except BaseException as exc:
                sim_err.append(exc)
                stop.set()

        def control() -> None:
            svc.run(stop, duration_s=self.duration, on_start=self._say_tuning)

        svc.warm_up()  # the kernels compiled before the heap is frozen and locked
        # and the plant's, on a throwaway copy (the simulator thread would compile them
        # holding the GIL, under the running loop)
        Plant(self.sim.base_params, self.sim.plant.state).step(0.0, 1e-3, np.zeros(6))
        self._process_tuning = tune_process(self.system.service.lock_memory,
                                            self.system.service.cpu_latency_us)
        if self._process_tuning.refused:
            log.warning("real-time: %s; the demo runs on without", self._process_tuning.detail)
        th_sim = threading.Thread(target=simulate, name="hil-sim", daemon=True)
        th_svc = threading.Thread(target=control, name="control-loop", daemon=True)
        self._t0_wall = time.monotonic()
        th_sim.start()
        th_svc.start()
        # the threads that share the loop's GIL above the machine's other work (a helper
        # preempted while it holds the GIL holds up the loop), below the loop. The main
        # thread too: until the run ends it only polls (arming, progress lines, 20 Hz) and
        # starts no program that would inherit SCHED_FIFO; it is given back below, before
        # the summary and the plots
        helpers = tune_helpers_below(self.system.service.fifo_priority, (th_svc,))
        if helpers.refused:
            log.warning("real-time: %s; the demo runs on without", helpers.describe())
        elif self.progress and helpers.priority:
            print(f"  real-time: {helpers.describe()}", file=sys.stderr, flush=True)
        t_report = 0.0
        try:
            while th_svc.is_alive():
                t = time.monotonic() - self._t0_wall
                self._arm_step(t)
                if self.progress and t - t_report >= max(1.0, self.duration / 10):
                    t_report = t
                    self._report(t)
                time.sleep(0.05)
        except KeyboardInterrupt:
            print("interrupted: stopping", file=sys.stderr)
        finally:
            stop.set()
            th_svc.join(timeout=5.0)
            th_sim.join(timeout=5.0)
            restore_helper_threads(helpers)
            release_cpu_latency()  # the idle CPUs free again once the loop has stopped
        if sim_err:
            raise sim_err[0]

    def close(self) -> None:
        if self.bridge is not None:
            self.bridge.close()
        self.service.shutdown()
        self.can.shutdown()
        self.driver_bus.shutdown()
        self.serial.close()
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.recorder.close()
        if self.can_log is not None:
            self.can_log.close()

    # ------------------------------------------------------------------ results

    def _summary(self, wall_s: float) -> dict[str, Any]:
        from hil_sim.demo_metrics import summarise

        summary = summarise(self, wall_s)
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        return summary


def default_out_dir() -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    return Path("runs") / stamp


def run_demo(
    scenario: str,
    out_dir: Path | None = None,
    *,
    lockstep: bool = False,
    duration_s: float | None = None,
    plots: bool = True,
    progress: bool = True,
    mavlink: bool | None = None,
    controller: str | None = None,
    system: SystemConfig | None = None,
    mavlink_tlog: bool = True,
) -> dict[str, Any]:
    sc = load_scenario(scenario)
    out = out_dir or default_out_dir()
    if controller is not None:
        from controller.config import ControllerKind

        base = system or load_system_config()
        system = dataclasses.replace(base, controller=dataclasses.replace(
            base.controller, kind=ControllerKind(controller)))  # fmt: skip
    run = HilRun(sc, out, lockstep=lockstep, duration_s=duration_s, progress=progress,
                 mavlink=mavlink, system=system, mavlink_tlog=mavlink_tlog)  # fmt: skip
    summary = run.run()
    if plots:
        from hil_sim.demo_plots import write_demo_plots

        summary["plots"] = [str(p) for p in write_demo_plots(run, out)]
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


__all__ = ["DOF_NAMES", "HilRun", "run_demo", "vehicle_config_path"]
