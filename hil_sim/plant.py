"""Body-frame 6-DOF plant of the Ariana-I ROV (RAFSMC paper, Section III, eq. 1-8).

Model (Fossen 2011, *Handbook of Marine Craft Hydrodynamics and Motion Control*, ch. 7-8;
the paper's eq. 8)::

    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r + g(eta) + P = tau
    eta_dot = J(eta) nu,        nu_r = nu - [R(eta)^T v_c; 0]

- State ``x = [eta, nu]`` (12,): ``eta = [x, y, z, phi, theta, psi]`` NED position (m)
  and zyx Euler angles (rad); ``nu = [u, v, w, p, q, r]`` body velocity (m/s, rad/s).
- Input ``u`` (15,) = ``[tau (6), P (6), v_c (3)]`` (see :func:`make_input`):

  * ``tau``: total body wrench from the actuators (N, N*m), e.g. ``B_thr @ f_thr``;
  * ``P``: disturbance wrench in the **paper's sign convention**: ``P`` is on the left-hand
    side, i.e. it is *subtracted* from ``tau``. A physical push ``F`` on the vehicle
    (e.g. a tether pull) enters as ``P = -F``. ``hil_sim.disturbances`` returns ``P`` in
    this convention;
  * ``v_c``: ocean-current velocity in NED (m/s).

  Inputs are held constant over an integration step (zero-order hold).
- ``M = M_RB + M_A`` (the paper gives only the total), symmetric positive definite.
  ``C(nu)`` is derived from ``M`` with Fossen's ``m2c`` (``controller.kinematics.
  coriolis_from_mass``). ``D(nu) nu = D_lin * nu + D_quad * nu * |nu|`` (diagonal).
  ``g(eta)``: Fossen's restoring vector for zyx angles (eq. 4.6), off in the paper's model.

Ocean current (simplification, stated): the current is irrotational and constant in NED
over a step, and the *whole* ``M`` and ``C`` act on the relative velocity ``nu_r``
(Fossen 2011's relative-velocity form for an irrotational constant current). For the
rigid-body part this is exact, ``M_RB nu_dot + C_RB(nu) nu = M_RB nu_r_dot + C_RB(nu_r) nu_r``
(Fossen 2011, ch. 8, property of irrotational constant currents; checked directly for the
m2c form), when ``M_RB`` has no linear/angular coupling (CG at the origin, as in the
paper's diagonal ``M``); for a general coupled ``M`` it is an approximation. Since the
state holds the absolute ``nu``, ``nu_dot = nu_r_dot + [-omega x v_c_body; 0]`` with
``v_c_body = R^T v_c``. Time variation of the current within a step (``dv_c/dt``) is
neglected.

Two implementations of the same maths: :func:`dynamics` (numpy, readable, the reference)
and numba kernels behind :func:`dynamics_fast`, :func:`rk4_step` and :class:`Plant`
(fixed-step RK4, ~2 us a step). Both raise :class:`EulerSingularityError` near
``theta = +-90 deg`` and :class:`ValueError` on non-finite inputs.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numba import njit

from controller.config import RestoringConfig, VehicleConfig
from controller.kinematics import (
    COS_THETA_MIN,
    STATUS_EULER_SINGULAR,
    STATUS_OK,
    EulerSingularityError,
    coriolis_from_mass,
    rzyx,
    tzyx,
)

__all__ = [
    "GRAVITY_MPS2",
    "INPUT_SIZE",
    "STATE_SIZE",
    "U_CURRENT",
    "U_P",
    "U_TAU",
    "EulerSingularityError",
    "Plant",
    "PlantParams",
    "dynamics",
    "dynamics_fast",
    "make_input",
    "plant_step_us_median",
    "restoring_forces",
    "rk4_step",
    "rk4_step_reference",
]

FloatArray = npt.NDArray[np.float64]

STATE_SIZE: int = 12
"""Length of the state ``x = [eta (m, rad), nu (m/s, rad/s)]``."""
INPUT_SIZE: int = 15
"""Length of the input ``u = [tau (N, N*m), P (N, N*m), v_c NED (m/s)]``."""
U_TAU = slice(0, 6)
"""Slice of ``u`` holding the actuator body wrench ``tau`` (N, N*m)."""
U_P = slice(6, 12)
"""Slice of ``u`` holding the disturbance ``P`` (N, N*m), subtracted from ``tau``."""
U_CURRENT = slice(12, 15)
"""Slice of ``u`` holding the ocean-current velocity in NED (m/s)."""

GRAVITY_MPS2: float = 9.80665
"""Standard gravity (m/s^2)."""
ARIANA_DRY_MASS_KG: float = 130.0
"""Ariana-I mass out of water (kg), paper Section II ("about 130 kg")."""

STATUS_NONFINITE_INPUT: int = 2
"""Kernel status: ``x`` or ``u`` has a NaN/inf entry."""
STATUS_NONFINITE_STATE: int = 3
"""Kernel status: the integrated state is not finite (overflow)."""
STATUS_BAD_DT: int = 4
"""Kernel status: ``dt`` is not a finite positive number."""

_SYM_RTOL: float = 1e-9
"""Relative tolerance (dimensionless) on ``|M - M^T| / max|M|`` for symmetry."""

# Layout of PlantParams.packed (float64), read by the numba kernels.
_P_M = 0  # M (6, 6) row-major, 36 entries
_P_MINV = 36  # M^-1 (6, 6) row-major, 36 entries
_P_DLIN = 72  # D_lin (6,)
_P_DQUAD = 78  # D_quad (6,)
_P_GON = 84  # restoring flag (1.0 on, 0.0 off)
_P_W = 85  # W_N
_P_B = 86  # B_N
_P_RG = 87  # r_g_m (3,)
_P_RB = 90  # r_b_m (3,)
_P_SIZE = 93


def _readonly(a: npt.ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.array(a, dtype=np.float64)  # always a copy
    if arr.shape != shape:
        raise ValueError(f"PlantParams.{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"PlantParams.{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _zeros3() -> FloatArray:
    return np.zeros(3)


@dataclass(frozen=True, eq=False)
class PlantParams:
    """Physical parameters of the plant (immutable; arrays are read-only copies).

    Attributes:
        M: total mass matrix ``M_RB + M_A`` (6, 6): kg (translation), kg*m (coupling),
            kg*m^2 (rotation). Must be symmetric (rel. tol. 1e-9) positive definite.
        D_lin: linear damping coefficients (6,): N*s/m (surge, sway, heave),
            N*m*s/rad (roll, pitch, yaw); ``>= 0``.
        D_quad: quadratic damping coefficients (6,): N*s^2/m^2, N*m*s^2/rad^2; ``>= 0``.
        restoring_enabled: include ``g(eta)``; the paper's model has it off.
        W_N: weight ``m g`` (N), ``>= 0``.
        B_N: buoyancy ``rho g V`` (N), ``>= 0``.
        r_g_m: centre of gravity in body frame (m), (3,).
        r_b_m: centre of buoyancy in body frame (m), (3,).
        M_inv: ``M^-1`` (6, 6), computed (not an argument).
        packed: all of the above flattened for the numba kernels (computed).
    """

    M: FloatArray
    D_lin: FloatArray
    D_quad: FloatArray
    restoring_enabled: bool = False
    W_N: float = 0.0
    B_N: float = 0.0
    r_g_m: FloatArray = field(default_factory=_zeros3)
    r_b_m: FloatArray = field(default_factory=_zeros3)
    M_inv: FloatArray = field(init=False, repr=False)
    packed: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        M = _readonly(self.M, (6, 6), "M")
        scale = float(np.max(np.abs(M)))
        if scale == 0.0 or float(np.max(np.abs(M - M.T))) > _SYM_RTOL * scale:
            raise ValueError("PlantParams.M must be symmetric and non-zero")
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError as exc:
            raise ValueError("PlantParams.M must be positive definite") from exc
        M = _readonly(0.5 * (M + M.T), (6, 6), "M")
        d_lin = _readonly(self.D_lin, (6,), "D_lin")
        d_quad = _readonly(self.D_quad, (6,), "D_quad")
        if (d_lin < 0).any() or (d_quad < 0).any():
            raise ValueError("PlantParams.D_lin and D_quad must be >= 0 (passive damping)")
        W, B = float(self.W_N), float(self.B_N)
        if not (math.isfinite(W) and math.isfinite(B) and W >= 0.0 and B >= 0.0):
            raise ValueError(f"PlantParams.W_N and B_N must be finite and >= 0, got {W}, {B}")
        r_g = _readonly(self.r_g_m, (3,), "r_g_m")
        r_b = _readonly(self.r_b_m, (3,), "r_b_m")
        M_inv = np.linalg.inv(M)
        M_inv = _readonly(0.5 * (M_inv + M_inv.T), (6, 6), "M_inv")
        packed = np.empty(_P_SIZE)
        packed[_P_M : _P_M + 36] = M.ravel()
        packed[_P_MINV : _P_MINV + 36] = M_inv.ravel()
        packed[_P_DLIN : _P_DLIN + 6] = d_lin
        packed[_P_DQUAD : _P_DQUAD + 6] = d_quad
        packed[_P_GON] = 1.0 if self.restoring_enabled else 0.0
        packed[_P_W] = W
        packed[_P_B] = B
        packed[_P_RG : _P_RG + 3] = r_g
        packed[_P_RB : _P_RB + 3] = r_b
        packed.setflags(write=False)
        for name, value in (
            ("M", M),
            ("D_lin", d_lin),
            ("D_quad", d_quad),
            ("restoring_enabled", bool(self.restoring_enabled)),
            ("W_N", W),
            ("B_N", B),
            ("r_g_m", r_g),
            ("r_b_m", r_b),
            ("M_inv", M_inv),
            ("packed", packed),
        ):
            object.__setattr__(self, name, value)

    @classmethod
    def paper(cls) -> PlantParams:
        """The paper's Ariana-I numbers (Section III/V), restoring off (``g(eta) = 0``).

        ``M = diag{141.78, 178.51, 159.39, 49.25, 44, 57.82}`` (kg, kg*m^2);
        ``D(nu) nu = diag{5.8u + 36.76u|u|, 47.1v + 246.43v|v|, 33.5w + 238.5w|w|,
        40p|p|, 80q|q|, 20.73r + 40.5r|r|}`` (N, N*m). ``W_N = B_N = 130 kg * g``
        (neutrally buoyant), ``r_g_m = r_b_m = 0`` (the paper gives no CG/CB positions).
        """
        W = ARIANA_DRY_MASS_KG * GRAVITY_MPS2  # N
        return cls(
            M=np.diag([141.78, 178.51, 159.39, 49.25, 44.0, 57.82]),  # kg, kg*m^2
            D_lin=np.array([5.8, 47.1, 33.5, 0.0, 0.0, 20.73]),  # N*s/m, N*m*s/rad
            D_quad=np.array([36.76, 246.43, 238.5, 40.0, 80.0, 40.5]),  # N*s^2/m^2, ...
            restoring_enabled=False,
            W_N=W,
            B_N=W,
        )

    def with_restoring(
        self, W_N: float, B_N: float, r_g_m: npt.ArrayLike, r_b_m: npt.ArrayLike
    ) -> PlantParams:
        """A copy with ``g(eta)`` enabled: weight ``W_N`` (N), buoyancy ``B_N`` (N),
        centres of gravity ``r_g_m`` and buoyancy ``r_b_m`` (m, body frame, (3,))."""
        return dataclasses.replace(
            self,
            restoring_enabled=True,
            W_N=W_N,
            B_N=B_N,
            r_g_m=np.asarray(r_g_m, dtype=np.float64),
            r_b_m=np.asarray(r_b_m, dtype=np.float64),
        )


# ---------------------------------------------------------------------------------------
# Reference (numpy) implementation
# ---------------------------------------------------------------------------------------


def make_input(
    tau_body: npt.ArrayLike,
    p_body: npt.ArrayLike | None = None,
    current_ned_mps: npt.ArrayLike | None = None,
    out: FloatArray | None = None,
) -> FloatArray:
    """Stack the plant input ``u = [tau, P, v_c]`` (15,).

    Args:
        tau_body: actuator body wrench (6,) (N, N*m).
        p_body: disturbance (6,) (N, N*m) in the paper's convention (subtracted from
            ``tau``); ``None`` means zero.
        current_ned_mps: ocean current in NED (3,) (m/s); ``None`` means zero.
        out: optional preallocated float64 (15,) array to fill.

    Returns:
        ``u`` (15,).
    """
    u = np.empty(INPUT_SIZE) if out is None else out
    if u.shape != (INPUT_SIZE,):
        raise ValueError(f"out must have shape ({INPUT_SIZE},), got {u.shape}")
    u[U_TAU] = tau_body
    if p_body is None:
        u[U_P] = 0.0
    else:
        u[U_P] = p_body
    if current_ned_mps is None:
        u[U_CURRENT] = 0.0
    else:
        u[U_CURRENT] = current_ned_mps
    return u


def restoring_forces(
    eta: npt.ArrayLike, W_N: float, B_N: float, r_g_m: npt.ArrayLike, r_b_m: npt.ArrayLike
) -> FloatArray:
    """Restoring wrench ``g(eta)`` (6,) (N, N*m) for zyx Euler angles (Fossen's ``gvect``).

    Fossen 2011, eq. 4.6. Enters the model on the left-hand side (``+g``), so a heavy
    vehicle (``W > B``) at zero attitude has ``g[2] = -(W - B) < 0`` and sinks.

    Args:
        eta: ``[x, y, z, phi, theta, psi]`` (m, rad), (6,); only ``phi, theta`` are used.
        W_N: weight (N).
        B_N: buoyancy (N).
        r_g_m: centre of gravity, body frame (m), (3,).
        r_b_m: centre of buoyancy, body frame (m), (3,).
    """
    e = np.asarray(eta, dtype=np.float64)
    rg = np.asarray(r_g_m, dtype=np.float64)
    rb = np.asarray(r_b_m, dtype=np.float64)
    phi, theta = float(e[3]), float(e[4])
    sth, cth = math.sin(theta), math.cos(theta)
    sphi, cphi = math.sin(phi), math.cos(phi)
    mx, my, mz = rg * W_N - rb * B_N  # N*m
    return np.array(
        [
            (W_N - B_N) * sth,
            -(W_N - B_N) * cth * sphi,
            -(W_N - B_N) * cth * cphi,
            -my * cth * cphi + mz * cth * sphi,
            mz * sth + mx * cth * cphi,
            -mx * cth * sphi - my * sth,
        ]
    )


def _check_state_input(x: npt.ArrayLike, u: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    xa = np.asarray(x, dtype=np.float64)
    ua = np.asarray(u, dtype=np.float64)
    if xa.shape != (STATE_SIZE,):
        raise ValueError(f"state x must have shape ({STATE_SIZE},), got {xa.shape}")
    if ua.shape != (INPUT_SIZE,):
        raise ValueError(
            f"input u must have shape ({INPUT_SIZE},) = [tau (6), P (6), v_c NED (3)], "
            f"got {ua.shape}; build it with make_input()"
        )
    _raise_if_nonfinite(xa, ua)
    return xa, ua


_U_NAMES = ("tau", "P", "current_ned")


def _raise_if_nonfinite(x: FloatArray, u: FloatArray) -> None:
    bad_x = np.flatnonzero(~np.isfinite(x))
    if bad_x.size:
        raise ValueError(f"non-finite plant state x at indices {bad_x.tolist()}: {x.tolist()}")
    bad_u = np.flatnonzero(~np.isfinite(u))
    if bad_u.size:
        parts = []
        for i in bad_u.tolist():
            k = 0 if i < 6 else (1 if i < 12 else 2)
            parts.append(f"{_U_NAMES[k]}[{i - 6 * k}]={u[i]}")
        raise ValueError(f"non-finite plant input: {', '.join(parts)}")


def dynamics(t: float, x: npt.ArrayLike, u: npt.ArrayLike, params: PlantParams) -> FloatArray:
    """State derivative ``x_dot = f(t, x, u, params)`` (12,), numpy reference implementation.

    Args:
        t: time (s); unused (time-invariant plant), kept for the python-control signature.
        x: state ``[eta, nu]`` (12,) (m, rad, m/s, rad/s).
        u: input ``[tau (N, N*m), P (N, N*m), v_c NED (m/s)]`` (15,), see :func:`make_input`.
        params: plant parameters.

    Returns:
        ``[eta_dot, nu_dot]`` (12,) (m/s, rad/s, m/s^2, rad/s^2).

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN``.
        ValueError: on wrong shapes or non-finite ``x``/``u``.
    """
    del t
    xa, ua = _check_state_input(x, u)
    eta, nu = xa[:6], xa[6:]
    tau, P, vc_ned = ua[U_TAU], ua[U_P], ua[U_CURRENT]
    R = rzyx(eta[3], eta[4], eta[5])
    T = tzyx(eta[3], eta[4])
    vc_body = R.T @ vc_ned  # m/s
    nu_r = nu - np.concatenate([vc_body, np.zeros(3)])  # m/s, rad/s
    C = coriolis_from_mass(params.M, nu_r)
    damping = params.D_lin * nu_r + params.D_quad * nu_r * np.abs(nu_r)  # N, N*m
    g = (
        restoring_forces(eta, params.W_N, params.B_N, params.r_g_m, params.r_b_m)
        if params.restoring_enabled
        else np.zeros(6)
    )
    nu_r_dot = params.M_inv @ (tau - P - C @ nu_r - damping - g)
    nu_c_dot = np.concatenate([-np.cross(nu[3:], vc_body), np.zeros(3)])  # d/dt [R^T v_c; 0]
    xdot = np.empty(STATE_SIZE)
    xdot[:3] = R @ nu[:3]
    xdot[3:6] = T @ nu[3:]
    xdot[6:] = nu_r_dot + nu_c_dot
    return xdot


def rk4_step_reference(
    t: float, x: npt.ArrayLike, u: npt.ArrayLike, dt: float, params: PlantParams
) -> FloatArray:
    """One classical RK4 step of :func:`dynamics` with ``u`` held over ``[t, t + dt]``.

    Numpy reference for :func:`rk4_step` (slow, ~100 us). Units as in :func:`rk4_step`.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a finite positive number of seconds, got {dt!r}")
    xa = np.asarray(x, dtype=np.float64)
    k1 = dynamics(t, xa, u, params)
    k2 = dynamics(t + 0.5 * dt, xa + 0.5 * dt * k1, u, params)
    k3 = dynamics(t + 0.5 * dt, xa + 0.5 * dt * k2, u, params)
    k4 = dynamics(t + dt, xa + dt * k3, u, params)
    return np.asarray(xa + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), dtype=np.float64)


# ---------------------------------------------------------------------------------------
# numba fast path: same maths on plain arrays, returns STATUS_* codes instead of raising
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _deriv_nb(
    x: FloatArray, u: FloatArray, prm: FloatArray, xdot: FloatArray, scr: FloatArray
) -> int:
    """x_dot into ``xdot`` (12,); ``scr`` (>= 12,) scratch. Returns a STATUS_* code."""
    th = x[4]
    if not math.isfinite(th):  # an RK4 stage overflowed: not a singularity
        return STATUS_NONFINITE_STATE
    return _deriv_trig_nb(x, u, prm, xdot, scr, math.sin(x[3]), math.cos(x[3]), math.sin(th),
                          math.cos(th), math.sin(x[5]), math.cos(x[5]))  # fmt: skip


#: the largest angle step (rad) whose sine and cosine :func:`_sincos_step` takes from the
#: start angle's by the addition theorem; the series' truncation is then below 1e-20
_SMALL_STEP_RAD = 1e-3


@njit(cache=True, inline="always")
def _sincos_step(a: float, s0: float, c0: float, a0: float) -> tuple[float, float]:
    """(sin a, cos a) from s0, c0 = sin a0, cos a0: for |a − a0| ≤ 1 mrad by the addition
    theorem and the step's Taylor series (to a few ulp of math.sin / math.cos), else
    directly. RK4's stages move an angle by a fraction of a milliradian at 1 kHz, so this
    saves 18 of a step's 24 trigonometric calls."""
    d = a - a0
    if abs(d) <= _SMALL_STEP_RAD:
        d2 = d * d
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0))
        return s0 * cd + c0 * sd, c0 * cd - s0 * sd
    return math.sin(a), math.cos(a)


@njit(cache=True, inline="always")  # inlined: the caller's fastmath flags apply
def _deriv_trig_nb(
    x: FloatArray, u: FloatArray, prm: FloatArray, xdot: FloatArray, scr: FloatArray,
    sphi: float, cphi: float, sth: float, cth: float, spsi: float, cpsi: float,
) -> int:  # fmt: skip
    """:func:`_deriv_nb` with the sines and cosines of x's Euler angles given."""
    if not abs(cth) >= COS_THETA_MIN:
        return STATUS_EULER_SINGULAR
    # R(phi, theta, psi), Fossen 2011 eq. 2.18
    r00 = cpsi * cth
    r01 = -spsi * cphi + cpsi * sth * sphi
    r02 = spsi * sphi + cpsi * cphi * sth
    r10 = spsi * cth
    r11 = cpsi * cphi + sphi * sth * spsi
    r12 = -cpsi * sphi + sth * spsi * cphi
    r20 = -sth
    r21 = cth * sphi
    r22 = cth * cphi
    uu = x[6]
    vv = x[7]
    ww = x[8]
    p = x[9]
    q = x[10]
    r = x[11]
    # eta_dot = J(eta) nu
    xdot[0] = r00 * uu + r01 * vv + r02 * ww
    xdot[1] = r10 * uu + r11 * vv + r12 * ww
    xdot[2] = r20 * uu + r21 * vv + r22 * ww
    xdot[3] = p + (sphi * sth / cth) * q + (cphi * sth / cth) * r
    xdot[4] = cphi * q - sphi * r
    xdot[5] = (sphi / cth) * q + (cphi / cth) * r
    # current in body frame: v_c_body = R^T v_c_ned
    c0 = u[12]
    c1 = u[13]
    c2 = u[14]
    vcb0 = r00 * c0 + r10 * c1 + r20 * c2
    vcb1 = r01 * c0 + r11 * c1 + r21 * c2
    vcb2 = r02 * c0 + r12 * c1 + r22 * c2
    nr = scr[0:6]
    nr[0] = uu - vcb0
    nr[1] = vv - vcb1
    nr[2] = ww - vcb2
    nr[3] = p
    nr[4] = q
    nr[5] = r
    # a = M11 nu1 + M12 nu2, b = M21 nu1 + M22 nu2 (on nu_r)
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    b0 = 0.0
    b1 = 0.0
    b2 = 0.0
    for j in range(6):
        a0 += prm[_P_M + 0 * 6 + j] * nr[j]
        a1 += prm[_P_M + 1 * 6 + j] * nr[j]
        a2 += prm[_P_M + 2 * 6 + j] * nr[j]
        b0 += prm[_P_M + 3 * 6 + j] * nr[j]
        b1 += prm[_P_M + 4 * 6 + j] * nr[j]
        b2 += prm[_P_M + 5 * 6 + j] * nr[j]
    # rhs = tau - P - C(nu_r) nu_r - D(nu_r) nu_r - g(eta)
    # C nu_r = [-a x w; -a x v_r - b x w]
    rhs = scr[6:12]
    rhs[0] = a1 * r - a2 * q
    rhs[1] = a2 * p - a0 * r
    rhs[2] = a0 * q - a1 * p
    rhs[3] = (a1 * nr[2] - a2 * nr[1]) + (b1 * r - b2 * q)
    rhs[4] = (a2 * nr[0] - a0 * nr[2]) + (b2 * p - b0 * r)
    rhs[5] = (a0 * nr[1] - a1 * nr[0]) + (b0 * q - b1 * p)
    for i in range(6):
        n_i = nr[i]
        rhs[i] += u[i] - u[6 + i] - prm[_P_DLIN + i] * n_i - prm[_P_DQUAD + i] * n_i * abs(n_i)
    if prm[_P_GON] != 0.0:
        W = prm[_P_W]
        B = prm[_P_B]
        mx = prm[_P_RG + 0] * W - prm[_P_RB + 0] * B
        my = prm[_P_RG + 1] * W - prm[_P_RB + 1] * B
        mz = prm[_P_RG + 2] * W - prm[_P_RB + 2] * B
        rhs[0] -= (W - B) * sth
        rhs[1] -= -(W - B) * cth * sphi
        rhs[2] -= -(W - B) * cth * cphi
        rhs[3] -= -my * cth * cphi + mz * cth * sphi
        rhs[4] -= mz * sth + mx * cth * cphi
        rhs[5] -= -mx * cth * sphi - my * sth
    # nu_dot = M^-1 rhs + [-w x v_c_body; 0]
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += prm[_P_MINV + 6 * i + j] * rhs[j]
        xdot[6 + i] = acc
    xdot[6] -= q * vcb2 - r * vcb1
    xdot[7] -= r * vcb0 - p * vcb2
    xdot[8] -= p * vcb1 - q * vcb0
    return STATUS_OK


@njit(cache=True)
def _all_finite_nb(a: FloatArray) -> bool:
    for i in range(a.shape[0]):  # noqa: SIM110  (explicit loop: cheapest in nopython mode)
        if not math.isfinite(a[i]):
            return False
    return True


@njit(cache=True)
def _deriv_checked_nb(
    x: FloatArray, u: FloatArray, prm: FloatArray, xdot: FloatArray, scr: FloatArray
) -> int:
    if not (_all_finite_nb(x) and _all_finite_nb(u)):
        return STATUS_NONFINITE_INPUT
    return _deriv_nb(x, u, prm, xdot, scr)


@njit(cache=True, fastmath={"contract"})
def _rk4_nb(
    x: FloatArray, u: FloatArray, dt: float, prm: FloatArray, work: FloatArray, out: FloatArray
) -> int:
    """One RK4 step into ``out`` (12,); ``work`` (6, 12) scratch, ``work[4]`` holds the last
    stage state (the offending one on failure). Returns a STATUS_* code."""
    if not (_all_finite_nb(x) and _all_finite_nb(u)):
        return STATUS_NONFINITE_INPUT
    if not (math.isfinite(dt) and dt > 0.0):
        return STATUS_BAD_DT
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xs = work[4]
    scr = work[5]
    for i in range(12):
        xs[i] = x[i]
    phi0, th0, psi0 = x[3], x[4], x[5]
    sf0, cf0 = math.sin(phi0), math.cos(phi0)
    st0, ct0 = math.sin(th0), math.cos(th0)
    sp0, cp0 = math.sin(psi0), math.cos(psi0)
    status = _deriv_trig_nb(xs, u, prm, k1, scr, sf0, cf0, st0, ct0, sp0, cp0)
    if status != STATUS_OK:
        return status
    h2 = 0.5 * dt
    for stage in range(3):
        kp = k1 if stage == 0 else (k2 if stage == 1 else k3)
        h = dt if stage == 2 else h2
        for i in range(12):
            xs[i] = x[i] + h * kp[i]
        if not math.isfinite(xs[4]):  # a stage overflowed: not a singularity
            return STATUS_NONFINITE_STATE
        sf, cf = _sincos_step(xs[3], sf0, cf0, phi0)
        st, ct = _sincos_step(xs[4], st0, ct0, th0)
        sp, cp = _sincos_step(xs[5], sp0, cp0, psi0)
        kn = k2 if stage == 0 else (k3 if stage == 1 else k4)
        status = _deriv_trig_nb(xs, u, prm, kn, scr, sf, cf, st, ct, sp, cp)
        if status != STATUS_OK:
            return status
    h6 = dt / 6.0
    for i in range(12):
        out[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if not _all_finite_nb(out):
        return STATUS_NONFINITE_STATE
    return STATUS_OK


def _raise_for_status(
    status: int, x: FloatArray, u: FloatArray, dt: float, theta_rad: float, where: str
) -> None:
    """Translate a kernel status into the exception the numpy path would raise."""
    if status == STATUS_EULER_SINGULAR:
        raise EulerSingularityError(
            f"{where}: Euler-angle singularity at pitch theta = {theta_rad!r} rad "
            f"({math.degrees(theta_rad):.4f} deg), |cos(theta)| < COS_THETA_MIN = "
            f"{COS_THETA_MIN:.1e} (step started at theta = {float(x[4])!r} rad); the zyx "
            "Euler-rate matrix T(theta) is singular at theta = +-90 deg"
        )
    if status == STATUS_NONFINITE_INPUT:
        _raise_if_nonfinite(x, u)
        raise ValueError(f"{where}: non-finite plant state or input")  # pragma: no cover
    if status == STATUS_BAD_DT:
        raise ValueError(f"{where}: dt must be a finite positive number of seconds, got {dt!r}")
    if status == STATUS_NONFINITE_STATE:
        raise ValueError(
            f"{where}: integration produced a non-finite state (overflow) from x = "
            f"{x.tolist()} with u = {u.tolist()} and dt = {dt!r} s"
        )
    raise RuntimeError(f"{where}: unknown plant kernel status {status}")  # pragma: no cover


def _as_f64(a: npt.ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.shape != (n,):
        hint = " = [tau (6), P (6), v_c NED (3)]; use make_input()" if n == INPUT_SIZE else ""
        raise ValueError(f"{name} must have shape ({n},){hint}, got {arr.shape}")
    return arr


def dynamics_fast(
    t: float,
    x: npt.ArrayLike,
    u: npt.ArrayLike,
    params: PlantParams,
    out: FloatArray | None = None,
) -> FloatArray:
    """Same as :func:`dynamics` through the numba kernel (optionally into ``out`` (12,)).

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN``.
        ValueError: on wrong shapes or non-finite ``x``/``u``.
    """
    del t
    xa = _as_f64(x, STATE_SIZE, "state x")
    ua = _as_f64(u, INPUT_SIZE, "input u")
    res = np.empty(STATE_SIZE) if out is None else out
    scr = np.empty(12)
    status = _deriv_checked_nb(xa, ua, params.packed, res, scr)
    if status != STATUS_OK:
        _raise_for_status(status, xa, ua, math.nan, float(xa[4]), "dynamics_fast")
    return res


def rk4_step(
    t: float,
    x: npt.ArrayLike,
    u: npt.ArrayLike,
    dt: float,
    params: PlantParams,
    out: FloatArray | None = None,
) -> FloatArray:
    """One fixed-step classical RK4 step of the plant, ``u`` held over ``[t, t + dt]`` (ZOH).

    numba fast path (same maths as :func:`dynamics`).

    Args:
        t: step start time (s); unused by the time-invariant model.
        x: state at ``t`` (12,) (m, rad, m/s, rad/s).
        u: input (15,) ``[tau (N, N*m), P (N, N*m), v_c NED (m/s)]`` (:func:`make_input`).
        dt: step (s), finite and > 0.
        params: plant parameters.
        out: optional float64 (12,) array for the result (may not alias ``x`` if the
            caller needs ``x`` intact on failure).

    Returns:
        state at ``t + dt`` (12,).

    Raises:
        EulerSingularityError: if any RK4 stage has ``|cos(theta)| < COS_THETA_MIN``.
        ValueError: on wrong shapes, non-finite ``x``/``u``, bad ``dt`` or overflow.
    """
    del t
    xa = _as_f64(x, STATE_SIZE, "state x")
    ua = _as_f64(u, INPUT_SIZE, "input u")
    res = np.empty(STATE_SIZE) if out is None else out
    work = np.empty((6, STATE_SIZE))
    status = _rk4_nb(xa, ua, float(dt), params.packed, work, res)
    if status != STATUS_OK:
        _raise_for_status(status, xa, ua, float(dt), float(work[4, 4]), "rk4_step")
    return res


class Plant:
    """The plant with its state and preallocated buffers (no allocation in :meth:`step`
    apart from the returned copy). Time is passed in by the caller, never read.

    Args:
        params: plant parameters.
        x0: initial state (12,) (m, rad, m/s, rad/s); zeros by default.
    """

    def __init__(self, params: PlantParams, x0: npt.ArrayLike | None = None) -> None:
        self.params = params
        self._x = np.zeros(STATE_SIZE)
        self._x_next = np.zeros(STATE_SIZE)
        self._u = np.zeros(INPUT_SIZE)
        self._work = np.empty((6, STATE_SIZE))
        self._t = 0.0
        if x0 is not None:
            self.reset(x0)

    @property
    def state(self) -> FloatArray:
        """A copy of the current state (12,) (m, rad, m/s, rad/s)."""
        return self._x.copy()

    @property
    def t(self) -> float:
        """Time (s) at the end of the last step (``t + dt`` of the last call), or the reset time."""
        return self._t

    def buffers(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(x, x_next, u, work, packed params)``: the state and the step's buffers, for a
        compiled loop of :func:`_rk4_nb` steps that leaves the new state in ``x`` (then
        :meth:`stepped_to`)."""
        return self._x, self._x_next, self._u, self._work, self.params.packed

    def stepped_to(self, t: float) -> None:
        """A compiled loop on :meth:`buffers` left the state at time ``t`` (s)."""
        self._t = float(t)

    def reset(self, x0: npt.ArrayLike, t: float = 0.0) -> None:
        """Set the state to ``x0`` (12,) (m, rad, m/s, rad/s) at time ``t`` (s)."""
        xa = _as_f64(x0, STATE_SIZE, "x0")
        if not np.isfinite(xa).all():
            raise ValueError(f"x0 must be finite, got {xa.tolist()}")
        self._x[:] = xa
        self._t = float(t)

    def step(
        self,
        t: float,
        dt: float,
        tau_body: npt.ArrayLike,
        p_body: npt.ArrayLike | None = None,
        current_ned_mps: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """Advance from ``t`` to ``t + dt`` (s) with RK4 and return a copy of the new state.

        Args:
            t: step start time (s).
            dt: step (s), > 0.
            tau_body: actuator body wrench (6,) (N, N*m), held over the step.
            p_body: disturbance (6,) (N, N*m), paper's convention (subtracted); default 0.
            current_ned_mps: ocean current in NED (3,) (m/s); default 0.

        Returns:
            state at ``t + dt`` (12,). On any exception the state is left unchanged.

        Raises:
            EulerSingularityError, ValueError: as :func:`rk4_step`.
        """
        u = make_input(tau_body, p_body, current_ned_mps, out=self._u)
        status = _rk4_nb(self._x, u, float(dt), self.params.packed, self._work, self._x_next)
        if status != STATUS_OK:
            _raise_for_status(status, self._x, u, float(dt), float(self._work[4, 4]), "Plant.step")
        self._x, self._x_next = self._x_next, self._x
        self._t = float(t) + float(dt)
        return self._x.copy()


def vehicle_plant_params(vehicle: VehicleConfig, restoring: RestoringConfig) -> PlantParams:
    """:class:`PlantParams` from a vehicle config (diagonal M, linear + quadratic damping),
    with ``restoring`` (W, B, r_g, r_b) when it is enabled."""
    params = PlantParams(
        M=np.diag(vehicle.mass_diag),
        D_lin=np.array(vehicle.damping_linear),
        D_quad=np.array(vehicle.damping_quadratic),
    )
    if restoring.enabled:
        params = params.with_restoring(
            restoring.weight_N, restoring.buoyancy_N, restoring.cg_m, restoring.cb_m
        )
    return params


def plant_step_us_median(n: int = 20000) -> float:
    """Median wall time (us) of one :meth:`Plant.step` (6-DOF RK4) with the paper's params.

    Warm-up (JIT compilation and 1000 steps) is excluded; then ``n`` single steps are timed
    one by one with ``time.perf_counter_ns`` and the median is returned. The vehicle is
    driven in surge, heave and yaw with a small disturbance, dt = 0.01 s.

    Args:
        n: number of timed steps (>= 1).

    Returns:
        median step time (us).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    plant = Plant(PlantParams.paper())
    tau = np.array([10.0, 0.0, 5.0, 0.0, 0.0, 1.0])  # N, N, N, N*m, N*m, N*m
    p = np.array([0.5, -0.5, 1.0, 0.1, -0.1, 0.05])  # N, N*m
    vc = np.array([0.1, 0.05, 0.0])  # m/s
    dt = 0.01  # s
    t = 0.0
    for _ in range(1000):
        plant.step(t, dt, tau, p, vc)
        t += dt
    samples = np.empty(n, dtype=np.int64)  # ns
    perf = time.perf_counter_ns
    step = plant.step
    for i in range(n):
        t0 = perf()
        step(t, dt, tau, p, vc)
        samples[i] = perf() - t0
        t += dt
    return float(np.median(samples)) / 1000.0
