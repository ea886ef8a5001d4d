"""PID with conditional-integration anti-windup, the practitioner's baseline."""

from __future__ import annotations

import numpy as np

from controller.config import ControllerKind, PidConfig
from controller.control.base import ControlLaw, FloatArray, N, vec


class Pid(ControlLaw):
    """PID on η̃ with derivative on dη̃/dt and conditional-integration anti-windup.

    The integrator stops while the output is saturated in the direction the error
    would push it further, and ``|Ki ∫η̃|`` is clamped to ``integral_limit``.
    """

    kind = ControllerKind.PID
    TUNABLE = (
        ("kp", "N/m | N·m/rad"),
        ("ki", "N/(m·s) | N·m/(rad·s)"),
        ("kd", "N·s/m | N·m·s/rad"),
    )

    def __init__(self, cfg: PidConfig, output_limit: FloatArray) -> None:
        limit = np.minimum(vec(cfg.output_limit), output_limit)
        super().__init__(np.zeros(N), limit)
        self.cfg = cfg
        self.kp = vec(cfg.kp)
        self.ki = vec(cfg.ki)
        self.kd = vec(cfg.kd)
        self.i_term = np.zeros(N)  # Ki ∫η̃ dt, N | N·m
        self.i_limit = vec(cfg.integral_limit)
        self._signals.update(i_term=self.i_term)

    def reset(self) -> None:
        super().reset()
        self.i_term[:] = 0.0

    def _control(self, dt: float, eta_dot: FloatArray, eta_d_ddot: FloatArray) -> None:
        e = self.e
        pd = self.kp * e + self.kd * self.edot
        if dt > 0.0:
            unclamped = pd + self.i_term
            saturated = np.abs(unclamped) >= self.output_limit
            pushing = np.sign(unclamped) == np.sign(e)
            integrate = ~(saturated & pushing) & (self._activef > 0.0)
            self.i_term += np.where(integrate, self.ki * e * dt, 0.0)
            np.clip(self.i_term, -self.i_limit, self.i_limit, out=self.i_term)
        np.add(pd, self.i_term, out=self.tau)


