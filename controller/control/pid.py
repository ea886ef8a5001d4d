"""PID with conditional-integration anti-windup, the practitioner's baseline."""

from __future__ import annotations

import numpy as np

from controller.config import ControllerKind, PidConfig, VehicleConfig
from controller.control import kernels as kn
from controller.control.base import ControlLaw, FloatArray, N, vec


class Pid(ControlLaw):
    """PID on η̃ with derivative on dη̃/dt and conditional-integration anti-windup.

    The integrator stops while the output is saturated in the direction the error
    would push it further, and ``|Ki ∫η̃|`` is clamped to ``integral_limit``. With
    ``mass_feedforward`` the nominal ``M_ii η̈_d`` is added, with ``nominal_model`` also
    ``−M_ii f_nom(η, η̇)`` (the vehicle file's damping and Coriolis terms): the same model
    knowledge RAFSMC's vehicle default uses. The feed-forward is inside the output limit.
    The arithmetic is the kernel :func:`controller.control.kernels.pid_nb`.
    """

    kind = ControllerKind.PID
    KERNEL = kn.KIND_PID
    TUNABLE = (
        ("kp", "N/m | N·m/rad"),
        ("ki", "N/(m·s) | N·m/(rad·s)"),
        ("kd", "N·s/m | N·m·s/rad"),
    )

    def __init__(
        self, cfg: PidConfig, output_limit: FloatArray, vehicle: VehicleConfig | None = None
    ) -> None:
        if (cfg.mass_feedforward or cfg.nominal_model) and vehicle is None:
            raise ValueError("PID feed-forward needs the vehicle's model")
        limit = np.minimum(vec(cfg.output_limit), output_limit)
        super().__init__(np.zeros(N), limit, 1, vehicle)
        self.cfg = cfg
        g, c = self.gains, self.scalars
        g[kn.G_KP] = cfg.kp
        g[kn.G_KI] = cfg.ki
        g[kn.G_KD] = cfg.kd
        g[kn.G_I_LIMIT] = cfg.integral_limit
        c[kn.C_MASS_FF] = float(cfg.mass_feedforward)
        c[kn.C_NOMINAL] = float(cfg.nominal_model)

    def _bind(self) -> None:
        super()._bind()
        g, v = self.gains, self.vectors
        self._mass = g[kn.G_MASS]
        self.ff = v[kn.V_FF]  # the feed-forward, N | N·m
        self.kp = g[kn.G_KP]
        self.ki = g[kn.G_KI]
        self.kd = g[kn.G_KD]
        self.i_term = v[kn.V_ITERM]  # Ki ∫η̃ dt, N | N·m
        self.i_limit = g[kn.G_I_LIMIT]
        self._signals.update(i_term=self.i_term)

    def reset(self) -> None:
        super().reset()
        self.i_term[:] = 0.0
