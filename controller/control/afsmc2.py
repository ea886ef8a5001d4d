"""AFSMC2, the paper's case 2: f̂ adapted, ĝ fixed from the nominal mass with an error."""

from __future__ import annotations

import numpy as np

from controller.config import Afsmc2Config, ControllerKind, VehicleConfig
from controller.control import kernels as kn
from controller.control.base import FloatArray, SlidingModeLaw, vec
from controller.control.fuzzy import FuzzyPartition


class Afsmc2(SlidingModeLaw):
    """The paper's case 2: ``τ̄ = u/ĝ`` with ĝ = (1 + e)/M_ii fixed, f̂ adapted (eq. 29).

    As RAFSMC's vehicle default (off in the paper's case): a dead zone of half-width δ on
    s for the adaptation, leakage ``−ℓ_f Ω (Θ̂_f − Θ_f0)``, and the nominal prior
    ``f̂ = f_nom(η, η̇) + Ω(s)ᵀΘ̂_f``. The arithmetic is the kernel
    :func:`controller.control.kernels.afsmc2_nb`.
    """

    kind = ControllerKind.AFSMC2
    KERNEL = kn.KIND_AFSMC2

    def __init__(
        self,
        cfg: Afsmc2Config,
        mass_diag: FloatArray,
        output_limit: FloatArray,
        vehicle: VehicleConfig | None = None,
    ) -> None:
        if cfg.nominal_model and vehicle is None:
            raise ValueError("AFSMC2 nominal_model needs the vehicle's model")
        super().__init__(vec(cfg.k), vec(cfg.lam), vec(cfg.phi), output_limit,
                         cfg.fuzzy.n_sets, vehicle)  # fmt: skip
        self.cfg = cfg
        g, c = self.gains, self.scalars
        g[kn.G_MASS] = np.asarray(mass_diag, dtype=float)  # the mass the law is told
        self.fuzzy = FuzzyPartition(cfg.fuzzy.s_range, cfg.fuzzy.n_sets)
        g[kn.G_S_RANGE] = self.fuzzy.s_range
        g[kn.G_INV_STEP] = self.fuzzy._inv_step
        g[kn.G_GAMMA_F] = cfg.gamma_f
        g[kn.G_DEAD_ZONE] = cfg.dead_zone
        g[kn.G_LEAK_F] = cfg.leakage_f
        g[kn.G_G_FIXED] = (1.0 + vec(cfg.g_model_error)) / mass_diag
        g[kn.G_INV_G] = 1.0 / g[kn.G_G_FIXED]
        c[kn.C_THETA_F_MAX] = cfg.theta_f_max
        c[kn.C_THETA_F0] = cfg.theta_f0
        c[kn.C_ADAPT_BL] = float(cfg.adapt_in_boundary_layer)
        c[kn.C_NOMINAL] = float(cfg.nominal_model)
        c[kn.C_N_SETS] = cfg.fuzzy.n_sets
        c[kn.C_HAS_DZ] = float(any(cfg.dead_zone))
        c[kn.C_HAS_LEAK] = float(any(cfg.leakage_f))
        self.theta_f[:] = cfg.theta_f0

    def _bind(self) -> None:
        super()._bind()
        g, v = self.gains, self.vectors
        self._mass = g[kn.G_MASS]
        self.f_prior = v[kn.V_FPRIOR]
        self.theta_f = self.rules[0]
        self.g_fixed = g[kn.G_G_FIXED]
        self.inv_g = g[kn.G_INV_G]
        self.gamma_f = g[kn.G_GAMMA_F]
        self.f_hat = v[kn.V_FHAT]
        self._signals.update(f_hat=self.f_hat, g_hat=self.g_fixed)

    def reset(self) -> None:
        super().reset()
        self.theta_f[:] = self.cfg.theta_f0
