"""AFSMC2, the paper's case 2: f̂ adapted, ĝ fixed from the nominal mass with an error."""

from __future__ import annotations

import numpy as np

from controller.config import Afsmc2Config, ControllerKind, VehicleConfig
from controller.control.fuzzy import FuzzyPartition
from controller.kinematics import STATUS_OK, nominal_accel_nb
from tests.reference.base import FloatArray, N, SlidingModeLaw, vec


class Afsmc2(SlidingModeLaw):
    """The paper's case 2: ``τ̄ = u/ĝ`` with ĝ = (1 + e)/M_ii fixed, f̂ adapted (eq. 29).

    As RAFSMC's vehicle default (off in the paper's case): a dead zone of half-width δ on
    s for the adaptation, leakage ``−ℓ_f Ω (Θ̂_f − Θ_f0)``, and the nominal prior
    ``f̂ = f_nom(η, η̇) + Ω(s)ᵀΘ̂_f``.
    """

    kind = ControllerKind.AFSMC2

    def __init__(
        self,
        cfg: Afsmc2Config,
        mass_diag: FloatArray,
        output_limit: FloatArray,
        vehicle: VehicleConfig | None = None,
    ) -> None:
        super().__init__(vec(cfg.k), vec(cfg.lam), vec(cfg.phi), output_limit)
        self.cfg = cfg
        if cfg.nominal_model and vehicle is None:
            raise ValueError("AFSMC2 nominal_model needs the vehicle's model")
        self._mass = np.asarray(mass_diag, dtype=float).copy()
        self._d_lin = vec(vehicle.damping_linear) if vehicle is not None else np.zeros(N)
        self._d_quad = vec(vehicle.damping_quadratic) if vehicle is not None else np.zeros(N)
        self.f_prior = np.zeros(N)
        self._zero = np.zeros(N)
        self._J = np.zeros((N, N))
        self._nu = np.zeros(N)
        self._dz = vec(cfg.dead_zone)
        self._leak = vec(cfg.leakage_f)
        self._tmp = np.zeros(N)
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

    def _control(
        self, dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        k, a, fz = self._k, self._a, self.fuzzy
        fz.locate(self.s, k, a)
        fz.evaluate(self.theta_f, k, a, self.f_hat)
        if self.cfg.nominal_model:
            if nominal_accel_nb(
                eta, eta_dot, self._zero, self._mass, self._d_lin, self._d_quad, self._J,
                self._nu, self.f_prior,
            ) != STATUS_OK:  # fmt: skip
                self.f_prior[:] = 0.0
            self.f_hat += self.f_prior
        self._sat_and_u(eta_d_ddot, self.f_hat)
        np.multiply(self.u, self.inv_g, out=self.tau)
        if dt > 0.0:
            sa = self._sa
            self._adapt_variable(self.cfg.adapt_in_boundary_layer, sa)
            if self._dz.any():  # s_Δ = s − δ sat(s/δ)
                np.clip(sa, -self._dz, self._dz, out=self._tmp)
                sa -= self._tmp
            sa *= self.gamma_f
            sa *= -dt
            fz.update(self.theta_f, k, a, sa)
            if self._leak.any():  # Ω-weighted leakage towards Θ_f0
                r = fz._rows
                for j, w in ((k, 1.0 - a), (k + 1, a)):
                    th = self.theta_f[r, j]
                    self.theta_f[r, j] = th - self._leak * dt * w * (th - self.cfg.theta_f0)
            np.clip(self.theta_f, -self.cfg.theta_f_max, self.cfg.theta_f_max, out=self.theta_f)


