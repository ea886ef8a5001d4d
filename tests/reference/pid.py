"""PID with conditional-integration anti-windup, the practitioner's baseline."""

from __future__ import annotations

import numpy as np

from controller.config import ControllerKind, PidConfig, VehicleConfig
from controller.kinematics import STATUS_OK, nominal_accel_nb
from tests.reference.base import ControlLaw, FloatArray, N, vec


class Pid(ControlLaw):
    """PID on η̃ with derivative on dη̃/dt and conditional-integration anti-windup.

    The integrator stops while the output is saturated in the direction the error
    would push it further, and ``|Ki ∫η̃|`` is clamped to ``integral_limit``. With
    ``mass_feedforward`` the nominal ``M_ii η̈_d`` is added, with ``nominal_model`` also
    ``−M_ii f_nom(η, η̇)`` (the vehicle file's damping and Coriolis terms): the same model
    knowledge RAFSMC's vehicle default uses. The feed-forward is inside the output limit.
    """

    kind = ControllerKind.PID
    TUNABLE = (
        ("kp", "N/m | N·m/rad"),
        ("ki", "N/(m·s) | N·m/(rad·s)"),
        ("kd", "N·s/m | N·m·s/rad"),
    )

    def __init__(
        self, cfg: PidConfig, output_limit: FloatArray, vehicle: VehicleConfig | None = None
    ) -> None:
        limit = np.minimum(vec(cfg.output_limit), output_limit)
        super().__init__(np.zeros(N), limit)
        self.cfg = cfg
        if (cfg.mass_feedforward or cfg.nominal_model) and vehicle is None:
            raise ValueError("PID feed-forward needs the vehicle's model")
        self._mass = vec(vehicle.mass_diag) if vehicle is not None else np.ones(N)
        self._d_lin = vec(vehicle.damping_linear) if vehicle is not None else np.zeros(N)
        self._d_quad = vec(vehicle.damping_quadratic) if vehicle is not None else np.zeros(N)
        self.ff = np.zeros(N)  # the feed-forward, N | N·m
        self._f_nom = np.zeros(N)
        self._zero = np.zeros(N)
        self._J = np.zeros((N, N))
        self._nu = np.zeros(N)
        self._pd = np.zeros(N)
        self._tmp = np.zeros(N)
        self.kp = vec(cfg.kp)
        self.ki = vec(cfg.ki)
        self.kd = vec(cfg.kd)
        self.i_term = np.zeros(N)  # Ki ∫η̃ dt, N | N·m
        self.i_limit = vec(cfg.integral_limit)
        self._signals.update(i_term=self.i_term)

    def reset(self) -> None:
        super().reset()
        self.i_term[:] = 0.0

    def _control(
        self, dt: float, eta: FloatArray, eta_dot: FloatArray, eta_d_ddot: FloatArray
    ) -> None:
        e = self.e
        ff = self.ff
        ff[:] = 0.0
        if self.cfg.mass_feedforward:
            ff += eta_d_ddot
        if self.cfg.nominal_model and nominal_accel_nb(
            eta, eta_dot, self._zero, self._mass, self._d_lin, self._d_quad, self._J, self._nu,
            self._f_nom,
        ) == STATUS_OK:  # fmt: skip
            ff -= self._f_nom
        ff *= self._mass
        pd = self._pd
        np.multiply(self.kp, e, out=pd)
        np.multiply(self.kd, self.edot, out=self._tmp)
        pd += self._tmp
        pd += ff
        if dt > 0.0:
            # conditional integration: not while saturated in the direction e pushes
            out = self._tmp
            np.add(pd, self.i_term, out=out)
            for i in range(N):
                u = out[i]
                pushing = (u > 0.0 and e[i] > 0.0) or (u < 0.0 and e[i] < 0.0)
                if self._activef[i] > 0.0 and not (abs(u) >= self.output_limit[i] and pushing):
                    self.i_term[i] += self.ki[i] * e[i] * dt
            np.clip(self.i_term, -self.i_limit, self.i_limit, out=self.i_term)
        np.add(pd, self.i_term, out=self.tau)


