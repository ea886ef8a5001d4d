"""The batch simulator's physics steps as one compiled call: rotors → B·thrust → RK4, over
as many 1-ms steps as pass before the board samples again, and the sea's random wrench for
a whole episode at once.

The arithmetic is the HIL simulator's (``HilSimulator.step``): ``_rotors_nb``, the plant's
``_rk4_nb`` on its packed parameters, the disturbance generator's Gauss–Markov recursion
on the same random stream (one ``standard_normal`` call for the episode gives the numbers
that one call per step gives), so an episode's truth is the one a Python loop over the same
calls gives, step for step (tests/campaign/test_batch.py).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from hil_sim.disturbances import DisturbanceGenerator
from hil_sim.driver_emulation import _rotors_nb
from hil_sim.plant import INPUT_SIZE, _rk4_nb

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["physics_nb", "random_wrench_series"]


def random_wrench_series(dist: DisturbanceGenerator, n: int, dt: float) -> FloatArray:
    """The ``P`` (n, 6) (N, N·m) that ``n`` calls ``dist.sample(t, dt)`` would return,
    advancing ``dist`` as they would. A tether (which no HIL run sets) is refused."""
    if dist.settings.tether is not None:
        raise ValueError("random_wrench_series: a tether is not compiled")
    return dist.random_wrench_series(n, dt)


@njit(cache=True)
def physics_nb(
    k0: int,
    m: int,
    dt: float,
    t_grid: FloatArray,
    release_t: float,
    x: FloatArray,
    x0: FloatArray,
    speed: FloatArray,
    setpoint: FloatArray,
    alpha: FloatArray,
    ct_fwd: FloatArray,
    ct_rev: FloatArray,
    f_min: FloatArray,
    f_max: FloatArray,
    thrust: FloatArray,
    dead: BoolArray,
    B: FloatArray,
    P: FloatArray,
    current: FloatArray,
    buoyancy_N: FloatArray,
    prm: FloatArray,
    u: FloatArray,
    work: FloatArray,
    x_next: FloatArray,
    nu_dot: FloatArray,
) -> int:
    """Steps ``k0 … k0 + m − 1`` (step k from ``t_grid[k]`` to ``t_grid[k + 1]``, s): the
    rotors towards ``setpoint`` (rev/s), the wrench B·thrust (a dead thruster none), the sea
    ``P[k]`` and ``current[k]`` (NED, m/s) plus a net buoyancy change ``buoyancy_N[k]`` (N,
    + floats), RK4; ``dead[k]`` the thrusters that give no thrust.
    Held at ``x0`` before ``release_t``. Returns 0, or the plant's STATUS_* code on failure
    (``x`` then the last good state)."""
    nt = speed.shape[0]
    for k in range(k0, k0 + m):
        t = t_grid[k]
        _rotors_nb(speed, setpoint, alpha, ct_fwd, ct_rev, f_min, f_max, thrust)
        for j in range(nt):
            if dead[k, j]:
                thrust[j] = 0.0  # the propeller turns, gives nothing
        for r in range(6):
            acc = 0.0
            for j in range(nt):
                acc += B[r, j] * thrust[j]
            u[r] = acc
        for i in range(6):
            u[6 + i] = P[k, i]
        b = buoyancy_N[k]
        if b != 0.0:
            # P[:3] −= Rᵀ [0, 0, −ΔB]: the last row of R(φ, θ, ψ) times ΔB
            phi, theta = x[3], x[4]
            u[6] -= math.sin(theta) * b
            u[7] += math.cos(theta) * math.sin(phi) * b
            u[8] += math.cos(theta) * math.cos(phi) * b
        for i in range(3):
            u[12 + i] = current[k, i]
        if t < release_t:
            for i in range(12):
                x_next[i] = x0[i]
        else:
            status = _rk4_nb(x, u, dt, prm, work, x_next)
            if status != 0:
                return status
        for i in range(6):
            nu_dot[i] = (x_next[6 + i] - x[6 + i]) / dt
        for i in range(12):
            x[i] = x_next[i]
    return 0


assert INPUT_SIZE == 15  # u = [τ (6), P (6), v_c (3)]
