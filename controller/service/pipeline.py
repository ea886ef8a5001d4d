"""One control cycle's computation, pure: estimate + reference + mode → propeller speeds.

    τ̄ = law(η, η̇, η_d, η̇_d, η̈_d, d̂) on the closed-loop DOF  (earth frame)
    τ̄ ← low-pass(τ̄)  (the configured command filter, per DOF)
    τ  = Jᵀ(η) τ̄ + pilot wrench on the pilot's DOF           (body frame)
    f  = allocate(τ)  within each thruster's limits          (N)
    n  = sign(f) sqrt(|f| / C_T)                             (rev/s)

The service calls :meth:`ControlPipeline.compute` every cycle; a test can call it
offline with the same inputs and must get the same speeds the service put on the bus.
No I/O, no clock. The whole chain is one compiled call, :func:`pipeline_nb`, on
preallocated arrays (the law's own, the allocator's and the pipeline's :attr:`work`):
no Python object is made on the way. The batch simulator (``hil_sim.batch``) calls the
same kernel from its own compiled episode loop.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.allocation import ThrustAllocator
from controller.allocation.allocator import W_SPEEDS, allocate_nb
from controller.config import SystemConfig
from controller.control.kernels import V_DHAT, V_DHAT_F, V_TAU, law_step_nb
from controller.control.laws import make_control_law
from controller.kinematics import STATUS_OK, jacobian_transpose_into_nb
from controller.supervision.modes import MODES, VehicleMode, pilot_dofs

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

HEAVE = 2


class CycleStatus(enum.Enum):
    """How the cycle ended: OK, or why the speeds were forced to zero."""

    OK = "ok"
    DISARMED = "disarmed"
    NEUTRAL = "neutral"  # a failsafe asked for the whole vehicle neutral
    NON_FINITE = "non_finite"  # NaN/inf appeared on the path
    SINGULAR = "singular"  # J(η) singular (pitch ±90°)


# pipeline_nb's return codes, in CycleStatus order
S_OK, S_DISARMED, S_NEUTRAL, S_NON_FINITE, S_SINGULAR = range(5)
_STATUSES = (CycleStatus.OK, CycleStatus.DISARMED, CycleStatus.NEUTRAL, CycleStatus.NON_FINITE,
             CycleStatus.SINGULAR)  # fmt: skip

# rows of ControlPipeline.work (each (6,))
P_TAU_BAR = 0  # τ̄ after the filter and overrides, earth frame, N | N·m
P_TAU_BODY = 1  # τ = Jᵀ τ̄ + pilot, body frame, N | N·m
P_PILOT = 2  # the pilot's wrench, N | N·m
P_WRENCH = 3  # B f, the wrench the speeds command (0 when forced to zero), N | N·m
P_FILTER_HZ = 4  # the command filter's cut-off per DOF, Hz (0: none)
P_ALPHA = 5  # its discrete gain for P_MISC[M_ALPHA_DT]
P_FILTER = 6  # its state, N | N·m
P_MAX_WRENCH = 7  # the pilot's full-stick wrench, N | N·m
P_MISC = 8  # [the dt of P_ALPHA (s), the ascend force (N), …]
P_ROWS = 9
M_ALPHA_DT = 0
M_ASCEND_N = 1


@njit(cache=True)
def _filter_nb(tau_bar: FloatArray, dt: float, closed: BoolArray, w: FloatArray) -> None:
    """τ̄ ← the low-passed τ̄ on the filtered DOF; a DOF out of closed loop restarts at 0."""
    hz = w[P_FILTER_HZ]
    alpha = w[P_ALPHA]
    f = w[P_FILTER]
    if dt != w[P_MISC, M_ALPHA_DT] and dt > 0.0:
        w[P_MISC, M_ALPHA_DT] = dt
        for i in range(6):
            alpha[i] = 1.0 - math.exp(hz[i] * (-2.0 * math.pi * dt))
    for i in range(6):
        if hz[i] > 0.0:
            if dt > 0.0:
                f[i] += alpha[i] * (tau_bar[i] - f[i]) if closed[i] else -f[i]
                tau_bar[i] = f[i]
            else:
                tau_bar[i] = f[i] if closed[i] else 0.0


@njit(cache=True)
def pipeline_nb(
    kind: int,
    dt: float,
    disarmed: bool,
    neutral_all: bool,
    ascend: bool,
    pilot_fresh: bool,
    mode_closed: BoolArray,
    pilot_mask: BoolArray,
    eta: FloatArray,
    eta_dot: FloatArray,
    valid: BoolArray,
    eta_d: FloatArray,
    eta_d_dot: FloatArray,
    eta_d_ddot: FloatArray,
    disturbance: FloatArray,
    pilot: FloatArray,
    neutral_dof: BoolArray,
    g: FloatArray,
    c: FloatArray,
    th: FloatArray,
    v: FloatArray,
    n: IntArray,
    w: FloatArray,
    JT: FloatArray,
    closed: BoolArray,
    speeds: FloatArray,
    level_pinv: FloatArray,
    B: FloatArray,
    aw: FloatArray,
    available: BoolArray,
    scales: FloatArray,
    achieved: FloatArray,
) -> int:
    """law → filter → Jᵀ → pilot → allocation → speeds, one cycle; returns an ``S_*`` code.

    ``disturbance``: the estimator's d̂ (m/s², rad/s², earth frame), handed to the law
    (RAFSMC's disturbance feed-forward; the other laws ignore it).
    ``kind``, ``g`` … ``n``: the law (:mod:`controller.control.kernels`); ``w`` the
    pipeline's :attr:`ControlPipeline.work`; ``level_pinv`` … ``achieved`` the allocator's
    (:func:`controller.allocation.allocator.allocate_nb`). ``speeds`` (rev/s) is filled.
    """
    tau_bar = w[P_TAU_BAR]
    tau_body = w[P_TAU_BODY]
    wrench = w[P_WRENCH]
    tau_bar[:] = 0.0
    tau_body[:] = 0.0
    wrench[:] = 0.0
    if disarmed or neutral_all:
        speeds[:] = 0.0
        closed[:] = False
        v[V_DHAT_F, :] = 0.0  # the feed-forward restarts with the closed loop
        return S_DISARMED if disarmed else S_NEUTRAL
    any_closed = False
    for i in range(6):
        closed[i] = mode_closed[i] and valid[i] and not neutral_dof[i]
        any_closed = any_closed or closed[i]
    if any_closed:
        dh = v[V_DHAT]
        for i in range(6):
            dh[i] = disturbance[i]
        law_step_nb(kind, dt, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, closed, g, c, th, v, n)
        tau = v[V_TAU]
        for i in range(6):
            tau_bar[i] = tau[i]
    else:
        v[V_DHAT_F, :] = 0.0
    filtered = False
    for i in range(6):
        if w[P_FILTER_HZ, i] > 0.0:
            filtered = True
    if filtered:
        _filter_nb(tau_bar, dt, closed, w)
    if ascend:
        tau_bar[HEAVE] = -w[P_MISC, M_ASCEND_N]  # NED: negative z is up
    if any_closed or ascend:
        if jacobian_transpose_into_nb(eta[3], eta[4], eta[5], JT) != STATUS_OK:
            speeds[:] = 0.0
            return S_SINGULAR
        for r in range(6):
            acc = 0.0
            for k in range(6):
                acc += JT[r, k] * tau_bar[k]
            tau_body[r] = acc
    if pilot_fresh:
        pb = w[P_PILOT]
        for i in range(6):
            x = pilot[i]
            x = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
            x *= w[P_MAX_WRENCH, i]
            pb[i] = x if pilot_mask[i] else 0.0 * x
        if ascend and pb[HEAVE] > 0.0:
            pb[HEAVE] = 0.0  # no diving while too deep
        for i in range(6):
            tau_body[i] += pb[i]
    for i in range(6):
        if not math.isfinite(tau_body[i]):
            speeds[:] = 0.0
            return S_NON_FINITE
    allocate_nb(level_pinv, B, tau_body, aw, available, scales, achieved)
    nt = speeds.shape[0]
    for j in range(nt):
        speeds[j] = aw[W_SPEEDS, j]
    for j in range(nt):
        if not math.isfinite(speeds[j]):
            speeds[:] = 0.0
            return S_NON_FINITE
    for i in range(6):
        wrench[i] = achieved[i]
    return S_OK


class ControlPipeline:
    """The law, the allocator and their buffers."""

    def __init__(self, cfg: SystemConfig) -> None:
        self.cfg = cfg
        self.law = make_control_law(cfg.controller, cfg.vehicle)
        self.alloc = ThrustAllocator.from_config(cfg.vehicle, cfg.allocation)
        #: the pipeline's vectors in one array (rows P_*), for the compiled step
        self.work = np.zeros((P_ROWS, 6))
        w = self.work
        w[P_MAX_WRENCH] = cfg.pilot.max_wrench
        w[P_FILTER_HZ] = cfg.controller.command_filter_hz
        w[P_ALPHA] = 1.0
        w[P_MISC, M_ALPHA_DT] = -1.0
        w[P_MISC, M_ASCEND_N] = cfg.failsafe.ascend_force_N
        self.max_wrench = w[P_MAX_WRENCH]
        self.ascend_force_N = cfg.failsafe.ascend_force_N
        self.tau_bar = w[P_TAU_BAR]  # N, N·m (earth frame), after overrides
        self.tau_body = w[P_TAU_BODY]  # N, N·m (body frame)
        self.pilot_body = w[P_PILOT]
        self.speeds = np.zeros(self.alloc.n)  # rev/s, the command
        #: the body wrench the speeds command (B f; zero when the speeds are forced to zero),
        #: N, N·m: the estimator's process model input
        self.wrench = w[P_WRENCH]
        self.closed = np.zeros(6, dtype=bool)  # DOF closed-loop this cycle
        self._JT = np.zeros((6, 6))
        self._filter_hz = w[P_FILTER_HZ]
        self._tau_f = w[P_FILTER]  # filter state, N | N·m
        self._mode_closed = {m: np.array(s.closed_loop, dtype=bool) for m, s in MODES.items()}
        # the last mode's masks, looked up again only when the mode changes (an enum's hash
        # is a Python call)
        self._masks_mode: VehicleMode | None = None
        self._masks = (self._mode_closed[VehicleMode.DISARMED], pilot_dofs(VehicleMode.DISARMED))
        self.warm_up()

    def warm_up(self) -> None:
        """Load (or compile) :func:`pipeline_nb` now, not in the first cycle: one disarmed
        call, which leaves every state as it was (zero speeds, nothing closed)."""
        z = np.zeros(6)
        self.compute(0.0, 0.0, VehicleMode.DISARMED, z, z, np.ones(6, dtype=bool), z, z, z, z,
                     False, np.zeros(6, dtype=bool), False, False, z)  # fmt: skip

    def reset(self) -> None:
        self.law.reset()
        self._tau_f[:] = 0.0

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
        disturbance: FloatArray,
    ) -> CycleStatus:
        """Fill :attr:`speeds` (rev/s) for this cycle and say how it ended.

        ``pilot`` holds the pilot's inputs in [-1, 1] per body DOF (surge … yaw);
        ``neutral_dof`` masks DOF a failsafe took out of closed loop; ``ascend`` (max-depth
        failsafe) overrides heave with an upward force and ignores a pilot's dive input.
        ``disturbance``: the estimator's d̂ (:attr:`EstimatorOutput.disturbance
        <controller.estimation.EstimatorOutput>`; required, so that no caller forgets it:
        RAFSMC's feed-forward reads it). One compiled call
        (:func:`pipeline_nb`).
        """
        law, a, w = self.law, self.alloc, self.work
        if dt != w[P_MISC, M_ALPHA_DT] and dt > 0.0:
            # the filter's gain on a change of dt (not per cycle), with numpy's exp as
            # before; the kernel does the same with libm's when called alone (batch runs)
            w[P_MISC, M_ALPHA_DT] = dt
            np.subtract(1.0, np.exp(w[P_FILTER_HZ] * (-2.0 * np.pi * dt)), out=w[P_ALPHA])
        if mode is not self._masks_mode:
            self._masks_mode = mode
            self._masks = (self._mode_closed[mode], pilot_dofs(mode))
        closed_mask, pilot_mask = self._masks
        code = pipeline_nb(
            law.KERNEL, dt, mode is VehicleMode.DISARMED, neutral_all, ascend, pilot_fresh,
            closed_mask, pilot_mask, eta, eta_dot, valid, eta_d, eta_d_dot,
            eta_d_ddot, disturbance, pilot, neutral_dof, law.gains, law.scalars, law.rules,
            law.vectors, law.counts, self.work, self._JT, self.closed, self.speeds,
            a._level_pinv, a.B, a.work, a.available, a.scales, a.achieved,
        )  # fmt: skip
        return _STATUSES[code]
