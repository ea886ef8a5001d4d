"""The vehicle, simulated: plant + sea + sensor board + thruster drivers + injected faults.

:class:`HilSimulator` stands where the vehicle stands. Its board emulation writes the
protocol's frames into a byte sink (the pseudo-terminal's master end); its driver
emulation listens and answers on a python-can bus. The control service cannot tell it
from the real vehicle. Time is passed in: :meth:`HilSimulator.step` advances one
physics step.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can
import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.config import SystemConfig
from controller.kinematics import (
    STATUS_OK,
    jacobian_into,
    jacobian_into_nb,
    rzyx,
    thruster_matrix,
)
from firmware_iface.pair_bus import RawFrame, RawFrameBus
from firmware_iface.thruster_protocol import DriverFault
from hil_sim.board_emulation import BoardEmulation
from hil_sim.disturbances import DisturbanceGenerator, DisturbanceSettings
from hil_sim.driver_emulation import DriverEmulation, RogueCommander, _rotors_nb
from hil_sim.plant import Plant, PlantParams, _rk4_nb
from hil_sim.plant_error import TruePlant, true_plant
from hil_sim.scenario import FaultKind, HilConfig, ScenarioConfig, plant_error_of

FloatArray = NDArray[np.float64]

#: Injected serial garbage comes in one burst per period (s).
GARBAGE_BURST_PERIOD_S = 0.1


@njit(cache=True)
def _matvec_nb(a: FloatArray, x: FloatArray, out: FloatArray) -> None:
    """out = a x, summed in index order (the one sum both of the simulator's paths use)."""
    for i in range(a.shape[0]):
        acc = 0.0
        for j in range(a.shape[1]):
            acc += a[i, j] * x[j]
        out[i] = acc


@njit(cache=True)
def _disturbance_nb(x: FloatArray, p: FloatArray, current_ned: FloatArray, J: FloatArray,
                    d_lin: FloatArray, d_quad: FloatArray, m_inv: FloatArray,
                    tmp: FloatArray, force: FloatArray, accel: FloatArray) -> int:
    """The injected disturbance at the state ``x``: ``force`` = −P plus the current's change
    of the linear and quadratic drag on the body-frame velocity (N, N·m), ``accel`` =
    J(η) M⁻¹ ``force`` (m/s², rad/s²); ``J`` and ``tmp`` (6) are scratch. Returns J's
    STATUS_* code (nothing written unless STATUS_OK)."""
    status = jacobian_into_nb(x[3], x[4], x[5], J)
    if status != STATUS_OK:
        return status
    for k in range(6):
        force[k] = -p[k]  # P is subtracted from τ: the push is −P
    if current_ned[0] != 0.0 or current_ned[1] != 0.0 or current_ned[2] != 0.0:
        for k in range(3):
            vc = J[0, k] * current_ned[0] + J[1, k] * current_ned[1] + J[2, k] * current_ned[2]
            v = x[6 + k]
            vr = v - vc  # the velocity through the water, body frame
            force[k] += ((d_lin[k] * v + d_quad[k] * v * abs(v))
                         - (d_lin[k] * vr + d_quad[k] * vr * abs(vr)))  # fmt: skip
    _matvec_nb(m_inv, force, tmp)
    _matvec_nb(J, tmp, accel)
    return status


@njit(cache=True)
def _current_nb(cur: FloatArray, t: float, step_s: float, period_s: float,
                out: FloatArray) -> None:
    """The current at ``t`` (s), NED (m/s), as DisturbanceGenerator.current_ned adds it up,
    plus the faults' extra: ``cur`` rows velocity, step (from ``step_s``), sine amplitude
    (period ``period_s``, inf: none), extra."""
    s = math.sin(2.0 * math.pi * t / period_s) if math.isfinite(period_s) else 0.0
    for i in range(3):
        v = cur[0, i]
        if t >= step_s:
            v += cur[1, i]
        if math.isfinite(period_s):
            v += cur[2, i] * s
        out[i] = v + cur[3, i]


@njit(cache=True)
def _quiet_steps_nb(
    k: int, t: float, dt: float,
    x: FloatArray, x_next: FloatArray, u: FloatArray, work: FloatArray, prm: FloatArray,
    speed: FloatArray, setpoint: FloatArray, alpha: FloatArray, ct_fwd: FloatArray,
    ct_rev: FloatArray, f_min: FloatArray, f_max: FloatArray, thrust: FloatArray,
    B: FloatArray, tau: FloatArray, p_rows: FloatArray, p_first: int, p_stride: int,
    cur: FloatArray, cur_step_s: float, cur_period_s: float,
    nu_dot: FloatArray, x_old: FloatArray, p_out: FloatArray, cur_out: FloatArray,
    speed_keep: FloatArray, release_s: float, x0: FloatArray,
) -> int:  # fmt: skip
    """``k`` physics steps of ``dt`` (s) from ``t`` as :meth:`HilSimulator.step` takes them
    when nothing but the physics runs (see :meth:`HilSimulator.advance`): the rotors' lag,
    B f, the sea's P (``p_rows``) and current (``cur`` rows: velocity, step, sine amplitude,
    the faults' extra; NED, m/s), RK4, ν̇; a step that starts before ``release_s`` (s) holds
    the vehicle at ``x0`` instead, as the launch frame does (:meth:`HilSimulator.step`).
    ``x`` holds the state after each step; the last step's start state, P and current are
    left in ``x_old``, ``p_out``, ``cur_out``.
    Returns the steps taken: fewer than ``k`` when RK4 refused one (that step undone, for
    the caller to take again and raise)."""
    for j in range(k):
        speed_keep[:] = speed
        _rotors_nb(speed, setpoint, alpha, ct_fwd, ct_rev, f_min, f_max, thrust)
        _matvec_nb(B, thrust, tau)
        row = p_first + j * p_stride
        _current_nb(cur, t, cur_step_s, cur_period_s, cur_out)
        for i in range(6):
            u[i] = tau[i]
            u[6 + i] = p_rows[row, i]
        for i in range(3):
            u[12 + i] = cur_out[i]
        if t < release_s:  # held on the launch frame: the sea cannot move it
            x_next[:] = x0
        elif _rk4_nb(x, u, dt, prm, work, x_next) != STATUS_OK:
            speed[:] = speed_keep
            return j
        for i in range(6):
            p_out[i] = p_rows[row, i]
            nu_dot[i] = (x_next[6 + i] - x[6 + i]) / dt
        x_old[:] = x
        x[:] = x_next
        t = t + dt
    return k


def simulated_vehicle(system: SystemConfig, hil: HilConfig, scenario: ScenarioConfig) -> TruePlant:
    """The simulated vehicle: the vehicle config with restoring as ``hil.toml`` says and the
    model error in force (the scenario's ``[plant_error]``, else hil.toml's); the controller
    is never told either."""
    pe, source = plant_error_of(hil, scenario)
    return true_plant(system.vehicle, hil.restoring, pe, source)


def plant_params(system: SystemConfig, hil: HilConfig, scenario: ScenarioConfig) -> PlantParams:
    """The simulated vehicle's plant parameters (:func:`simulated_vehicle`)."""
    return simulated_vehicle(system, hil, scenario).params


class FaultyBus(can.BusABC):
    """Wraps the service's CAN bus; ``send`` fails while ``failing()`` says so, and so does
    ``send_classic``: the socket pair's path without a Message is kept through the wrapper
    (:class:`~firmware_iface.pair_bus.RawFrameBus`) while no filter is set on it."""

    def __init__(self, inner: can.BusABC, failing: Callable[[], bool]) -> None:
        self._inner = inner
        self._raw_inner: RawFrameBus | None = inner if isinstance(inner, RawFrameBus) else None
        self._failing = failing
        self.injected = 0
        super().__init__(channel=getattr(inner, "channel_info", "faulty"))
        self.channel_info = f"faulty:{getattr(inner, 'channel_info', '?')}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._failing():
            self.injected += 1
            raise can.CanOperationError("injected send error (HIL fault)")
        self._inner.send(msg, timeout=timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout=timeout), False

    # the socket pair's path without a can.Message (RawFrameBus), kept through the wrapper

    @property
    def raw_frames(self) -> bool:
        inner = self._raw_inner
        return inner is not None and not self.filters and inner.raw_frames

    def send_classic(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        if self._failing():
            self.injected += 1
            raise can.CanOperationError("injected send error (HIL fault)")
        assert self._raw_inner is not None  # (raw_frames said so)
        self._raw_inner.send_classic(arbitration_id, data, timeout)

    def send_classic_pair(self, id_a: int, a: bytes, id_b: int, b: bytes,
                          timeout: float | None = None
                          ) -> tuple[Exception | None, Exception | None]:  # fmt: skip
        if self._failing():  # each frame fails, as two send_classic calls would
            self.injected += 2
            return (can.CanOperationError("injected send error (HIL fault)"),
                    can.CanOperationError("injected send error (HIL fault)"))
        assert self._raw_inner is not None  # (raw_frames said so)
        return self._raw_inner.send_classic_pair(id_a, a, id_b, b, timeout)

    def recv_raw(self) -> RawFrame | None:
        assert self._raw_inner is not None
        return self._raw_inner.recv_raw()

    def waiting(self) -> bool:
        assert self._raw_inner is not None
        return self._raw_inner.waiting()

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


class HilSimulator:
    """Plant, disturbances, board and drivers for one scenario."""

    def __init__(
        self,
        system: SystemConfig,
        hil: HilConfig,
        scenario: ScenarioConfig,
        board_sink: Callable[[bytes], object],
        driver_bus: can.BusABC,
    ) -> None:
        self.system = system
        self.hil = hil
        self.scenario = scenario
        self.vehicle = simulated_vehicle(system, hil, scenario)
        self.base_params = self.vehicle.params
        x0 = np.zeros(12)
        x0[:6] = scenario.initial_eta
        self.plant = Plant(self.base_params, x0)
        self._x0 = x0.copy()
        #: the vehicle is held at its initial pose until this time (s): the mission's arming
        self.release_s = scenario.mission.arm_at_s if scenario.held_until_armed else -math.inf
        self.dist = DisturbanceGenerator(
            DisturbanceSettings(random_wrench=scenario.random_wrench, current=scenario.current),
            scenario.seed,
        )
        self.board = BoardEmulation(hil.board, board_sink, scenario.seed + 1)
        self.drivers = DriverEmulation(driver_bus, self.vehicle.thrusters)
        self.driver_bus = driver_bus
        self.rogue: RogueCommander | None = None  # a second topside, while FOREIGN_COMMANDER
        th = self.vehicle.thrusters
        self.B = thruster_matrix(np.array([t.position_m for t in th]),
                                 np.array([t.direction for t in th]))  # fmt: skip
        self.t = 0.0
        self.x = self.plant.state
        self.nu_dot = np.zeros(6)
        self.tau = np.zeros(6)
        # the injected disturbance at the last step (disturbance_body, disturbance_accel),
        # worked out when read: the state before the step, P and the current
        self._disturbance_body = np.zeros(6)
        self._disturbance_accel = np.zeros(6)
        self._observed: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._J = np.zeros((6, 6))
        self._d_lin = np.array(self.base_params.D_lin)
        self._d_quad = np.array(self.base_params.D_quad)
        self._m_inv = np.ascontiguousarray(self.base_params.M_inv)
        self._tmp6 = np.zeros(6)
        # compiled (or loaded) now, into scratch: the real-time demo reads it in its thread
        _disturbance_nb(np.zeros(12), np.zeros(6), np.ones(3), self._J, self._d_lin,
                        self._d_quad, self._m_inv, self._tmp6, np.zeros(6), np.zeros(6))
        self.buoyancy_extra_N = 0.0
        self.current_extra = np.zeros(3)
        self.can_send_failing = False
        self._garbage_carry = 0.0
        self._last_burst = -math.inf
        self._faults = scenario.faults
        self._faults_were_active = False
        c = self.dist.settings.current
        #: the current's rows for _quiet_steps_nb: velocity, step, sine amplitude (NED, m/s)
        #: and the faults' extra (row 3, filled per call)
        self._current_rows = np.array([c.velocity_ned_mps, c.step_delta_ned_mps,
                                       c.sine_amplitude_ned_mps, (0.0, 0.0, 0.0)],
                                      dtype=np.float64)  # fmt: skip
        self._speed_keep = np.zeros(self.drivers.n)  # _quiet_steps_nb's scratch
        self._quiet_out = (np.zeros(12), np.zeros(6), np.zeros(3))  # its last step's x, P, v_c
        # compile or load the kernel now: no step taken
        self._step_quiet(hil.physics_dt_s, 0, (np.zeros((1, 6)), 0, 0, 0))

    @property
    def eta(self) -> FloatArray:
        return self.x[:6]

    @property
    def disturbance_body(self) -> FloatArray:
        """The injected disturbance at the last step: the physical wrench of the sea (random
        wrench, tether, buoyancy change, the current's extra drag) on the body (N, N·m)."""
        self._observe_disturbance()
        return self._disturbance_body

    @property
    def disturbance_accel(self) -> FloatArray:
        """The earth-frame acceleration the injected disturbance causes at the last step,
        J(η) M⁻¹ F (m/s², rad/s²)."""
        self._observe_disturbance()
        return self._disturbance_accel

    @property
    def nu(self) -> FloatArray:
        return self.x[6:]

    def _apply_faults(self, t: float, dt: float) -> None:
        any_active = any(f.active(t) for f in self._faults) if self._faults else False
        if not any_active and not self._faults_were_active:
            return  # nothing injected now or in the last step: nothing to set or clear
        self._faults_were_active = any_active
        b, d = self.board, self.drivers.faults
        b.stopped.clear()
        frozen_now: set[str] = set()
        d.silent.clear()
        d.dead.clear()
        d.powered_off.clear()
        d.spoofed.clear()
        board_on = True
        b.clock_jump_s = 0.0
        rogue_rps: float | None = None
        hw: dict[int, DriverFault] = {}
        self.buoyancy_extra_N = 0.0
        self.current_extra[:] = 0.0
        self.can_send_failing = False
        garbage_rate = 0.0
        for f in self._faults:
            if not f.active(t):
                continue
            k = f.kind
            if k is FaultKind.SENSOR_STOP:
                b.stopped.add(f.stream)
            elif k is FaultKind.SENSOR_FREEZE:
                frozen_now.add(f.stream)
            elif k is FaultKind.SERIAL_GARBAGE:
                garbage_rate += f.bytes_per_s
            elif k is FaultKind.THRUSTER_FAIL:
                d.dead.add(f.node)
            elif k is FaultKind.DRIVER_SILENT:
                d.silent.add(f.node)
            elif k is FaultKind.DRIVER_FAULT:
                hw[f.node] = DriverFault.HARDWARE
            elif k is FaultKind.CAN_SEND_ERRORS:
                self.can_send_failing = True
            elif k is FaultKind.CURRENT_STEP:
                self.current_extra += np.array(f.current_ned_mps)
            elif k is FaultKind.BUOYANCY_CHANGE:
                self.buoyancy_extra_N += f.buoyancy_N
            elif k is FaultKind.DRIVER_REBOOT:
                d.powered_off.add(f.node)
            elif k is FaultKind.STATUS_SPOOF:
                d.spoofed.add(f.node)
            elif k is FaultKind.BOARD_RESET:
                board_on = False
            elif k is FaultKind.BOARD_TIME_JUMP:
                b.clock_jump_s += f.jump_s
            elif k is FaultKind.FOREIGN_COMMANDER:
                rogue_rps = f.speed_rps
        b.powered = board_on
        if rogue_rps is None:
            self.rogue = None
        elif self.rogue is None:
            self.rogue = RogueCommander(self.driver_bus, self.drivers, rogue_rps)
        for s in list(b.frozen):
            if s not in frozen_now:
                del b.frozen[s]
        for s in frozen_now:
            b.frozen.setdefault(s, None)
        for node, gate in self.drivers.gates.items():  # faults that ended are cleared
            if node not in hw and gate.faults & DriverFault.HARDWARE:
                gate.clear_fault(DriverFault.HARDWARE)
        d.hardware = hw
        if garbage_rate > 0.0:
            # in bursts every GARBAGE_BURST_PERIOD_S: a burst costs the frame it runs into
            self._garbage_carry += garbage_rate * dt
            if t - self._last_burst >= GARBAGE_BURST_PERIOD_S:
                self._last_burst = t
                n = int(self._garbage_carry)
                self._garbage_carry -= n
                if n:
                    b.send_garbage(n)

    def advance(self, dt: float, n_steps: int) -> None:
        """``n_steps`` physics steps of ``dt`` (s) in lockstep with the service, the same
        steps as ``n_steps`` calls of :meth:`step` (tested to the bit):

        * every frame the service sent is on the drivers' bus before the first step, and
          nothing is sent to them until the last, so only the first step reads the bus;
        * the steps where nothing but the physics runs (no fault, no rogue commander; no
          driver timer, status, board sample or frame due; the sea's P read from its drawn
          series; held on the launch frame or not) go in one compiled call
          (:func:`_quiet_steps_nb`): of the default scenario's five steps a control period,
          four, the board's samples on their grid falling in the first.
        """
        self.step(dt)
        done = 1
        while done < n_steps:
            k, ahead = self._quiet_steps(dt, n_steps - done)
            if k:
                assert ahead is not None
                done += self._step_quiet(dt, k, ahead)
            if done < n_steps:
                self.step(dt, receive=False)
                done += 1

    def _quiet_steps(self, dt: float, most: int
                     ) -> tuple[int, tuple[FloatArray, int, int, int] | None]:  # fmt: skip
        """How many of the next ``most`` steps of ``dt`` (s) are only physics
        (:meth:`advance`), and the sea's P for them (:meth:`DisturbanceGenerator.ahead`)."""
        if self.rogue is not None or self._faults_were_active or self.buoyancy_extra_N:
            return 0, None
        ahead = self.dist.ahead(dt)
        if ahead is None:
            return 0, None
        most = min(most, ahead[3])
        drivers_until = self.drivers.quiet_before(dt)
        board_until = self.board.idle_before()
        faults = self._faults
        t = self.t
        k = 0
        while k < most:
            # the step at t: drivers at t, the board at t + dt (as step() calls them)
            if (not t < drivers_until or not t + dt < board_until
                    or (faults and any(f.active(t) for f in faults))):
                break
            k += 1
            t = t + dt
        return k, ahead

    def _step_quiet(self, dt: float, k: int, ahead: tuple[FloatArray, int, int, int]) -> int:
        """``k`` quiet steps in one compiled call, the sea's P from ``ahead``; returns the
        steps taken (fewer when RK4 refused one, which :meth:`step` then takes again and
        raises)."""
        rows, first, stride, _calls = ahead
        d = self.drivers
        x, x_next, u, work, prm = self.plant.buffers()
        c = self._current_rows
        c[3] = self.current_extra
        cs = self.dist.settings.current
        x_old, p, cur = self._quiet_out  # (the last step's, as _observed holds them)
        taken = _quiet_steps_nb(k, self.t, dt, x, x_next, u, work, prm, d.speed_rps,
                                d.setpoint_rps, d.rotor_lag_gain, d.ct_fwd, d.ct_rev, d.f_min,
                                d.f_max, d.thrust_N, self.B, self.tau, rows, first, stride, c,
                                float(cs.step_time_s), float(cs.sine_period_s), self.nu_dot,
                                x_old, p, cur, self._speed_keep, self.release_s,
                                self._x0)  # fmt: skip
        if taken:
            t = self.t
            for _ in range(taken):
                t = t + dt
            self.t = t
            self.plant.stepped_to(t)
            self.x = x.copy()
            self.dist.skip(taken, stride)
            d.forget_commands()
            self._observed = (x_old, p, cur)
        return taken

    def step(self, dt: float, *, receive: bool = True) -> None:
        """One physics step of ``dt`` (s): drivers → thrust → plant → board. ``receive``:
        the drivers read the bus first (False only when nothing can have come: see
        :meth:`advance`)."""
        t = self.t
        self._apply_faults(t, dt)
        thrust = self.drivers.step(t, dt, receive=receive)
        if self.rogue is not None:
            self.rogue.step(t)
        _matvec_nb(self.B, thrust, self.tau)  # (the quiet steps' sum too)
        eta = self.x[:6]
        p = self.dist.sample(t, dt, eta[3:])
        if self.buoyancy_extra_N:
            # net buoyancy ΔB pulls up (−z in NED); the paper's P is subtracted from τ
            R = rzyx(float(eta[3]), float(eta[4]), float(eta[5]))
            p[:3] -= R.T @ np.array([0.0, 0.0, -self.buoyancy_extra_N])
        rows = self._current_rows
        rows[3] = self.current_extra
        current = np.empty(3)
        cs = self.dist.settings.current
        _current_nb(rows, t, float(cs.step_time_s), float(cs.sine_period_s), current)
        x_old = self.x  # never written in place: the plant returns a new state
        self._observed = (x_old, p, current)  # read once a cycle, of five or more steps
        if t < self.release_s:  # held on the launch frame: the sea cannot move it
            self.plant.reset(self._x0, t + dt)
            self.x = self.plant.state
        else:
            self.x = self.plant.step(t, dt, self.tau, p, current)
        np.subtract(self.x[6:], x_old[6:], out=self.nu_dot)
        self.nu_dot /= dt
        self.t = t + dt
        self.board.step(self.t, self.x[:6], self.x[6:], self.nu_dot)

    def _observe_disturbance(self) -> None:
        """Fill :attr:`disturbance_body` and :attr:`disturbance_accel` for the last step (at
        the state it started from), once."""
        if self._observed is None:
            return
        x, p, current_ned = self._observed
        self._observed = None
        if _disturbance_nb(x, p, current_ned, self._J, self._d_lin, self._d_quad,
                           self._m_inv, self._tmp6, self._disturbance_body,
                           self._disturbance_accel) != STATUS_OK:  # fmt: skip
            jacobian_into(x[:6], self._J)  # raises the singularity's error

    @property
    def depth_m(self) -> float:
        return float(self.x[2])

    def finite(self) -> bool:
        return bool(np.isfinite(self.x).all()) and math.isfinite(self.t)
