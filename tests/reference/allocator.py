"""Thrust allocation: body wrench τ → thruster forces → propeller speeds.

τ = B f with B (6×n) the thruster matrix (columns [d; r×d]). A feasible wrench
is reproduced exactly with the minimum-norm forces f = B⁺ τ. When the demand is
infeasible, plain per-thruster clipping would bend the wrench (a heave demand
that saturates one vertical thruster becomes a roll moment, and so on), so the
wrench is split into priority levels (by default heave + roll + pitch, then
yaw, then surge + sway; config ``allocation.priorities``). Level by level, the
largest scale α ∈ [0, 1] is found such that the forces of all levels so far fit
inside every thruster's asymmetric box [f_min, f_max]: each level's wrench is
shortened along its own direction, never turned, and a lower level only gets
the authority the higher ones leave. Since 0 lies inside every box, α = 0 is
always feasible.

Force to speed (paper eq. 7): T = C_T n|n| with C_T,fwd for n > 0 and C_T,rev
for n < 0, so n = sign(T) sqrt(|T| / C_T).

A lost thruster is removed with :meth:`ThrustAllocator.set_available`, which
recomputes B⁺ on the remaining columns (not on the hot path).
"""

from __future__ import annotations

import logging

import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.config import AllocationConfig, AllocationPriority, VehicleConfig
from controller.kinematics import thruster_matrix

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

log = logging.getLogger("rov.allocation")

#: Body-frame DOF of each priority group (surge, sway, heave, roll, pitch, yaw).
PRIORITY_DOF: dict[AllocationPriority, tuple[int, ...]] = {
    AllocationPriority.HEAVE_ATTITUDE: (2, 3, 4),
    AllocationPriority.YAW: (5,),
    AllocationPriority.TRANSLATION: (0, 1),
}


@njit(cache=True)
def _allocate_nb(
    level_pinv: FloatArray,
    tau: FloatArray,
    f_min: FloatArray,
    f_max: FloatArray,
    d: FloatArray,
    f: FloatArray,
    scales: FloatArray,
) -> None:
    """Prioritised allocation kernel: ``level_pinv`` (L, n, 6) is B⁺ restricted per level."""
    n = f.shape[0]
    for j in range(n):
        f[j] = 0.0
    for lv in range(level_pinv.shape[0]):
        P = level_pinv[lv]
        for j in range(n):
            acc = 0.0
            for c in range(6):
                acc += P[j, c] * tau[c]
            d[j] = acc
        alpha = 1.0
        for j in range(n):
            end = f[j] + d[j]
            if end > f_max[j] and d[j] > 0.0:
                alpha = min(alpha, (f_max[j] - f[j]) / d[j])
            elif end < f_min[j] and d[j] < 0.0:
                alpha = min(alpha, (f_min[j] - f[j]) / d[j])
        if alpha < 0.0:
            alpha = 0.0
        scales[lv] = alpha
        for j in range(n):
            v = f[j] + alpha * d[j]
            # rounding can leave f a hair outside the box
            f[j] = f_min[j] if v < f_min[j] else (f_max[j] if v > f_max[j] else v)


class ThrustAllocator:
    """Prioritised, direction-preserving allocation for ``n`` thrusters."""

    def __init__(
        self,
        B: FloatArray,
        f_min_N: FloatArray,
        f_max_N: FloatArray,
        ct_forward: FloatArray,
        ct_reverse: FloatArray,
        priorities: tuple[AllocationPriority, ...] = (
            AllocationPriority.HEAVE_ATTITUDE,
            AllocationPriority.YAW,
            AllocationPriority.TRANSLATION,
        ),
    ) -> None:
        self.B = np.asarray(B, dtype=float)
        if self.B.shape[0] != 6:
            raise ValueError("B must be 6×n")
        self.n = self.B.shape[1]
        self.f_min = np.asarray(f_min_N, dtype=float).copy()
        self.f_max = np.asarray(f_max_N, dtype=float).copy()
        if np.any(self.f_min >= 0.0) or np.any(self.f_max <= 0.0):
            raise ValueError("every thruster needs f_min < 0 < f_max")
        self.ct_fwd = np.asarray(ct_forward, dtype=float).copy()
        self.ct_rev = np.asarray(ct_reverse, dtype=float).copy()
        self.levels = [PRIORITY_DOF[p] for p in priorities]
        self.available = np.ones(self.n, dtype=bool)
        self.forces = np.zeros(self.n)  # N, last allocation
        self.speeds = np.zeros(self.n)  # rev/s, last conversion
        self.scales = np.ones(len(self.levels))  # α per level, last allocation
        self.achieved = np.zeros(6)  # B f, body wrench actually commanded
        self._dir = np.zeros(self.n)
        self._level_tau = np.zeros(6)
        self._masks = [np.isin(np.arange(6), lv) for lv in self.levels]
        self._pinv = np.zeros((self.n, 6))
        self._level_pinv = np.zeros((len(self.levels), self.n, 6))
        self.rank = 0
        self.set_available(self.available)

    @classmethod
    def from_config(cls, vehicle: VehicleConfig, alloc: AllocationConfig) -> ThrustAllocator:
        th = vehicle.thrusters
        B = thruster_matrix(
            np.array([t.position_m for t in th]), np.array([t.direction for t in th])
        )
        return cls(
            B,
            np.array([t.force_min_N for t in th]),
            np.array([t.force_max_N for t in th]),
            np.array([t.ct_forward_N_per_rps2 for t in th]),
            np.array([t.ct_reverse_N_per_rps2 for t in th]),
            alloc.priorities,
        )

    def set_available(self, available: BoolArray) -> None:
        """Use only the thrusters marked True; recomputes B⁺ (call off the hot path)."""
        self.available = np.asarray(available, dtype=bool).copy()
        Bm = self.B * self.available[None, :]
        self._pinv = np.linalg.pinv(Bm, rcond=1e-9)
        self._pinv[~self.available, :] = 0.0  # exactly zero, not 1e-17
        self.rank = int(np.linalg.matrix_rank(Bm, tol=1e-9))
        stack = np.zeros((len(self.levels), self.n, 6))
        for i, mask in enumerate(self._masks):
            stack[i] = self._pinv * mask[None, :]  # B⁺ S_i, S_i selects the level's DOF
        self._level_pinv = stack
        if self.rank < 6:
            log.warning(
                "thrust allocation: %d of %d thrusters available, rank %d < 6: "
                "some DOF cannot be actuated",
                int(self.available.sum()),
                self.n,
                self.rank,
            )

    def allocate(self, tau_body: FloatArray) -> FloatArray:
        """Thruster forces (N) for the body wrench τ (6,) (N, N·m); returns :attr:`forces`.

        A non-finite τ gives zero forces.
        """
        f = self.forces
        if not np.isfinite(tau_body).all():
            f[:] = 0.0
            self.scales[:] = 0.0
            self.achieved[:] = 0.0
            return f
        _allocate_nb(self._level_pinv, tau_body, self.f_min, self.f_max, self._dir, f, self.scales)
        np.dot(self.B, f, out=self.achieved)
        return f

    def forces_to_speeds(self, forces: FloatArray | None = None) -> FloatArray:
        """Propeller speeds (rev/s) from T = C_T n|n|; returns :attr:`speeds`."""
        f = self.forces if forces is None else forces
        n = self.speeds
        ct = np.where(f >= 0.0, self.ct_fwd, self.ct_rev)
        np.divide(np.abs(f), ct, out=n)
        np.sqrt(n, out=n)
        n *= np.sign(f)
        n *= self.available
        return n

    @staticmethod
    def speeds_to_forces(
        speeds: FloatArray, ct_forward: FloatArray, ct_reverse: FloatArray
    ) -> FloatArray:
        """T = C_T n|n| (N) for propeller speeds n (rev/s)."""
        ct = np.where(speeds >= 0.0, ct_forward, ct_reverse)
        return ct * speeds * np.abs(speeds)
