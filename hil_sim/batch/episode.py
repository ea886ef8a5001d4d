"""One campaign episode without the serial line and the CAN bus: the batch simulator.

What runs is what the lockstep HIL runs, in the same order, minus the wire:

* the vehicle: the plant's RK4 kernel with the episode's true parameters
  (``[plant_error]``), the same disturbance generator (random wrench, current; the HIL
  passes no tether either) and the same rotor kernel (``_rotors_nb``: first-order lag,
  T = C_T n|n| clipped), at ``hil.toml``'s physics step (1 ms), compiled in one call per
  stretch between two board samples (:mod:`hil_sim.batch.physics`);
* the sensors: the same :class:`~hil_sim.board_emulation.BoardEmulation` (rates, noise,
  bias, latency, the board clock), whose frames are handed over as decoded
  ``BoardFrame`` tuples instead of COBS bytes on a pseudo-terminal;
* the service's side: the same :class:`~controller.estimation.board_input.BoardInput`
  (board clock mapping) and :class:`~controller.estimation.StateEstimator`, the mission's
  reference, and :class:`~controller.service.pipeline.ControlPipeline` (one compiled call:
  law → filter → Jᵀ → allocation → speeds) at the service's rate (200 Hz); the speeds
  reach the rotors at the next physics step, as the CAN frames do in lockstep.

Left out, with the wire: the protocol encoders and decoders, the drivers' arming sequence
and status frames (the drivers run from the arming on), the service's failsafes and mode
manager (an episode arms once into its mission's mode), and the faults that act on the
wire. A scenario with a fault the batch runner cannot model is refused with its name
(run it with ``--runner hil``). docs/campaigns.md says the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.config import ControllerKind, SystemConfig
from controller.estimation import NominalModel, StateEstimator, SurfaceCaptureError
from controller.estimation.board_input import BoardInput
from controller.guidance.mission import make_reference
from controller.guidance.references import Hold, Reference, SetpointFollower
from controller.kinematics import rzyx, thruster_matrix
from controller.service.pipeline import ControlPipeline
from controller.supervision.modes import MODES, ModeReference, VehicleMode, pilot_dofs
from firmware_iface.board_protocol import BoardFrame, BoardMessage
from hil_sim.batch.board_nb import I_ERR, CompiledBoard, clock_state
from hil_sim.batch.episode_nb import (
    SC_ARMED,
    SC_DECL,
    SC_DT_C,
    SC_DT_P,
    SC_LAST_CYCLE,
    SC_N_SUB,
    SC_RELEASE,
    SC_SIZE,
    ST_BOARD,
    ST_OK,
    cycles_nb,
)
from hil_sim.batch.physics import physics_nb, random_wrench_series
from hil_sim.board_emulation import BoardEmulation
from hil_sim.campaign.metrics import episode_metrics, hold_metrics
from hil_sim.demo_metrics import hold_mask_of
from hil_sim.disturbances import DisturbanceGenerator, DisturbanceSettings
from hil_sim.driver_emulation import _rotors_nb
from hil_sim.plant import Plant
from hil_sim.scenario import FaultKind, HilConfig, ScenarioConfig
from hil_sim.simulator import simulated_vehicle

FloatArray = npt.NDArray[np.float64]

__all__ = ["BATCH_FAULTS", "BatchEpisode", "BatchUnsupportedError", "EpisodeResult"]

#: The scenario faults the batch simulator models (the others act on the serial line, the
#: CAN bus or the drivers' protocol, which it leaves out).
BATCH_FAULTS = frozenset({FaultKind.THRUSTER_FAIL, FaultKind.CURRENT_STEP,
                          FaultKind.BUOYANCY_CHANGE})  # fmt: skip


class BatchUnsupportedError(ValueError):
    """The scenario needs what the batch simulator leaves out (the wire)."""


@dataclass
class EpisodeResult:
    """An episode's series at the service's cycles (armed or not)."""

    t: FloatArray  # (n,) s
    error: FloatArray  # (n, 6) truth − η_d, m | rad
    closed: npt.NDArray[np.bool_]  # (n, 6)
    armed: npt.NDArray[np.bool_]  # (n,)
    forces: FloatArray  # (n, k) the allocation's thruster forces, N
    g_hat: FloatArray  # (n, 6) (NaN: the law has none)
    sigma: FloatArray  # (n, 6)
    f_hat: FloatArray  # the last f̂ (RAFSMC, AFSMC2)
    armed_at: float  # s
    finite: bool  # the plant's state stayed finite
    moving: npt.NDArray[np.bool_]  # (n,) the reference moved in some DOF, or disarmed


class BatchEpisode:
    """One episode: ``run()`` steps it to the end and returns its series."""

    def __init__(self, system: SystemConfig, hil: HilConfig, scenario: ScenarioConfig) -> None:
        bad = sorted({f.kind.value for f in scenario.faults if f.kind not in BATCH_FAULTS})
        if bad:
            raise BatchUnsupportedError(
                f"scenario {scenario.name!r}: fault(s) {', '.join(bad)} act on the wire, which "
                "the batch simulator leaves out (use the hil runner)")  # fmt: skip
        self.system, self.hil, self.sc = system, hil, scenario
        vehicle = simulated_vehicle(system, hil, scenario)
        th = vehicle.thrusters
        self.B = thruster_matrix(np.array([t.position_m for t in th]),
                                 np.array([t.direction for t in th]))  # fmt: skip
        self.x0 = np.zeros(12)
        self.x0[:6] = scenario.initial_eta
        self.plant = Plant(vehicle.params, self.x0)
        self.dist = DisturbanceGenerator(
            DisturbanceSettings(random_wrench=scenario.random_wrench, current=scenario.current),
            scenario.seed,
        )
        self.board = BoardEmulation(hil.board, lambda b: None, scenario.seed + 1)
        self.board.direct = self._frame
        self._frames: list[tuple[int, int, BoardMessage]] = []
        self.nodes = [t.node_id for t in th]
        self.tau_s = np.array([t.time_constant_s for t in th])  # rotor time constants, s
        self.ct_fwd = np.array([t.ct_forward_N_per_rps2 for t in th])  # N/(rev/s)²
        self.ct_rev = np.array([t.ct_reverse_N_per_rps2 for t in th])
        self.f_min = np.array([t.force_min_N for t in th])  # N
        self.f_max = np.array([t.force_max_N for t in th])
        # the service's side
        cfg = system
        self.estimator = StateEstimator(cfg.estimator, NominalModel.from_vehicle(cfg.vehicle))
        self.board_input = BoardInput(self.estimator, cfg.serial.board_clock_jump_s,
                                      cfg.estimator.magnetic_declination_rad)  # fmt: skip
        self.pipeline = ControlPipeline(cfg)
        self.rate_hz = cfg.service.rate_hz

    def _frame(self, seq: int, board_us: int, msg: BoardMessage) -> None:
        self._frames.append((seq, board_us, msg))

    def _reference(self, t: float, mode: VehicleMode) -> Reference:
        """What the service follows after arming into ``mode`` at ``t`` (s)."""
        est = self.estimator.output
        kind = MODES[mode].reference
        if kind is ModeReference.HOLD:
            hold = np.zeros(6)
            hold[2], hold[5] = est.eta[2], est.eta[5]
            if MODES[mode].closed_loop[0]:
                hold[:2] = est.eta[:2]
            return Hold(hold)
        ref = make_reference(self.sc.mission, t) if mode is VehicleMode.TRACK else None
        if ref is not None:
            return ref
        start = est.eta.copy()
        start[3:5] = 0.0
        return SetpointFollower(self.system.setpoint, start, t)

    def _sea_series(self, t_grid: FloatArray, dt: float
                    ) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_]]:
        """Per physics step: the random wrench P (n, 6), the current (n, 3, NED, m/s), the
        buoyancy change (n,, N) and the dead thrusters (n, k), as the HIL's step makes them
        from the generator and the faults at each step's start time."""
        t = t_grid[:-1]
        n, nt = t.size, len(self.nodes)
        P = random_wrench_series(self.dist, n, dt)
        c = self.sc.current
        cur = np.tile(np.array(c.velocity_ned_mps, dtype=np.float64), (n, 1))
        cur[t >= c.step_time_s] += np.array(c.step_delta_ned_mps, dtype=np.float64)
        if math.isfinite(c.sine_period_s):
            cur += np.outer(np.sin(2.0 * math.pi * t / c.sine_period_s),
                            np.array(c.sine_amplitude_ned_mps))  # fmt: skip
        buoy = np.zeros(n)
        dead: npt.NDArray[np.bool_] = np.zeros((n, nt), dtype=bool)
        node_index = {node: i for i, node in enumerate(self.nodes)}
        for f in self.sc.faults:
            on = (f.start_s <= t) & (t < f.end_s)
            if f.kind is FaultKind.THRUSTER_FAIL:
                dead[on, node_index[f.node]] = True
            elif f.kind is FaultKind.CURRENT_STEP:
                cur[on] += np.array(f.current_ned_mps)
            else:
                buoy[on] += f.buoyancy_N
        return P, cur, buoy, dead

    def run(self, compiled: bool = True) -> EpisodeResult:
        """Step the episode to its end, in one compiled loop (:meth:`run_kernel`); the
        Python loops it replaced stay as its references: ``run_python(True)`` (the physics
        in :func:`physics_nb` chunks, the rest a Python loop over the same objects the
        service uses) and ``run_python(False)`` (one Python call per physics step, as
        ``HilSimulator.step`` does)."""
        return self.run_kernel() if compiled else self.run_python(False)

    def run_kernel(self) -> EpisodeResult:
        """The episode in :func:`~hil_sim.batch.episode_nb.cycles_nb` calls: one from each
        event to the next (the surface-pressure capture attempts before arming, the arming),
        the events handled here as :meth:`run_python` handles them."""
        sc, hil = self.sc, self.hil
        dt_c = 1.0 / self.rate_hz  # control period, s
        n_sub = max(1, round(dt_c / hil.physics_dt_s))
        dt_p = dt_c / n_sub  # physics step, s
        n = round(sc.duration_s / dt_c)
        nt = len(self.nodes)
        steps = np.full(n * n_sub + 1, dt_p)
        steps[0] = 0.0
        t_grid = np.add.accumulate(steps)  # as run_python's, s
        t_cycle = t_grid[n_sub::n_sub]  # the service's time at each cycle, s
        P, cur, buoy, dead_k = self._sea_series(t_grid, dt_p)
        x = self.x0.copy()
        nu_dot = np.zeros(6)
        speed = np.zeros(nt)
        setpoint = np.zeros(nt)
        thrust = np.zeros(nt)
        alpha = 1.0 - np.exp(-dt_p / self.tau_s)
        ph = (t_grid, x, self.x0, speed, setpoint, alpha, self.ct_fwd, self.ct_rev, self.f_min,
              self.f_max, thrust, dead_k, self.B, P, cur, buoy, self.plant.params.packed,
              np.zeros(15), np.zeros((6, 12)), np.zeros(12), nu_dot)  # fmt: skip
        board = CompiledBoard(hil.board, sc.seed + 1, sc.duration_s)
        frames = 64 * board.max_frames  # a cycle's frames (a 5-ms cycle has a few)
        bd = (board.bf, board.bi, board.normals, board.qf, board.qi,
              np.zeros(frames, dtype=np.int64), np.zeros(frames, dtype=np.int64),
              np.zeros(frames, dtype=np.int64), np.zeros((frames, 3)))  # fmt: skip
        cs = clock_state(jump_s=self.system.serial.board_clock_jump_s)
        est = self.estimator
        E, O = est.state, est.out_arrays
        vsc = np.zeros(SC_SIZE)
        vsc[SC_DT_C], vsc[SC_DT_P], vsc[SC_N_SUB] = dt_c, dt_p, n_sub
        vsc[SC_RELEASE] = sc.mission.arm_at_s if sc.held_until_armed else -math.inf
        vsc[SC_LAST_CYCLE] = math.nan
        vsc[SC_DECL] = self.system.estimator.magnetic_declination_rad
        pipe = self.pipeline
        law, a = pipe.law, pipe.alloc
        sig = law.signals
        has_g, has_sigma = "g_hat" in sig, "sigma" in sig
        zero6 = np.zeros(6)
        r_p, r_v, r_a = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
        ref = (r_p, r_v, r_a, np.zeros(6), np.zeros(6), np.zeros(6))
        lw = (law.gains, law.scalars, law.rules, law.vectors, law.counts)
        pp = (pipe.work, pipe._JT, pipe.closed, pipe.speeds, pipe.wrench)
        al = (a._level_pinv, a.B, a.work, a.available, a.scales, a.achieved, a.forces)
        t_s = np.zeros(n)
        err = np.zeros((n, 6))
        closed = np.zeros((n, 6), dtype=bool)
        armed_s = np.zeros(n, dtype=bool)
        forces = np.zeros((n, nt))
        g_hat = np.full((n, 6), math.nan)
        sigma = np.full((n, 6), math.nan)
        rec = (t_s, err, closed, armed_s, forces, g_hat, sigma,
               sig["g_hat"] if has_g else zero6, sig["sigma"] if has_sigma else zero6,
               np.array([has_g, has_sigma]))  # fmt: skip

        def mode_args(mode: VehicleMode) -> tuple[Any, ...]:
            return (law.KERNEL, np.array([mode is VehicleMode.DISARMED]),
                    pipe._mode_closed[mode], pilot_dofs(mode), np.zeros(6),
                    np.zeros(6, dtype=bool), zero6)  # fmt: skip

        mode = VehicleMode.DISARMED
        md = mode_args(mode)
        mission_mode = VehicleMode(sc.mission.mode.value)
        armed_at = math.nan
        capture = self.system.service.capture_surface_pressure and abs(sc.initial_eta[2]) < 0.05
        window = self.system.estimator.surface_capture_window_s  # s
        next_capture = window
        k, front_done, finite = 0, False, True
        while True:
            # the next cycle with an event: a capture attempt, the arming
            due = min(next_capture if capture else math.inf,
                      sc.mission.arm_at_s if mode is VehicleMode.DISARMED else math.inf)
            k1 = min(int(np.searchsorted(t_cycle, due)), n)  # first cycle with t ≥ due
            if k1 < k:
                k1 = k
            status, done = cycles_nb(k, k1, n, front_done, vsc, ph, bd, cs, E, O, md, ref, lw,
                                     pp, al, rec)  # fmt: skip
            if status != ST_OK:
                if status == ST_BOARD:
                    raise RuntimeError(f"episode {sc.name!r} seed {sc.seed}: the compiled "
                                       f"board failed (code {int(board.bi[I_ERR])})")
                finite = False
                k = done
                break
            k, front_done = k1, True
            if k >= n:
                break
            t = float(t_cycle[k])
            est.estimate(t)  # refills the output object (the arrays are the kernel's)
            if capture and t >= next_capture:  # as run_python: one try per window
                next_capture = t + window
                try:
                    est.capture_surface_pressure(t)
                    capture = False
                except SurfaceCaptureError:
                    pass
            if mode is VehicleMode.DISARMED and t >= sc.mission.arm_at_s:
                mode = mission_mode
                armed_at = t
                vsc[SC_RELEASE] = min(vsc[SC_RELEASE], t)
                vsc[SC_ARMED] = 1.0
                md = mode_args(mode)
                reference = self._reference(t, mode)
                reference.sample_series(t_cycle[k:], r_p[k:], r_v[k:], r_a[k:])
        f_hat = np.asarray(sig["f_hat"]).copy() if "f_hat" in sig else np.zeros(0)
        if law.kind not in (ControllerKind.RAFSMC, ControllerKind.AFSMC2):
            f_hat = np.zeros(0)
        m = k
        moving = (np.abs(r_v[:m]) > 1e-9).any(axis=1) | (np.abs(r_a[:m]) > 1e-9).any(axis=1)
        return EpisodeResult(t_s[:m], err[:m], closed[:m], armed_s[:m], forces[:m],
                             g_hat[:m], sigma[:m], f_hat, armed_at,
                             finite and bool(np.isfinite(x).all()),
                             moving | ~armed_s[:m])  # fmt: skip

    def run_python(self, compiled: bool = True) -> EpisodeResult:
        """Step the episode to its end in a Python loop over the service's objects (the
        reference of :meth:`run_kernel`). ``compiled``: the physics in :func:`physics_nb`
        chunks between the board's samples; False: one Python call per step, as
        ``HilSimulator.step`` does (the reference the compiled physics is checked against)."""
        sc, hil = self.sc, self.hil
        dt_c = 1.0 / self.rate_hz  # control period, s
        n_sub = max(1, round(dt_c / hil.physics_dt_s))
        dt_p = dt_c / n_sub  # physics step, s
        n = round(sc.duration_s / dt_c)
        nt = len(self.nodes)
        # preallocated series
        t_s = np.zeros(n)
        err = np.zeros((n, 6))
        closed = np.zeros((n, 6), dtype=bool)
        armed_s = np.zeros(n, dtype=bool)
        forces = np.zeros((n, nt))
        g_hat = np.full((n, 6), math.nan)
        sigma = np.full((n, 6), math.nan)
        moving = np.ones(n, dtype=bool)
        law = self.pipeline.law
        sig = law.signals
        has_g, has_sigma = "g_hat" in sig, "sigma" in sig
        # the vehicle's state
        plant, dist, board = self.plant, self.dist, self.board
        x = plant.state
        nu_dot = np.zeros(6)
        tau = np.zeros(6)
        speed = np.zeros(nt)
        setpoint = np.zeros(nt)
        thrust = np.zeros(nt)
        alpha = 1.0 - np.exp(-dt_p / self.tau_s)
        node_index = {node: i for i, node in enumerate(self.nodes)}
        faults = list(sc.faults)
        dead = np.zeros(nt, dtype=bool)
        current_extra = np.zeros(3)
        buoy_extra = 0.0
        # the service's state
        est, bi, pipe = self.estimator, self.board_input, self.pipeline
        eta_d, eta_d_dot, eta_d_ddot = np.zeros(6), np.zeros(6), np.zeros(6)
        pilot = np.zeros(6)
        no_neutral = np.zeros(6, dtype=bool)  # (the pipeline closes only valid DOF)
        zero6 = np.zeros(6)
        mode = VehicleMode.DISARMED
        mission_mode = VehicleMode(sc.mission.mode.value)
        reference: Reference | None = None
        armed_at = math.nan
        release = sc.mission.arm_at_s if sc.held_until_armed else -math.inf
        t = 0.0
        last_cycle = math.nan
        finite = True
        # the surface pressure: captured before arming when the vehicle starts at the surface
        # (hil_sim.demo.service_config), else the configured one
        capture = self.system.service.capture_surface_pressure and abs(sc.initial_eta[2]) < 0.05
        window = self.system.estimator.surface_capture_window_s  # s
        next_capture = window
        n_steps = n * n_sub
        steps = np.full(n_steps + 1, dt_p)
        steps[0] = 0.0
        t_grid = np.add.accumulate(steps)  # step k from t_grid[k], Σ dt as the HIL adds them, s
        if compiled:
            P, cur, buoy, dead_k = self._sea_series(t_grid, dt_p)
            x = self.x0.copy()
            x_next = np.zeros(12)
            u = np.zeros(15)
            work = np.zeros((6, 12))
            prm = plant.params.packed
        for k in range(n):
            if compiled:
                s0, s1 = k * n_sub, (k + 1) * n_sub
                while s0 < s1:
                    due = board._next_due
                    j = int(np.searchsorted(t_grid, due)) - 1  # the step that reaches it
                    m = min(max(j, s0), s1 - 1) - s0 + 1
                    status = physics_nb(s0, m, dt_p, t_grid, release, x, self.x0, speed,
                                        setpoint, alpha, self.ct_fwd, self.ct_rev, self.f_min,
                                        self.f_max, thrust, dead_k, self.B, P, cur, buoy, prm,
                                        u, work, x_next, nu_dot)  # fmt: skip
                    if status != 0:
                        finite = False
                        break
                    s0 += m
                    t = float(t_grid[s0])
                    if t >= due:
                        board.step(t, x[:6], x[6:], nu_dot)
                if not finite:
                    break
            for _ in range(n_sub if not compiled else 0):
                if faults:
                    dead[:] = False
                    current_extra[:] = 0.0
                    buoy_extra = 0.0
                    for f in faults:
                        if f.active(t):
                            if f.kind is FaultKind.THRUSTER_FAIL:
                                dead[node_index[f.node]] = True
                            elif f.kind is FaultKind.CURRENT_STEP:
                                current_extra += np.array(f.current_ned_mps)
                            else:
                                buoy_extra += f.buoyancy_N
                _rotors_nb(speed, setpoint, alpha, self.ct_fwd, self.ct_rev, self.f_min,
                           self.f_max, thrust)  # fmt: skip
                if faults:
                    thrust[dead] = 0.0  # the propeller turns, gives nothing
                np.dot(self.B, thrust, out=tau)
                eta = x[:6]
                p = dist.sample(t, dt_p, eta[3:])
                if buoy_extra:
                    R = rzyx(float(eta[3]), float(eta[4]), float(eta[5]))
                    p[:3] -= R.T @ np.array([0.0, 0.0, -buoy_extra])
                current = dist.current_ned(t) + current_extra
                nu_old = x[6:].copy()
                if t < release:
                    plant.reset(self.x0, t + dt_p)
                    x = plant.state
                else:
                    try:
                        x = plant.step(t, dt_p, tau, p, current)
                    except ValueError:
                        finite = False
                        break
                np.subtract(x[6:], nu_old, out=nu_dot)
                nu_dot /= dt_p
                t = t + dt_p
                board.step(t, x[:6], x[6:], nu_dot)
            if not finite:
                break
            # the service's cycle at t: the frames in, the estimate, the reference, the law
            for seq, us, msg in self._frames:
                bi.on_frame(t, BoardFrame(seq, us, msg))
            self._frames.clear()
            dt = min(max(t - last_cycle, 0.0), 5.0 * dt_c) if math.isfinite(last_cycle) else 0.0
            last_cycle = t
            out = est.estimate(t)
            if capture and t >= next_capture:  # as the service: one try per window
                next_capture = t + window
                try:
                    est.capture_surface_pressure(t)
                    capture = False
                except SurfaceCaptureError:
                    pass
            if mode is VehicleMode.DISARMED and t >= sc.mission.arm_at_s:
                mode = mission_mode
                armed_at = t
                release = min(release, t)
                reference = self._reference(t, mode)
            if reference is not None:
                reference.sample(t, eta_d, eta_d_dot, eta_d_ddot)
            else:
                eta_d[:] = out.eta
                eta_d_dot[:] = 0.0
                eta_d_ddot[:] = 0.0
            pipe.compute(t, dt, mode, out.eta, out.eta_dot, out.valid, eta_d, eta_d_dot,
                         eta_d_ddot, pilot, False, no_neutral, False, False,
                         out.disturbance)  # fmt: skip
            np.copyto(setpoint, pipe.speeds)
            est.on_command(t, pipe.wrench if mode is not VehicleMode.DISARMED else zero6)
            t_s[k] = t
            np.subtract(x[:6], eta_d, out=err[k])
            closed[k] = pipe.closed
            armed_s[k] = mode is not VehicleMode.DISARMED
            forces[k] = pipe.alloc.forces
            if has_g:
                g_hat[k] = sig["g_hat"]
            if has_sigma:
                sigma[k] = sig["sigma"]
            moving[k] = bool((np.abs(eta_d_dot) > 1e-9).any() or (np.abs(eta_d_ddot) > 1e-9).any()
                             or mode is VehicleMode.DISARMED)  # fmt: skip
        else:
            k = n
        f_hat = np.asarray(sig["f_hat"]).copy() if "f_hat" in sig else np.zeros(0)
        if law.kind not in (ControllerKind.RAFSMC, ControllerKind.AFSMC2):
            f_hat = np.zeros(0)
        m = k
        return EpisodeResult(t_s[:m], err[:m], closed[:m], armed_s[:m], forces[:m],
                             g_hat[:m], sigma[:m], f_hat, armed_at,
                             finite and bool(np.isfinite(x).all()), moving[:m])  # fmt: skip


def batch_row(system: SystemConfig, hil: HilConfig, sc: ScenarioConfig) -> dict[str, Any]:
    """An episode's row fields (metrics and status), as the HIL runner's."""
    ep = BatchEpisode(system, hil, sc)
    r = ep.run()
    start = r.armed_at + sc.expect.settle_s
    sel = r.armed & (r.t >= start) if math.isfinite(start) else np.zeros(r.t.size, dtype=bool)
    adaptive: dict[str, Any] = {}
    kind = ep.pipeline.law.kind
    if kind in (ControllerKind.RAFSMC, ControllerKind.AFSMC2):
        adaptive["g_hat"] = r.g_hat[r.armed]
        adaptive["f_hat"] = r.f_hat
    if kind is ControllerKind.RAFSMC:
        adaptive["sigma"] = r.sigma[r.armed]
    metrics, status = episode_metrics(r.t[sel], r.error[sel], r.closed[sel], r.forces[r.armed],
                                      ep.f_min, ep.f_max, adaptive)  # fmt: skip
    metrics.update(hold_metrics(r.t, r.forces, hold_mask_of(r.t, r.moving, sc)))
    if not r.finite:
        status = "diverged"
    return {"status": status, "message": "", **metrics}
