"""SMC, eq. 15 with sat(s/φ) on the nominal (uncertain) decoupled model."""

from __future__ import annotations

from controller.config import ControllerKind, SmcConfig, VehicleConfig
from controller.control import kernels as kn
from controller.control.base import FloatArray, SlidingModeLaw, vec


class Smc(SlidingModeLaw):
    """Eq. 15 with sat(s/φ): ``τ̄ = m̂ (−f̂_nom + η̈_d + Λ dη̃/dt + K sat(s/φ))``.

    The nominal model is decoupled per DOF: f̂_nom = −(d̂_lin η̇ + d̂_quad η̇|η̇|)/m̂ with
    m̂ = (1 + e_m) M_ii and d̂ = (1 + e_d) d; disturbances are not estimated. The
    arithmetic is the kernel :func:`controller.control.kernels.smc_nb`.
    """

    kind = ControllerKind.SMC
    KERNEL = kn.KIND_SMC

    def __init__(self, cfg: SmcConfig, vehicle: VehicleConfig, output_limit: FloatArray) -> None:
        super().__init__(vec(cfg.k), vec(cfg.lam), vec(cfg.phi), output_limit)
        self.cfg = cfg
        g = self.gains
        g[kn.G_M_HAT] = (1.0 + vec(cfg.mass_model_error)) * vec(vehicle.mass_diag)
        scale = 1.0 + vec(cfg.damping_model_error)
        g[kn.G_D_LIN_HAT] = scale * vec(vehicle.damping_linear) / g[kn.G_M_HAT]
        g[kn.G_D_QUAD_HAT] = scale * vec(vehicle.damping_quadratic) / g[kn.G_M_HAT]

    def _bind(self) -> None:
        super()._bind()
        g = self.gains
        self.m_hat = g[kn.G_M_HAT]
        self.d_lin = g[kn.G_D_LIN_HAT]
        self.d_quad = g[kn.G_D_QUAD_HAT]
        self.f_hat = self.vectors[kn.V_FHAT]
        self._signals.update(f_hat=self.f_hat)
