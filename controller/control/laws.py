"""Control laws on the earth-frame, per-DOF model η̈_i = f_i + g_i τ̄_i (paper eq. 10).

Every law here works on all six DOF at once with array operations, is pure (no
I/O, no clock: ``t`` and ``dt`` are passed in) and keeps its state in
preallocated arrays. ``step`` returns the earth-frame generalised force τ̄
(N for x, y, z; N·m for roll, pitch, yaw) in a buffer the law owns; the body
frame force is τ = Jᵀ(η) τ̄ (:func:`controller.kinematics`). Internal signals
are exposed read-only through :attr:`ControlLaw.signals` for logging and
telemetry.

The laws (docs/rafsmc-notes reading of the paper):

* :class:`Rafsmc` — eq. 24-31 with the boundary layer of eq. 42: fuzzy f̂ and ĝ,
  regularised inverse, robust term τ_r, σ adaptation, projections.
* :class:`Afsmc2` — the paper's case 2: f̂ adapted, ĝ fixed with a model error,
  no robust term.
* :class:`Smc` — eq. 15 with sat(s/φ) on the nominal (uncertain) decoupled model.
* :class:`Pid` — PID with conditional-integration anti-windup.

Any non-finite input makes a law output zero for that cycle, count it in
``input_faults`` and leave its adaptive state untouched: a NaN never leaves a law.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller.config import (
    Afsmc2Config,
    ControllerConfig,
    ControllerKind,
    PidConfig,
    RafsmcConfig,
    SmcConfig,
    VehicleConfig,
)
from controller.control.fuzzy import FuzzyPartition, locate_scalar

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

N = 6
#: |η̃|, |dη̃/dt| and |s| are clipped to this before use (m, m/s, rad, rad/s): far beyond any
#: physical error, small enough that squares and products stay finite.
ERROR_CLIP = 1.0e3
_ANGLES = slice(3, 6)


def _vec(v: tuple[float, ...]) -> FloatArray:
    return np.array(v, dtype=float)


@njit(cache=True)
def _clip(x: float, lim: float) -> float:
    return -lim if x < -lim else (lim if x > lim else x)


@njit(cache=True)
def _sliding_errors_nb(
    eta: FloatArray,
    eta_dot: FloatArray,
    eta_d: FloatArray,
    eta_d_dot: FloatArray,
    eta_d_ddot: FloatArray,
    lam: FloatArray,
    e: FloatArray,
    edot: FloatArray,
    s: FloatArray,
) -> bool:
    """η̃ = η_d − η (angles the short way), dη̃/dt, s = dη̃/dt + Λη̃ (eq. 11, 13), clipped."""
    for i in range(N):
        if not (
            math.isfinite(eta[i])
            and math.isfinite(eta_dot[i])
            and math.isfinite(eta_d[i])
            and math.isfinite(eta_d_dot[i])
            and math.isfinite(eta_d_ddot[i])
        ):
            return False
    for i in range(N):
        d = eta_d[i] - eta[i]
        if i >= 3 and abs(d) < 1.0e6:
            d = (d + math.pi) % (2.0 * math.pi) - math.pi
        e[i] = _clip(d, ERROR_CLIP)
        edot[i] = _clip(eta_d_dot[i] - eta_dot[i], ERROR_CLIP)
        s[i] = _clip(edot[i] + lam[i] * e[i], ERROR_CLIP)
    return True


@njit(cache=True)
def _rafsmc_nb(
    dt: float,
    eta_d_ddot: FloatArray,
    active: FloatArray,
    gains: FloatArray,
    eps0: float,
    mu0: float,
    theta_f_max: float,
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
        f_hat = theta_f[i, kk] * (1.0 - a) + theta_f[i, kk + 1] * a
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
            sa = si - phi * sat if dead_zone else si
            # eq. 29
            d = -gains[5, i] * sa * dt
            theta_f[i, kk] = _clip(theta_f[i, kk] + d * (1.0 - a), theta_f_max)
            theta_f[i, kk + 1] = _clip(theta_f[i, kk + 1] + d * a, theta_f_max)
            # eq. 30, projected on [g_min, g_max]
            d = -gains[6, i] * sa * tau_A * dt
            lo = gains[8, i]
            hi = gains[9, i]
            v = theta_m[i, kk] + d * (1.0 - a)
            theta_m[i, kk] = lo if v < lo else (hi if v > hi else v)
            v = theta_m[i, kk + 1] + d * a
            theta_m[i, kk + 1] = lo if v < lo else (hi if v > hi else v)
            # eq. 31, projected on [σ_min, σ(0)]
            v = sigma[i] - gains[7, i] * abs(sa) * W / q * dt
            lo = gains[10, i]
            hi = gains[11, i]
            sigma[i] = lo if v < lo else (hi if v > hi else v)


#: Rows of the RAFSMC gain matrix handed to the kernel.
_RAFSMC_ROWS = (
    "k", "lam", "phi", "eps_m_bar", "eps_f_bar", "gamma_f", "gamma_m", "gamma_0",
    "g_min", "g_max", "sigma_min", "sigma0", "s_range",
)


class ControlLaw(ABC):
    """Common interface: ``step(t, dt, η, η̇, η_d, η̇_d, η̈_d, active) -> τ̄``."""

    kind: ControllerKind

    def __init__(self, lam: FloatArray, output_limit: FloatArray) -> None:
        self.lam = lam
        self.output_limit = output_limit
        self.tau = np.zeros(N)  # earth-frame output, N | N·m
        self.e = np.zeros(N)  # η̃ = η_d − η
        self.edot = np.zeros(N)  # dη̃/dt
        self.s = np.zeros(N)  # s = dη̃/dt + Λ η̃ (eq. 13)
        self.input_faults = 0  # cycles refused for a non-finite input
        self.output_faults = 0  # cycles whose output was not finite (zeroed)
        self._activef = np.zeros(N)
        self._signals: dict[str, FloatArray] = {"s": self.s, "tau_bar": self.tau}

    @property
    def signals(self) -> Mapping[str, FloatArray]:
        """Named internal signals (views of live buffers: copy to keep)."""
        return MappingProxyType(self._signals)

    def reset(self) -> None:
        """Back to the initial adaptive state."""
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.input_faults = 0

    def _errors(
        self,
        eta: FloatArray,
        eta_dot: FloatArray,
        eta_d: FloatArray,
        eta_d_dot: FloatArray,
        eta_d_ddot: FloatArray,
        active: BoolArray,
    ) -> bool:
        """Fill e, ė, s; False (and τ̄ = 0) if any input is not finite."""
        if not _sliding_errors_nb(
            eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, self.lam, self.e, self.edot, self.s
        ):
            self.input_faults += 1
            self.tau[:] = 0.0
            return False
        self._activef[:] = active
        return True

    def _finish(self) -> FloatArray:
        tau = self.tau
        tau *= self._activef
        np.clip(tau, -self.output_limit, self.output_limit, out=tau)
        if not np.isfinite(tau).all():  # cannot happen on finite inputs; never pass one on
            self.output_faults += 1
            tau[:] = 0.0
        return tau

    def step(
        self,
        t: float,
        dt: float,
        eta: FloatArray,
        eta_dot: FloatArray,
        eta_d: FloatArray,
        eta_d_dot: FloatArray,
        eta_d_ddot: FloatArray,
        active: BoolArray,
    ) -> FloatArray:
        """One control cycle; returns τ̄ (6,), earth frame, N | N·m.

        ``t`` (s) and ``dt`` (s, ≥ 0; 0 means "no adaptation this call") are passed in.
        DOF where ``active`` is False get zero output and no adaptation. The errors and s
        are computed here, the law's own part in :meth:`_control`, the output clamp in
        :meth:`_finish`.
        """
        if not self._errors(eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, active):
            return self.tau
        self._control(dt, eta_dot, eta_d_ddot)
        return self._finish()

    @abstractmethod
    def _control(self, dt: float, eta_dot: FloatArray, eta_d_ddot: FloatArray) -> None:
        """Fill :attr:`tau` from e, ė, s (already computed), and adapt when ``dt > 0``."""


class _SlidingBase(ControlLaw):
    def __init__(
        self, k: FloatArray, lam: FloatArray, phi: FloatArray, output_limit: FloatArray
    ) -> None:
        super().__init__(lam, output_limit)
        self.k = k
        self.inv_phi = 1.0 / phi
        self.phi = phi
        self.sat = np.zeros(N)  # sat(s/φ)
        self.u = np.zeros(N)  # bracket of eq. 24/25, m/s² | rad/s²

    def _sat_and_u(self, eta_d_ddot: FloatArray, f_hat: FloatArray) -> None:
        np.multiply(self.s, self.inv_phi, out=self.sat)
        np.clip(self.sat, -1.0, 1.0, out=self.sat)
        u = self.u
        np.multiply(self.lam, self.edot, out=u)
        u += eta_d_ddot
        u -= f_hat
        u += self.k * self.sat

    def _adapt_variable(self, dead_zone: bool, out: FloatArray) -> None:
        """s, or s_Δ = s − φ sat(s/φ) (eq. 42), masked by the active DOF."""
        if dead_zone:
            np.multiply(self.phi, self.sat, out=out)
            np.subtract(self.s, out, out=out)
        else:
            out[:] = self.s
        out *= self._activef


class Rafsmc(_SlidingBase):
    """Robust adaptive fuzzy sliding-mode control (paper eq. 24-31, 42).

    ``u = −f̂ + η̈_d + Λ dη̃/dt + K sat(s/φ)``, ``τ_A = ĝ u/(ε0 + ĝ²)``,
    ``τ_0 = ε0 u/(ε0 + ĝ²)``, ``W = ε̄_f + ε̄_m|τ_A| + |τ_0|``,
    ``τ_r = s|s| W/(μ0 s² + σ)``, ``τ̄ = τ_A + τ_r``; f̂ and ĝ are fuzzy in s
    (:mod:`controller.control.fuzzy`). Adaptation: dΘ̂_f = −γ_f Ω s, dΘ̂_m = −γ_m Ω s τ_A,
    dσ = −γ_0 |s| W/(μ0 s² + σ), with projection: ĝ rules in [g_min, g_max], σ in
    [σ_min, σ(0)], |Θ̂_f| ≤ Θ_f,max. With ``adapt_in_boundary_layer`` the laws use
    s_Δ = s − φ sat(s/φ) (eq. 42) in place of s. The arithmetic runs in one numba kernel
    over the six DOF.
    """

    kind = ControllerKind.RAFSMC

    def __init__(self, cfg: RafsmcConfig, output_limit: FloatArray) -> None:
        super().__init__(_vec(cfg.k), _vec(cfg.lam), _vec(cfg.phi), output_limit)
        self.cfg = cfg
        self.fuzzy = FuzzyPartition(cfg.fuzzy.s_range, cfg.fuzzy.n_sets)
        R = cfg.fuzzy.n_sets
        self.theta_f = np.full((N, R), cfg.theta_f0)
        self.theta_m = np.repeat(_vec(cfg.theta_m0)[:, None], R, axis=1)
        self.sigma = _vec(cfg.sigma0)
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
        self.theta_m[:] = _vec(self.cfg.theta_m0)[:, None]
        self.sigma[:] = self.cfg.sigma0

    def _control(self, dt: float, eta_dot: FloatArray, eta_d_ddot: FloatArray) -> None:
        c = self.cfg
        _rafsmc_nb(
            dt, eta_d_ddot, self._activef, self._gains, c.eps0, c.mu0, c.theta_f_max,
            c.adapt_in_boundary_layer, c.fuzzy.n_sets, self.theta_f, self.theta_m, self.sigma,
            self.edot, self.s, self._sig, self.tau,
        )  # fmt: skip


class Afsmc2(_SlidingBase):
    """The paper's case 2: ``τ̄ = u/ĝ`` with ĝ = (1 + e)/M_ii fixed, f̂ adapted (eq. 29)."""

    kind = ControllerKind.AFSMC2

    def __init__(self, cfg: Afsmc2Config, mass_diag: FloatArray, output_limit: FloatArray) -> None:
        super().__init__(_vec(cfg.k), _vec(cfg.lam), _vec(cfg.phi), output_limit)
        self.cfg = cfg
        self.fuzzy = FuzzyPartition(cfg.fuzzy.s_range, cfg.fuzzy.n_sets)
        self.theta_f = np.full((N, cfg.fuzzy.n_sets), cfg.theta_f0)
        self.g_fixed = (1.0 + _vec(cfg.g_model_error)) / mass_diag
        self.inv_g = 1.0 / self.g_fixed
        self.gamma_f = _vec(cfg.gamma_f)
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


class Smc(_SlidingBase):
    """Eq. 15 with sat(s/φ): ``τ̄ = m̂ (−f̂_nom + η̈_d + Λ dη̃/dt + K sat(s/φ))``.

    The nominal model is decoupled per DOF: f̂_nom = −(d̂_lin η̇ + d̂_quad η̇|η̇|)/m̂ with
    m̂ = (1 + e_m) M_ii and d̂ = (1 + e_d) d; disturbances are not estimated.
    """

    kind = ControllerKind.SMC

    def __init__(self, cfg: SmcConfig, vehicle: VehicleConfig, output_limit: FloatArray) -> None:
        super().__init__(_vec(cfg.k), _vec(cfg.lam), _vec(cfg.phi), output_limit)
        self.cfg = cfg
        self.m_hat = (1.0 + _vec(cfg.mass_model_error)) * _vec(vehicle.mass_diag)
        scale = 1.0 + _vec(cfg.damping_model_error)
        self.d_lin = scale * _vec(vehicle.damping_linear) / self.m_hat
        self.d_quad = scale * _vec(vehicle.damping_quadratic) / self.m_hat
        self.f_hat = np.zeros(N)
        self._signals.update(f_hat=self.f_hat)

    def _control(self, dt: float, eta_dot: FloatArray, eta_d_ddot: FloatArray) -> None:
        v = np.clip(eta_dot, -ERROR_CLIP, ERROR_CLIP)
        f = self.f_hat
        np.abs(v, out=f)
        f *= self.d_quad
        f += self.d_lin
        f *= v
        np.negative(f, out=f)
        self._sat_and_u(eta_d_ddot, f)
        np.multiply(self.u, self.m_hat, out=self.tau)


class Pid(ControlLaw):
    """PID on η̃ with derivative on dη̃/dt and conditional-integration anti-windup.

    The integrator stops while the output is saturated in the direction the error
    would push it further, and ``|Ki ∫η̃|`` is clamped to ``integral_limit``.
    """

    kind = ControllerKind.PID

    def __init__(self, cfg: PidConfig, output_limit: FloatArray) -> None:
        limit = np.minimum(_vec(cfg.output_limit), output_limit)
        super().__init__(np.zeros(N), limit)
        self.cfg = cfg
        self.kp = _vec(cfg.kp)
        self.ki = _vec(cfg.ki)
        self.kd = _vec(cfg.kd)
        self.i_term = np.zeros(N)  # Ki ∫η̃ dt, N | N·m
        self.i_limit = _vec(cfg.integral_limit)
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


def make_control_law(cfg: ControllerConfig, vehicle: VehicleConfig) -> ControlLaw:
    """The law ``cfg.kind`` names, with its gains (the config guarantees they exist)."""
    limit = _vec(cfg.output_limit)
    mass = _vec(vehicle.mass_diag)
    if cfg.kind is ControllerKind.RAFSMC and cfg.rafsmc is not None:
        return Rafsmc(cfg.rafsmc, limit)
    if cfg.kind is ControllerKind.AFSMC2 and cfg.afsmc2 is not None:
        return Afsmc2(cfg.afsmc2, mass, limit)
    if cfg.kind is ControllerKind.SMC and cfg.smc is not None:
        return Smc(cfg.smc, vehicle, limit)
    if cfg.kind is ControllerKind.PID and cfg.pid is not None:
        return Pid(cfg.pid, limit)
    raise ValueError(f"controller kind {cfg.kind.value!r} has no gains configured")
