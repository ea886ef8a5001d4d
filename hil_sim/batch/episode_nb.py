"""The batch simulator's episode loop as one compiled call: physics → board → clock mapping
→ estimator → law, allocation, speeds → the next physics steps, cycle after cycle.

:func:`cycles_nb` runs the service cycles ``k0 … k1 − 1`` of an episode (each: the 1-ms
physics steps of the cycle, chunked between the board's samples by :func:`physics_nb`; the
frames due, through :func:`~hil_sim.batch.board_nb.board_step_nb`; at the service's time,
each frame mapped by :func:`~hil_sim.batch.board_nb.clock_host_time_nb` and handed to the
estimator's :func:`~controller.estimation.kernels.est_sample_nb`; the estimate; the
reference; :func:`~controller.service.pipeline.pipeline_nb`; the command to the estimator's
process model; the cycle's record), and then the *front* of cycle ``k1`` (its physics,
frames and estimate) so that the caller can act on that estimate (a surface-pressure
capture, the arming and the reference it builds from the estimate) before it calls again
with ``front_done``. These are the kernels the service and the HIL run; the order is
:meth:`hil_sim.batch.episode.BatchEpisode.run`'s (the Python loop it replaces, kept as the
reference: tests/campaign/test_batch.py runs both).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.estimation.kernels import (
    K_HEADING,
    K_POSITION,
    _wrap_to_pi,
    est_command_nb,
    est_estimate_nb,
    est_sample_nb,
)
from controller.service.pipeline import pipeline_nb
from hil_sim.batch.board_nb import K_STATUS, board_step_nb, clock_host_time_nb
from hil_sim.batch.physics import physics_nb

FloatArray = npt.NDArray[np.float64]

__all__ = ["ST_BOARD", "ST_OK", "cycles_nb"]

ST_OK = 0  # the cycles ran
ST_BOARD = -100  # the board kernel returned an error (its code is in the board's state)
# > 0: the plant's STATUS_* code (non-finite state), the state the last good one

# the per-episode scalars ``sc`` (float64)
SC_DT_C, SC_DT_P, SC_N_SUB, SC_RELEASE, SC_LAST_CYCLE, SC_DECL, SC_ARMED, SC_SIZE = range(8)


@njit(cache=True, inline="always")
def _front_nb(k: int, sc: FloatArray, ph: Any, bd: Any, cs: FloatArray, E: Any, O: Any
              ) -> int:  # fmt: skip
    """Cycle ``k``'s physics and board, then its frames into the estimator and the
    estimate at the cycle's time. Returns ST_OK, ST_BOARD or the plant's status."""
    (t_grid, x, x0, speed, setpoint, alpha, ct_fwd, ct_rev, f_min, f_max, thrust, dead, B,
     P, cur, buoy, prm, u, work, x_next, nu_dot) = ph  # fmt: skip
    bf, bi, normals, qf, qi, o_seq, o_us, o_kind, o_val = bd
    n_sub = int(sc[SC_N_SUB])
    dt_p = sc[SC_DT_P]
    s0, s1 = k * n_sub, (k + 1) * n_sub
    n_out = 0
    t = t_grid[s0]
    while s0 < s1:
        due = bf[7]  # F_NEXT_DUE
        j = np.searchsorted(t_grid, due) - 1  # the step that reaches it
        m = min(max(j, s0), s1 - 1) - s0 + 1
        status = physics_nb(s0, m, dt_p, t_grid, sc[SC_RELEASE], x, x0, speed, setpoint,
                            alpha, ct_fwd, ct_rev, f_min, f_max, thrust, dead, B, P, cur,
                            buoy, prm, u, work, x_next, nu_dot)  # fmt: skip
        if status != 0:
            return status
        s0 += m
        t = t_grid[s0]
        if t >= due:
            n_out = board_step_nb(t, x[:6], x[6:], nu_dot, bf, bi, normals, qf, qi, o_seq,
                                  o_us, o_kind, o_val, n_out)  # fmt: skip
            if n_out < 0:
                return ST_BOARD
    # the service's cycle at t: the frames in (stamped on the host clock), the estimate
    for i in range(n_out):
        kind = o_kind[i]
        h = clock_host_time_nb(cs, o_us[i], t, o_seq[i], kind != K_POSITION)
        if math.isnan(h) or kind == K_STATUS:
            continue
        a, b, c = o_val[i, 0], o_val[i, 1], o_val[i, 2]
        if kind == K_HEADING:
            a = _wrap_to_pi(a + sc[SC_DECL])
        est_sample_nb(E, kind, h, a, b, c)
    est_estimate_nb(E, O, t)
    return ST_OK


@njit(cache=True, inline="always")
def _back_nb(k: int, sc: FloatArray, ph: Any, E: Any, O: Any, md: Any, ref: Any, lw: Any,
             pp: Any, al: Any, rec: Any) -> None:  # fmt: skip
    """Cycle ``k`` after its estimate: the reference, the pipeline, the speeds to the rotors,
    the command to the estimator, the record."""
    t_grid, x, setpoint = ph[0], ph[1], ph[4]
    n_sub = int(sc[SC_N_SUB])
    t = t_grid[(k + 1) * n_sub]
    eta, eta_dot, valid = O[0], O[1], O[2]
    kind, disarmed, mode_closed, pilot_mask, pilot, no_neutral, zero6 = md
    r_p, r_v, r_a, eta_d, eta_d_dot, eta_d_ddot = ref
    g, c, th, v, n = lw
    w, JT, closed, speeds, wrench = pp
    level_pinv, Bm, aw, available, scales, achieved, forces = al
    t_s, err, closed_s, armed_s, forces_s, g_hat_s, sigma_s, g_sig, s_sig, flags = rec
    last = sc[SC_LAST_CYCLE]
    dt = min(max(t - last, 0.0), 5.0 * sc[SC_DT_C]) if math.isfinite(last) else 0.0
    sc[SC_LAST_CYCLE] = t
    armed = sc[SC_ARMED] != 0.0
    if armed:
        for i in range(6):
            eta_d[i] = r_p[k, i]
            eta_d_dot[i] = r_v[k, i]
            eta_d_ddot[i] = r_a[k, i]
    else:
        for i in range(6):
            eta_d[i] = eta[i]
            eta_d_dot[i] = 0.0
            eta_d_ddot[i] = 0.0
    pipeline_nb(kind, dt, disarmed[0], False, False, False, mode_closed, pilot_mask, eta,
                eta_dot, valid, eta_d, eta_d_dot, eta_d_ddot, O[4], pilot, no_neutral, g, c, th, v,
                n, w, JT, closed, speeds, level_pinv, Bm, aw, available, scales,
                achieved)  # fmt: skip
    for j in range(speeds.shape[0]):
        setpoint[j] = speeds[j]
    tau = wrench if armed else zero6
    est_command_nb(E, t, tau)
    t_s[k] = t
    for i in range(6):
        err[k, i] = x[i] - eta_d[i]
        closed_s[k, i] = closed[i]
    armed_s[k] = armed
    for j in range(forces.shape[0]):
        forces_s[k, j] = forces[j]
    if flags[0]:
        for i in range(6):
            g_hat_s[k, i] = g_sig[i]
    if flags[1]:
        for i in range(6):
            sigma_s[k, i] = s_sig[i]


@njit(cache=True)
def cycles_nb(k0: int, k1: int, n: int, front_done: bool, sc: FloatArray, ph: Any, bd: Any,
              cs: FloatArray, E: Any, O: Any, md: Any, ref: Any, lw: Any, pp: Any, al: Any,
              rec: Any) -> tuple[int, int]:  # fmt: skip
    """Cycles ``k0 … k1 − 1`` (the front of ``k0`` already done if ``front_done``), then the
    front of ``k1`` when ``k1 < n``. Returns (status, the cycles fully done: the record's
    length); on a failure the failing cycle is not recorded."""
    k = k0
    if front_done and k < k1:
        _back_nb(k, sc, ph, E, O, md, ref, lw, pp, al, rec)
        k += 1
    while k < k1:
        status = _front_nb(k, sc, ph, bd, cs, E, O)
        if status != ST_OK:
            return status, k
        _back_nb(k, sc, ph, E, O, md, ref, lw, pp, al, rec)
        k += 1
    if k1 < n:
        status = _front_nb(k1, sc, ph, bd, cs, E, O)
        if status != ST_OK:
            return status, k1
    return ST_OK, k1
