"""The control laws' arithmetic as numba kernels, on one layout of preallocated arrays.

Every law keeps its whole state in five arrays (built by its Python class, which also
exposes named views of them):

* ``g`` (:data:`NG`, 6) float64: per-DOF gains and model numbers, rows ``G_*``;
* ``c`` (:data:`NC`,) float64: scalar settings, ``C_*`` (flags as 0.0 / 1.0);
* ``th`` (2, 6, R) float64: the fuzzy rule tables Θ̂_f (``th[0]``) and Θ̂_m (``th[1]``)
  (R = 1 for the laws without them);
* ``v`` (:data:`NV`, 6) float64: the per-DOF signals, state and scratch, rows ``V_*``
  (``v[V_J:V_J + 6]`` is a 6 × 6 scratch matrix);
* ``n`` (2,) int64: the cycles refused for a non-finite input, and those whose output was
  not finite.

:func:`law_step_nb` is one control cycle of any law (``kind`` one of the ``KIND_*``
codes): the sliding errors, the law's own part, the output clamp. It is what
``ControlLaw.step`` calls and what the pipeline's compiled step
(:mod:`controller.service.pipeline`) and the batch simulator call inside their own
kernels. The arithmetic is written in the same order as the numpy implementations it
replaced (``tests/reference``), so that both give the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.control.fuzzy import locate_scalar
from controller.kinematics import STATUS_OK, nominal_accel_nb

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

N = 6
#: |η̃|, |dη̃/dt| and |s| are clipped to this before use (m, m/s, rad, rad/s): far beyond any
#: physical error, small enough that squares and products stay finite.
ERROR_CLIP = 1.0e3

# the law codes (``kind``)
KIND_RAFSMC = 0
KIND_AFSMC2 = 1
KIND_SMC = 2
KIND_PID = 3

# rows of g: common
G_K = 0  # K, m/s² | rad/s²
G_LAM = 1  # Λ, 1/s (0 for the PID)
G_PHI = 2  # Φ, m/s | rad/s
G_INV_PHI = 3  # 1/Φ
G_LIMIT = 4  # |τ̄| clamp, N | N·m
G_MASS = 5  # nominal M_ii, kg | kg·m²
G_DLIN = 6  # nominal linear damping
G_DQUAD = 7  # nominal quadratic damping
# RAFSMC (and AFSMC2 where shared)
G_EPS_M = 8
G_EPS_F = 9
G_GAMMA_F = 10
G_GAMMA_M = 11
G_GAMMA_0 = 12
G_G_MIN = 13
G_G_MAX = 14
G_SIGMA_MIN = 15
G_SIGMA0 = 16
G_S_RANGE = 17
G_DEAD_ZONE = 18
G_LEAK_F = 19
G_LEAK_M = 20
G_THETA_M0 = 21
# AFSMC2
G_G_FIXED = 22  # ĝ = (1 + e)/M_ii
G_INV_G = 23  # 1/ĝ
G_INV_STEP = 24  # 1/(distance between rule centres) of the fuzzy partition
# SMC
G_M_HAT = 25
G_D_LIN_HAT = 26  # (1 + e_d) d_lin / m̂
G_D_QUAD_HAT = 27
# PID
G_KP = 28
G_KI = 29
G_KD = 30
G_I_LIMIT = 31
G_DOB_HZ = 32  # RAFSMC: cut-off of the disturbance estimate's feed-forward, Hz (0: off)
NG = 33

# c: scalars
C_EPS0 = 0
C_MU0 = 1
C_THETA_F_MAX = 2
C_THETA_F0 = 3
C_ADAPT_BL = 4  # adapt on s − φ sat(s/φ) (eq. 42)
C_NOMINAL = 5  # the nominal prior / feed-forward f_nom(η, η̇)
C_N_SETS = 6
C_MASS_FF = 7  # PID: + M_ii η̈_d
C_HAS_DZ = 8  # AFSMC2: some dead zone > 0
C_HAS_LEAK = 9  # AFSMC2: some leakage > 0
NC = 10

# rows of v
V_TAU = 0  # τ̄, the output, N | N·m
V_E = 1  # η̃ = η_d − η
V_EDOT = 2  # dη̃/dt
V_S = 3  # s = dη̃/dt + Λ η̃
V_ACTIVE = 4  # the active DOF as 0.0 / 1.0
V_SAT = 5  # sat(s/φ)
V_U = 6  # the bracket u of eq. 24/25
V_FHAT = 7  # f̂ (SMC: f̂_nom), m/s² | rad/s²
V_GHAT = 8  # ĝ
V_TAU_A = 9
V_TAU_0 = 10
V_TAU_R = 11
V_W = 12
V_SIGMA = 13
V_FPRIOR = 14  # f_nom(η, η̇)
V_ITERM = 15  # PID: Ki ∫η̃ dt
V_FF = 16  # PID: the feed-forward, N | N·m
V_ZERO = 17  # always zero (the wrench given to the nominal model)
V_NU = 18  # scratch
V_TMP = 19  # scratch
V_KK = 20  # AFSMC2: the left firing rule per DOF (as a float)
V_A = 21  # AFSMC2: the right rule's weight
V_DHAT = 22  # the estimator's disturbance estimate d̂ (set by the caller), m/s² | rad/s²
V_DHAT_F = 23  # d̂ low-passed: RAFSMC's feed-forward of it
V_J = 24  # 6 × 6 scratch (rows V_J … V_J + 5)
NV = V_J + 6

# counters n
N_INPUT_FAULTS = 0
N_OUTPUT_FAULTS = 1


@njit(cache=True)
def clip_nb(x: float, lim: float) -> float:
    return -lim if x < -lim else (lim if x > lim else x)


@njit(cache=True)
def sliding_errors_nb(
    eta: FloatArray,
    eta_dot: FloatArray,
    eta_d: FloatArray,
    eta_d_dot: FloatArray,
    eta_d_ddot: FloatArray,
    lam: FloatArray,
    e: FloatArray,
    edot: FloatArray,
    s: FloatArray,
) -> bool:
    """η̃ = η_d − η (angles the short way), dη̃/dt, s = dη̃/dt + Λη̃ (eq. 11, 13), clipped."""
    for i in range(N):
        if not (
            math.isfinite(eta[i])
            and math.isfinite(eta_dot[i])
            and math.isfinite(eta_d[i])
            and math.isfinite(eta_d_dot[i])
            and math.isfinite(eta_d_ddot[i])
        ):
            return False
    for i in range(N):
        d = eta_d[i] - eta[i]
        if i >= 3 and abs(d) < 1.0e6:
            d = (d + math.pi) % (2.0 * math.pi) - math.pi
        e[i] = clip_nb(d, ERROR_CLIP)
        edot[i] = clip_nb(eta_d_dot[i] - eta_dot[i], ERROR_CLIP)
        s[i] = clip_nb(edot[i] + lam[i] * e[i], ERROR_CLIP)
    return True


@njit(cache=True)
def _nominal_prior_nb(eta: FloatArray, eta_dot: FloatArray, g: FloatArray, v: FloatArray,
                      out: FloatArray) -> bool:  # fmt: skip
    """``out`` = f_nom(η, η̇) of the nominal model (no wrench); False (``out`` untouched)
    where the Euler kinematics are singular."""
    return nominal_accel_nb(eta, eta_dot, v[V_ZERO], g[G_MASS], g[G_DLIN], g[G_DQUAD],
                            v[V_J:V_J + 6], v[V_NU], out) == STATUS_OK  # fmt: skip


@njit(cache=True)
def _sat_and_u_nb(eta_d_ddot: FloatArray, g: FloatArray, v: FloatArray) -> None:
    """sat = clip(s/φ), u = Λ dη̃/dt + η̈_d − f̂ + K sat (the sliding-mode laws' bracket)."""
    for i in range(N):
        x = v[V_S, i] * g[G_INV_PHI, i]
        v[V_SAT, i] = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
        u = g[G_LAM, i] * v[V_EDOT, i]
        u += eta_d_ddot[i]
        u -= v[V_FHAT, i]
        u += g[G_K, i] * v[V_SAT, i]
        v[V_U, i] = u


@njit(cache=True)
def rafsmc_nb(dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray,
              g: FloatArray, c: FloatArray, th: FloatArray, v: FloatArray) -> None:  # fmt: skip
    """RAFSMC, eq. 24-31 per DOF (``controller.control.rafsmc``): f̂, ĝ fuzzy in s, the
    regularised inverse, τ_r, and the adaptation with its projections."""
    fp = v[V_FPRIOR]
    if c[C_NOMINAL] != 0.0 and not _nominal_prior_nb(eta, eta_dot, g, v, fp):
        fp[:] = 0.0
    eps0 = c[C_EPS0]
    mu0 = c[C_MU0]
    theta_f_max = c[C_THETA_F_MAX]
    theta_f0 = c[C_THETA_F0]
    dead_zone = c[C_ADAPT_BL] != 0.0
    n_sets = int(c[C_N_SETS])
    theta_f = th[0]
    theta_m = th[1]
    dh = v[V_DHAT]
    dhf = v[V_DHAT_F]
    for i in range(N):  # the disturbance feed-forward: d̂ low-passed, |d̂| ≤ Θ_f,max
        hz = g[G_DOB_HZ, i]
        if hz <= 0.0 or v[V_ACTIVE, i] <= 0.0:
            dhf[i] = 0.0  # off, or out of closed loop: restarts from 0
        elif dt > 0.0 and math.isfinite(dh[i]):  # (a non-finite d̂: held)
            x = clip_nb(dh[i], theta_f_max)
            dhf[i] += (1.0 - math.exp(-2.0 * math.pi * hz * dt)) * (x - dhf[i])
    for i in range(N):
        k_sw = g[G_K, i]
        lam = g[G_LAM, i]
        phi = g[G_PHI, i]
        si = v[V_S, i]
        kk, a = locate_scalar(si, g[G_S_RANGE, i], n_sets)
        f_hat = fp[i] + dhf[i] + theta_f[i, kk] * (1.0 - a) + theta_f[i, kk + 1] * a
        g_hat = theta_m[i, kk] * (1.0 - a) + theta_m[i, kk + 1] * a
        sat = si / phi
        sat = -1.0 if sat < -1.0 else (1.0 if sat > 1.0 else sat)
        u = -f_hat + eta_d_ddot[i] + lam * v[V_EDOT, i] + k_sw * sat
        if not math.isfinite(u):
            u = 0.0
        den = eps0 + g_hat * g_hat
        tau_A = g_hat * u / den  # regularised inverse (eq. 25)
        tau_0 = eps0 * u / den  # eq. 28
        W = g[G_EPS_F, i] + g[G_EPS_M, i] * abs(tau_A) + abs(tau_0)
        sigma = v[V_SIGMA, i]
        q = mu0 * si * si + sigma
        tau_r = si * abs(si) * W / q  # eq. 27
        act = v[V_ACTIVE, i]
        v[V_TAU, i] = (tau_A + tau_r) * act
        v[V_SAT, i] = sat
        v[V_U, i] = u
        v[V_FHAT, i] = f_hat
        v[V_GHAT, i] = g_hat
        v[V_TAU_A, i] = tau_A
        v[V_TAU_0, i] = tau_0
        v[V_TAU_R, i] = tau_r
        v[V_W, i] = W
        if dt > 0.0 and act > 0.0:
            if dead_zone:  # eq. 42: the boundary layer as the dead zone
                sa = si - phi * sat
            else:  # a dead zone of its own half-width δ (0: none)
                dz = g[G_DEAD_ZONE, i]
                sa = si
                if dz > 0.0:
                    sa = si - dz if si > dz else (si + dz if si < -dz else 0.0)
            # eq. 29, with σ-modification towards Θ_f0 weighted by Ω
            d = -g[G_GAMMA_F, i] * sa * dt
            lf = g[G_LEAK_F, i] * dt
            x = theta_f[i, kk]
            theta_f[i, kk] = clip_nb(x + (d - lf * (x - theta_f0)) * (1.0 - a), theta_f_max)
            x = theta_f[i, kk + 1]
            theta_f[i, kk + 1] = clip_nb(x + (d - lf * (x - theta_f0)) * a, theta_f_max)
            # eq. 30, with σ-modification towards ĝ(0), projected on [g_min, g_max]
            d = -g[G_GAMMA_M, i] * sa * tau_A * dt
            lm = g[G_LEAK_M, i] * dt
            g0 = g[G_THETA_M0, i]
            lo = g[G_G_MIN, i]
            hi = g[G_G_MAX, i]
            x = theta_m[i, kk]
            x = x + (d - lm * (x - g0)) * (1.0 - a)
            theta_m[i, kk] = lo if x < lo else (hi if x > hi else x)
            x = theta_m[i, kk + 1]
            x = x + (d - lm * (x - g0)) * a
            theta_m[i, kk + 1] = lo if x < lo else (hi if x > hi else x)
            # eq. 31, projected on [σ_min, σ(0)]
            x = sigma - g[G_GAMMA_0, i] * abs(sa) * W / q * dt
            lo = g[G_SIGMA_MIN, i]
            hi = g[G_SIGMA0, i]
            v[V_SIGMA, i] = lo if x < lo else (hi if x > hi else x)


@njit(cache=True)
def afsmc2_nb(dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray,
              g: FloatArray, c: FloatArray, th: FloatArray, v: FloatArray) -> None:  # fmt: skip
    """AFSMC2, the paper's case 2 (``controller.control.afsmc2``): τ̄ = u/ĝ with ĝ fixed,
    f̂ fuzzy in s and adapted (eq. 29), optional dead zone, leakage, nominal prior."""
    theta = th[0]
    n_sets = int(c[C_N_SETS])
    top = n_sets - 1.0
    fh = v[V_FHAT]
    kks = v[V_KK]
    ws = v[V_A]
    for i in range(N):
        x = v[V_S, i] + g[G_S_RANGE, i]
        x = x * g[G_INV_STEP, i]
        x = 0.0 if x < 0.0 else (top if x > top else x)
        kf = math.floor(x)
        if kf > n_sets - 2.0:
            kf = n_sets - 2.0
        a = x - kf
        kk = int(kf)
        kks[i] = kf
        ws[i] = a
        fh[i] = theta[i, kk] * (1.0 - a) + theta[i, kk + 1] * a
    if c[C_NOMINAL] != 0.0:
        fp = v[V_FPRIOR]
        if not _nominal_prior_nb(eta, eta_dot, g, v, fp):
            fp[:] = 0.0
        for i in range(N):
            fh[i] += fp[i]
    _sat_and_u_nb(eta_d_ddot, g, v)
    for i in range(N):
        v[V_TAU, i] = v[V_U, i] * g[G_INV_G, i]
    if dt > 0.0:
        adapt_bl = c[C_ADAPT_BL] != 0.0
        has_dz = c[C_HAS_DZ] != 0.0
        has_leak = c[C_HAS_LEAK] != 0.0
        theta_f0 = c[C_THETA_F0]
        lim = c[C_THETA_F_MAX]
        for i in range(N):
            sa = v[V_S, i] - g[G_PHI, i] * v[V_SAT, i] if adapt_bl else v[V_S, i]
            sa *= v[V_ACTIVE, i]
            if has_dz:  # s_Δ = s − δ sat(s/δ)
                dz = g[G_DEAD_ZONE, i]
                sa -= -dz if sa < -dz else (dz if sa > dz else sa)
            sa *= g[G_GAMMA_F, i]
            sa *= -dt
            kk = int(kks[i])
            a = ws[i]
            theta[i, kk] += sa * (1.0 - a)
            theta[i, kk + 1] += sa * a
            if has_leak:  # Ω-weighted leakage towards Θ_f0
                leak = g[G_LEAK_F, i]
                x = theta[i, kk]
                theta[i, kk] = x - leak * dt * (1.0 - a) * (x - theta_f0)
                x = theta[i, kk + 1]
                theta[i, kk + 1] = x - leak * dt * a * (x - theta_f0)
            for r in range(theta.shape[1]):
                x = theta[i, r]
                theta[i, r] = -lim if x < -lim else (lim if x > lim else x)


@njit(cache=True)
def smc_nb(dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray,
           g: FloatArray, c: FloatArray, th: FloatArray, v: FloatArray) -> None:  # fmt: skip
    """SMC, eq. 15 with sat(s/φ) on the nominal uncertain decoupled model
    (``controller.control.smc``)."""
    fh = v[V_FHAT]
    for i in range(N):
        x = eta_dot[i]
        x = -ERROR_CLIP if x < -ERROR_CLIP else (ERROR_CLIP if x > ERROR_CLIP else x)
        f = abs(x)
        f *= g[G_D_QUAD_HAT, i]
        f += g[G_D_LIN_HAT, i]
        f *= x
        fh[i] = -f
    _sat_and_u_nb(eta_d_ddot, g, v)
    for i in range(N):
        v[V_TAU, i] = v[V_U, i] * g[G_M_HAT, i]


@njit(cache=True)
def pid_nb(dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray,
           g: FloatArray, c: FloatArray, th: FloatArray, v: FloatArray) -> None:  # fmt: skip
    """PID with conditional-integration anti-windup and the nominal feed-forward
    (``controller.control.pid``)."""
    ff = v[V_FF]
    ff[:] = 0.0
    if c[C_MASS_FF] != 0.0:
        for i in range(N):
            ff[i] += eta_d_ddot[i]
    if c[C_NOMINAL] != 0.0:
        fp = v[V_FPRIOR]
        if _nominal_prior_nb(eta, eta_dot, g, v, fp):
            for i in range(N):
                ff[i] -= fp[i]
    it = v[V_ITERM]
    e = v[V_E]
    for i in range(N):
        ff[i] *= g[G_MASS, i]
        pd = g[G_KP, i] * e[i]
        pd += g[G_KD, i] * v[V_EDOT, i]
        pd += ff[i]
        v[V_U, i] = pd  # the PD and feed-forward part
    if dt > 0.0:
        # conditional integration: not while saturated in the direction e pushes
        for i in range(N):
            u = v[V_U, i] + it[i]
            pushing = (u > 0.0 and e[i] > 0.0) or (u < 0.0 and e[i] < 0.0)
            if v[V_ACTIVE, i] > 0.0 and not (abs(u) >= g[G_LIMIT, i] and pushing):
                it[i] += g[G_KI, i] * e[i] * dt
        for i in range(N):
            x = it[i]
            lim = g[G_I_LIMIT, i]
            it[i] = -lim if x < -lim else (lim if x > lim else x)
    for i in range(N):
        v[V_TAU, i] = v[V_U, i] + it[i]


@njit(cache=True)
def law_step_nb(
    kind: int,
    dt: float,
    eta: FloatArray,
    eta_dot: FloatArray,
    eta_d: FloatArray,
    eta_d_dot: FloatArray,
    eta_d_ddot: FloatArray,
    active: BoolArray,
    g: FloatArray,
    c: FloatArray,
    th: FloatArray,
    v: FloatArray,
    n: IntArray,
) -> bool:
    """One control cycle of law ``kind``: τ̄ into ``v[V_TAU]`` (earth frame, N | N·m).

    ``dt`` (s, ≥ 0; 0: no adaptation). A non-finite input: τ̄ = 0, the input fault
    counted, the adaptive state untouched, False. Inactive DOF get zero output and no
    adaptation; the output is clamped to ``g[G_LIMIT]``, and a non-finite output (which
    finite inputs cannot give) is zeroed and counted.
    """
    tau = v[V_TAU]
    if not sliding_errors_nb(eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, g[G_LAM], v[V_E],
                             v[V_EDOT], v[V_S]):  # fmt: skip
        n[N_INPUT_FAULTS] += 1
        tau[:] = 0.0
        return False
    for i in range(N):
        v[V_ACTIVE, i] = 1.0 if active[i] else 0.0
    if kind == KIND_RAFSMC:
        rafsmc_nb(dt, eta, eta_dot, eta_d_ddot, g, c, th, v)
    elif kind == KIND_AFSMC2:
        afsmc2_nb(dt, eta, eta_dot, eta_d_ddot, g, c, th, v)
    elif kind == KIND_SMC:
        smc_nb(dt, eta, eta_dot, eta_d_ddot, g, c, th, v)
    else:
        pid_nb(dt, eta, eta_dot, eta_d_ddot, g, c, th, v)
    finite = True
    for i in range(N):
        x = tau[i] * v[V_ACTIVE, i]
        lim = g[G_LIMIT, i]
        x = -lim if x < -lim else (lim if x > lim else x)
        tau[i] = x
        if not math.isfinite(x):
            finite = False
    if not finite:  # cannot happen on finite inputs; never pass one on
        n[N_OUTPUT_FAULTS] += 1
        tau[:] = 0.0
    return True
