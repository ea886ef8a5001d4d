"""RAFSMC, the paper's robust adaptive fuzzy sliding-mode law (eq. 24-31, 42)."""

from __future__ import annotations

from controller.config import ControllerKind, RafsmcConfig, VehicleConfig
from controller.control import kernels as kn
from controller.control.base import FloatArray, SlidingModeLaw, vec
from controller.control.fuzzy import FuzzyPartition

#: ``[controller.rafsmc]`` keys → rows of the kernel's gain array
_ROWS = {
    "eps_m_bar": kn.G_EPS_M, "eps_f_bar": kn.G_EPS_F, "gamma_f": kn.G_GAMMA_F,
    "gamma_m": kn.G_GAMMA_M, "gamma_0": kn.G_GAMMA_0, "g_min": kn.G_G_MIN, "g_max": kn.G_G_MAX,
    "sigma_min": kn.G_SIGMA_MIN, "sigma0": kn.G_SIGMA0, "dead_zone": kn.G_DEAD_ZONE,
    "leakage_f": kn.G_LEAK_F, "leakage_m": kn.G_LEAK_M, "theta_m0": kn.G_THETA_M0,
}  # fmt: skip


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
    is the kernel :func:`controller.control.kernels.rafsmc_nb`.
    """

    kind = ControllerKind.RAFSMC
    KERNEL = kn.KIND_RAFSMC

    def __init__(
        self, cfg: RafsmcConfig, output_limit: FloatArray, vehicle: VehicleConfig | None = None
    ) -> None:
        if cfg.nominal_model and vehicle is None:
            raise ValueError("RAFSMC nominal_model needs the vehicle's model")
        super().__init__(vec(cfg.k), vec(cfg.lam), vec(cfg.phi), output_limit,
                         cfg.fuzzy.n_sets, vehicle)  # fmt: skip
        self.cfg = cfg
        g, c = self.gains, self.scalars
        for key, row in _ROWS.items():
            g[row] = getattr(cfg, key)
        g[kn.G_S_RANGE] = cfg.fuzzy.s_range
        g[kn.G_DOB_HZ] = cfg.disturbance_feedforward_hz
        c[kn.C_EPS0] = cfg.eps0
        c[kn.C_MU0] = cfg.mu0
        c[kn.C_THETA_F_MAX] = cfg.theta_f_max
        c[kn.C_THETA_F0] = cfg.theta_f0
        c[kn.C_ADAPT_BL] = float(cfg.adapt_in_boundary_layer)
        c[kn.C_NOMINAL] = float(cfg.nominal_model)
        c[kn.C_N_SETS] = cfg.fuzzy.n_sets
        self._nominal = cfg.nominal_model
        self.fuzzy = FuzzyPartition(cfg.fuzzy.s_range, cfg.fuzzy.n_sets)
        self._init_adaptive()

    def _bind(self) -> None:
        super()._bind()
        v = self.vectors
        self._mass = self.gains[kn.G_MASS]
        self.f_prior = v[kn.V_FPRIOR]  # f_nom(η, η̇), m/s² | rad/s² (0 without the model)
        self.theta_f = self.rules[0]
        self.theta_m = self.rules[1]
        self.sigma = v[kn.V_SIGMA]
        self.f_hat, self.g_hat = v[kn.V_FHAT], v[kn.V_GHAT]
        self.tau_A, self.tau_0, self.tau_r, self.W = (v[kn.V_TAU_A], v[kn.V_TAU_0], v[kn.V_TAU_R],
                                                      v[kn.V_W])  # fmt: skip
        self._signals.update(
            f_hat=self.f_hat,
            g_hat=self.g_hat,
            sigma=self.sigma,
            tau_A=self.tau_A,
            tau_r=self.tau_r,
            tau_0=self.tau_0,
        )

    def _init_adaptive(self) -> None:
        self.vectors[kn.V_DHAT_F] = 0.0  # the disturbance feed-forward's filter
        self.theta_f[:] = self.cfg.theta_f0
        self.theta_m[:] = vec(self.cfg.theta_m0)[:, None]
        self.sigma[:] = self.cfg.sigma0

    def reset(self) -> None:
        super().reset()
        self._init_adaptive()



