"""RAFSMC, the paper's robust adaptive fuzzy sliding-mode law (eq. 24-31, 42)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controller.config import ControllerKind, RafsmcConfig, VehicleConfig
from controller.control.fuzzy import FuzzyPartition, locate_scalar
from controller.kinematics import STATUS_OK, nominal_accel_nb
from tests.reference.base import FloatArray, N, SlidingModeLaw, clip_nb, vec


@njit(cache=True)
def _rafsmc_nb(
    dt: float,
    eta_d_ddot: FloatArray,
    f_prior: FloatArray,
    active: FloatArray,
    gains: FloatArray,
    eps0: float,
    mu0: float,
    theta_f_max: float,
    theta_f0: float,
    dead_zone: bool,
    n_sets: int,
    theta_f: FloatArray,
    theta_m: FloatArray,
    sigma: FloatArray,
    edot: FloatArray,
    s: FloatArray,
    sig: FloatArray,
    tau: FloatArray,
) -> None:
    """Eq. 24-31 per DOF. ``gains`` rows: see :data:`_RAFSMC_ROWS`; ``sig`` rows: outputs."""
    for i in range(N):
        k_sw = gains[0, i]
        lam = gains[1, i]
        phi = gains[2, i]
        si = s[i]
        kk, a = locate_scalar(si, gains[12, i], n_sets)
        f_hat = f_prior[i] + theta_f[i, kk] * (1.0 - a) + theta_f[i, kk + 1] * a
        g_hat = theta_m[i, kk] * (1.0 - a) + theta_m[i, kk + 1] * a
        sat = si / phi
        sat = -1.0 if sat < -1.0 else (1.0 if sat > 1.0 else sat)
        u = -f_hat + eta_d_ddot[i] + lam * edot[i] + k_sw * sat
        if not math.isfinite(u):
            u = 0.0
        den = eps0 + g_hat * g_hat
        tau_A = g_hat * u / den  # regularised inverse (eq. 25)
        tau_0 = eps0 * u / den  # eq. 28
        W = gains[4, i] + gains[3, i] * abs(tau_A) + abs(tau_0)
        q = mu0 * si * si + sigma[i]
        tau_r = si * abs(si) * W / q  # eq. 27
        tau[i] = (tau_A + tau_r) * active[i]
        sig[0, i] = f_hat
        sig[1, i] = g_hat
        sig[2, i] = tau_A
        sig[3, i] = tau_0
        sig[4, i] = tau_r
        sig[5, i] = W
        if dt > 0.0 and active[i] > 0.0:
            if dead_zone:  # eq. 42: the boundary layer as the dead zone
                sa = si - phi * sat
            else:  # a dead zone of its own half-width δ (0: none)
                dz = gains[13, i]
                sa = si
                if dz > 0.0:
                    sa = si - dz if si > dz else (si + dz if si < -dz else 0.0)
            # eq. 29, with σ-modification towards Θ_f0 weighted by Ω
            d = -gains[5, i] * sa * dt
            lf = gains[14, i] * dt
            v = theta_f[i, kk]
            theta_f[i, kk] = clip_nb(v + (d - lf * (v - theta_f0)) * (1.0 - a), theta_f_max)
            v = theta_f[i, kk + 1]
            theta_f[i, kk + 1] = clip_nb(v + (d - lf * (v - theta_f0)) * a, theta_f_max)
            # eq. 30, with σ-modification towards ĝ(0), projected on [g_min, g_max]
            d = -gains[6, i] * sa * tau_A * dt
            lm = gains[15, i] * dt
            g0 = gains[16, i]
            lo = gains[8, i]
            hi = gains[9, i]
            v = theta_m[i, kk]
            v = v + (d - lm * (v - g0)) * (1.0 - a)
            theta_m[i, kk] = lo if v < lo else (hi if v > hi else v)
            v = theta_m[i, kk + 1]
            v = v + (d - lm * (v - g0)) * a
            theta_m[i, kk + 1] = lo if v < lo else (hi if v > hi else v)
            # eq. 31, projected on [σ_min, σ(0)]
            v = sigma[i] - gains[7, i] * abs(sa) * W / q * dt
            lo = gains[10, i]
            hi = gains[11, i]
            sigma[i] = lo if v < lo else (hi if v > hi else v)


#: Rows of the RAFSMC gain matrix handed to the kernel.
_RAFSMC_ROWS = (
    "k", "lam", "phi", "eps_m_bar", "eps_f_bar", "gamma_f", "gamma_m", "gamma_0",
    "g_min", "g_max", "sigma_min", "sigma0", "s_range", "dead_zone", "leakage_f", "leakage_m",
    "theta_m0",
)


class Rafsmc(SlidingModeLaw):
    """Robust adaptive fuzzy sliding-mode control (paper eq. 24-31, 42).

    ``u = −f̂ + η̈_d + Λ dη̃/dt + K sat(s/φ)``, ``τ_A = ĝ u/(ε0 + ĝ²)``,
    ``τ_0 = ε0 u/(ε0 + ĝ²)``, ``W = ε̄_f + ε̄_m|τ_A| + |τ_0|``,
    ``τ_r = s|s| W/(μ0 s² + σ)``, ``τ̄ = τ_A + τ_r``; f̂ and ĝ are fuzzy in s
    (:mod:`controller.control.fuzzy`). Adaptation: dΘ̂_f = −γ_f Ω s, dΘ̂_m = −γ_m Ω s τ_A,
    dσ = −γ_0 |s| W/(μ0 s² + σ), with projection: ĝ rules in [g_min, g_max], σ in
    [σ_min, σ(0)], |Θ̂_f| ≤ Θ_f,max. With ``adapt_in_boundary_layer`` the laws use
    s_Δ = s − φ sat(s/φ) (eq. 42) in place of s; with ``dead_zone`` δ > 0 they use
    s_Δ = s − δ sat(s/δ). Not in the paper, off in its cases: ``leakage_f`` and
    ``leakage_m`` (σ-modification), ``dΘ̂_f = −γ_f Ω s_Δ − ℓ_f Ω (Θ̂_f − Θ_f0)`` and
    ``dΘ̂_m = −γ_m Ω s_Δ τ_A − ℓ_m Ω (Θ̂_m − ĝ(0))`` (docs/tuning.md). The arithmetic
    runs in one numba kernel over the six DOF.
    """

    kind = ControllerKind.RAFSMC

    def __init__(
        self, cfg: RafsmcConfig, output_limit: FloatArray, vehicle: VehicleConfig | None = None
    ) -> None:
        super().__init__(vec(cfg.k), vec(cfg.lam), vec(cfg.phi), output_limit)
        self.cfg = cfg
        if cfg.nominal_model and vehicle is None:
            raise ValueError("RAFSMC nominal_model needs the vehicle's model")
        self._nominal = cfg.nominal_model
        self._mass = vec(vehicle.mass_diag) if vehicle is not None else np.ones(N)
        self._d_lin = vec(vehicle.damping_linear) if vehicle is not None else np.zeros(N)
        self._d_quad = vec(vehicle.damping_quadratic) if vehicle is not None else np.zeros(N)
        self.f_prior = np.zeros(N)  # f_nom(η, η̇), m/s² | rad/s² (0 without the model)
        self._zero = np.zeros(N)
        self._J = np.zeros((N, N))
        self._nu = np.zeros(N)
        self.fuzzy = FuzzyPartition(cfg.fuzzy.s_range, cfg.fuzzy.n_sets)
        R = cfg.fuzzy.n_sets
        self.theta_f = np.full((N, R), cfg.theta_f0)
        self.theta_m = np.repeat(vec(cfg.theta_m0)[:, None], R, axis=1)
        self.sigma = vec(cfg.sigma0)
        self._gains = np.array(
            [getattr(cfg, n) if n != "s_range" else cfg.fuzzy.s_range for n in _RAFSMC_ROWS],
            dtype=float,
        )
        self._sig = np.zeros((6, N))
        self.f_hat, self.g_hat, self.tau_A, self.tau_0, self.tau_r, self.W = self._sig
        self._signals.update(
            f_hat=self.f_hat,
            g_hat=self.g_hat,
            sigma=self.sigma,
            tau_A=self.tau_A,
            tau_r=self.tau_r,
            tau_0=self.tau_0,
        )

    def reset(self) -> None:
        super().reset()
        self.theta_f[:] = self.cfg.theta_f0
        self.theta_m[:] = vec(self.cfg.theta_m0)[:, None]
        self.sigma[:] = self.cfg.sigma0

    def _gain_changed(self, name: str, dof: int, value: float) -> None:
        super()._gain_changed(name, dof, value)
        if name in _RAFSMC_ROWS:
            self._gains[_RAFSMC_ROWS.index(name), dof] = value

    def _control(
        self, dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        c = self.cfg
        if self._nominal and nominal_accel_nb(
            eta, eta_dot, self._zero, self._mass, self._d_lin, self._d_quad, self._J, self._nu,
            self.f_prior,
        ) != STATUS_OK:  # fmt: skip
            self.f_prior[:] = 0.0
        _rafsmc_nb(
            dt, eta_d_ddot, self.f_prior, self._activef, self._gains, c.eps0, c.mu0,
            c.theta_f_max, c.theta_f0, c.adapt_in_boundary_layer, c.fuzzy.n_sets, self.theta_f,
            self.theta_m, self.sigma, self.edot, self.s, self._sig, self.tau,
        )  # fmt: skip


