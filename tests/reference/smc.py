"""SMC, eq. 15 with sat(s/φ) on the nominal (uncertain) decoupled model."""

from __future__ import annotations

import numpy as np

from controller.config import ControllerKind, SmcConfig, VehicleConfig
from tests.reference.base import ERROR_CLIP, FloatArray, N, SlidingModeLaw, vec


class Smc(SlidingModeLaw):
    """Eq. 15 with sat(s/φ): ``τ̄ = m̂ (−f̂_nom + η̈_d + Λ dη̃/dt + K sat(s/φ))``.

    The nominal model is decoupled per DOF: f̂_nom = −(d̂_lin η̇ + d̂_quad η̇|η̇|)/m̂ with
    m̂ = (1 + e_m) M_ii and d̂ = (1 + e_d) d; disturbances are not estimated.
    """

    kind = ControllerKind.SMC

    def __init__(self, cfg: SmcConfig, vehicle: VehicleConfig, output_limit: FloatArray) -> None:
        super().__init__(vec(cfg.k), vec(cfg.lam), vec(cfg.phi), output_limit)
        self.cfg = cfg
        self.m_hat = (1.0 + vec(cfg.mass_model_error)) * vec(vehicle.mass_diag)
        scale = 1.0 + vec(cfg.damping_model_error)
        self.d_lin = scale * vec(vehicle.damping_linear) / self.m_hat
        self.d_quad = scale * vec(vehicle.damping_quadratic) / self.m_hat
        self.f_hat = np.zeros(N)
        self._signals.update(f_hat=self.f_hat)

    def _control(
        self, dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        v = np.clip(eta_dot, -ERROR_CLIP, ERROR_CLIP)
        f = self.f_hat
        np.abs(v, out=f)
        f *= self.d_quad
        f += self.d_lin
        f *= v
        np.negative(f, out=f)
        self._sat_and_u(eta_d_ddot, f)
        np.multiply(self.u, self.m_hat, out=self.tau)


