"""One control cycle's computation, pure: estimate + reference + mode → propeller speeds.

    τ̄ = law(η, η̇, η_d, η̇_d, η̈_d) on the closed-loop DOF     (earth frame)
    τ̄ ← low-pass(τ̄)  (the configured command filter, per DOF)
    τ  = Jᵀ(η) τ̄ + pilot wrench on the pilot's DOF           (body frame)
    f  = allocate(τ)  within each thruster's limits          (N)
    n  = sign(f) sqrt(|f| / C_T)                             (rev/s)

The service calls :meth:`ControlPipeline.compute` every cycle; a test can call it
offline with the same inputs and must get the same speeds the service put on the bus.
No I/O, no clock; buffers are preallocated and reused.
"""

from __future__ import annotations

import enum

import numpy as np
from numpy.typing import NDArray

from controller.config import SystemConfig
from controller.kinematics import EulerSingularityError, jacobian_transpose_into
from controller.supervision.modes import VehicleMode, controlled_dofs_into, pilot_dofs
from tests.reference.allocator import ThrustAllocator
from tests.reference.laws import make_control_law

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

HEAVE = 2


class CycleStatus(enum.Enum):
    """How the cycle ended: OK, or why the speeds were forced to zero."""

    OK = "ok"
    DISARMED = "disarmed"
    NEUTRAL = "neutral"  # a failsafe asked for the whole vehicle neutral
    NON_FINITE = "non_finite"  # NaN/inf appeared on the path
    SINGULAR = "singular"  # J(η) singular (pitch ±90°)


class ControlPipeline:
    """The law, the allocator and their buffers."""

    def __init__(self, cfg: SystemConfig) -> None:
        self.cfg = cfg
        self.law = make_control_law(cfg.controller, cfg.vehicle)
        self.alloc = ThrustAllocator.from_config(cfg.vehicle, cfg.allocation)
        self.max_wrench = np.array(cfg.pilot.max_wrench)
        self.ascend_force_N = cfg.failsafe.ascend_force_N
        self.tau_bar = np.zeros(6)  # N, N·m (earth frame), after overrides
        self.tau_body = np.zeros(6)  # N, N·m (body frame)
        self.pilot_body = np.zeros(6)
        self.speeds = np.zeros(self.alloc.n)  # rev/s, the command
        #: the body wrench the speeds command (B f; zero when the speeds are forced to zero),
        #: N, N·m: the estimator's process model input
        self.wrench = np.zeros(6)
        self.closed = np.zeros(6, dtype=bool)  # DOF closed-loop this cycle
        self._JT = np.zeros((6, 6))
        self._zero6 = np.zeros(6)
        # the command filter: first-order low-pass of τ̄ per DOF (``[controller]``)
        self._filter_hz = np.array(cfg.controller.command_filter_hz, dtype=float)
        self._filtered = self._filter_hz > 0.0
        self._tau_f = np.zeros(6)  # filter state, N | N·m
        self._alpha = np.ones(6)
        self._alpha_dt = -1.0

    def reset(self) -> None:
        self.law.reset()
        self._tau_f[:] = 0.0

    def _filter(self, tau_bar: FloatArray, dt: float, closed: BoolArray) -> None:
        """τ̄ ← the low-passed τ̄ on the filtered DOF; a DOF out of closed loop restarts at 0."""
        if dt != self._alpha_dt and dt > 0.0:
            self._alpha_dt = dt
            np.multiply(self._filter_hz, -2.0 * np.pi * dt, out=self._alpha)
            np.exp(self._alpha, out=self._alpha)
            np.subtract(1.0, self._alpha, out=self._alpha)
        f = self._tau_f
        if dt > 0.0:
            for i in range(6):
                if self._filtered[i]:
                    f[i] += self._alpha[i] * (tau_bar[i] - f[i]) if closed[i] else -f[i]
                    tau_bar[i] = f[i]
        else:
            for i in range(6):
                if self._filtered[i]:
                    tau_bar[i] = f[i] if closed[i] else 0.0

    def set_available(self, available: BoolArray) -> None:
        """Thrusters the allocation may use (recomputes B⁺; call on change only)."""
        self.alloc.set_available(available)

    def compute(
        self,
        t: float,
        dt: float,
        mode: VehicleMode,
        eta: FloatArray,
        eta_dot: FloatArray,
        valid: BoolArray,
        eta_d: FloatArray,
        eta_d_dot: FloatArray,
        eta_d_ddot: FloatArray,
        pilot: FloatArray,
        pilot_fresh: bool,
        neutral_dof: BoolArray,
        neutral_all: bool,
        ascend: bool,
    ) -> CycleStatus:
        """Fill :attr:`speeds` (rev/s) for this cycle and say how it ended.

        ``pilot`` holds the pilot's inputs in [-1, 1] per body DOF (surge … yaw);
        ``neutral_dof`` masks DOF a failsafe took out of closed loop; ``ascend`` (max-depth
        failsafe) overrides heave with an upward force and ignores a pilot's dive input.
        """
        speeds = self.speeds
        self.tau_bar[:] = 0.0
        self.tau_body[:] = 0.0
        self.wrench[:] = 0.0
        if mode is VehicleMode.DISARMED:
            speeds[:] = 0.0
            self.closed[:] = False
            return CycleStatus.DISARMED
        if neutral_all:
            speeds[:] = 0.0
            self.closed[:] = False
            return CycleStatus.NEUTRAL
        closed = self.closed
        controlled_dofs_into(mode, valid, closed)
        closed &= ~neutral_dof
        tau_bar = self.tau_bar
        if closed.any():
            tau_bar[:] = self.law.step(t, dt, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, closed)
        if self._filtered.any():
            self._filter(tau_bar, dt, closed)
        if ascend:
            tau_bar[HEAVE] = -self.ascend_force_N  # NED: negative z is up
        if closed.any() or ascend:
            try:
                jacobian_transpose_into(eta, self._JT)
            except (EulerSingularityError, ValueError):
                speeds[:] = 0.0
                return CycleStatus.SINGULAR
            np.dot(self._JT, tau_bar, out=self.tau_body)
        if pilot_fresh:
            pb = self.pilot_body
            np.clip(pilot, -1.0, 1.0, out=pb)
            pb *= self.max_wrench
            pb *= pilot_dofs(mode)
            if ascend and pb[HEAVE] > 0.0:
                pb[HEAVE] = 0.0  # no diving while too deep
            self.tau_body += pb
        if not np.isfinite(self.tau_body).all():
            speeds[:] = 0.0
            return CycleStatus.NON_FINITE
        self.alloc.allocate(self.tau_body)
        self.alloc.forces_to_speeds()
        speeds[:] = self.alloc.speeds
        if not np.isfinite(speeds).all():
            speeds[:] = 0.0
            return CycleStatus.NON_FINITE
        self.wrench[:] = self.alloc.achieved
        return CycleStatus.OK
