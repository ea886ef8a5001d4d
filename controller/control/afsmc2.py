"""AFSMC2, the paper's case 2: f̂ adapted, ĝ fixed from the nominal mass with an error."""

from __future__ import annotations

import numpy as np

from controller.config import Afsmc2Config, ControllerKind
from controller.control.base import FloatArray, N, SlidingModeLaw, vec
from controller.control.fuzzy import FuzzyPartition


class Afsmc2(SlidingModeLaw):
    """The paper's case 2: ``τ̄ = u/ĝ`` with ĝ = (1 + e)/M_ii fixed, f̂ adapted (eq. 29)."""

    kind = ControllerKind.AFSMC2

    def __init__(self, cfg: Afsmc2Config, mass_diag: FloatArray, output_limit: FloatArray) -> None:
        super().__init__(vec(cfg.k), vec(cfg.lam), vec(cfg.phi), output_limit)
        self.cfg = cfg
        self.fuzzy = FuzzyPartition(cfg.fuzzy.s_range, cfg.fuzzy.n_sets)
        self.theta_f = np.full((N, cfg.fuzzy.n_sets), cfg.theta_f0)
        self.g_fixed = (1.0 + vec(cfg.g_model_error)) / mass_diag
        self.inv_g = 1.0 / self.g_fixed
        self.gamma_f = vec(cfg.gamma_f)
        self.f_hat = np.zeros(N)
        self._k = np.zeros(N, dtype=np.intp)
        self._a = np.zeros(N)
        self._sa = np.zeros(N)
        self._signals.update(f_hat=self.f_hat, g_hat=self.g_fixed)

    def reset(self) -> None:
        super().reset()
        self.theta_f[:] = self.cfg.theta_f0

    def _control(self, dt: float, eta_dot: FloatArray, eta_d_ddot: FloatArray) -> None:
        k, a, fz = self._k, self._a, self.fuzzy
        fz.locate(self.s, k, a)
        fz.evaluate(self.theta_f, k, a, self.f_hat)
        self._sat_and_u(eta_d_ddot, self.f_hat)
        np.multiply(self.u, self.inv_g, out=self.tau)
        if dt > 0.0:
            sa = self._sa
            self._adapt_variable(self.cfg.adapt_in_boundary_layer, sa)
            sa *= self.gamma_f
            sa *= -dt
            fz.update(self.theta_f, k, a, sa)
            np.clip(self.theta_f, -self.cfg.theta_f_max, self.cfg.theta_f_max, out=self.theta_f)


