"""Marine-craft kinematics for the Ariana-I ROV (pure functions, no state).

Frames and conventions (Fossen 2011, *Handbook of Marine Craft Hydrodynamics and Motion
Control*, Wiley, ch. 2-3; same names as his PythonVehicleSimulator ``gnc.py``):

- NED: x north, y east, z down (m).  Body: x forward, y starboard, z down (m).
- ``eta = [x, y, z, phi, theta, psi]``: NED position (m) and zyx Euler angles (rad).
- ``nu = [u, v, w, p, q, r]``: body linear (m/s) and angular (rad/s) velocity.
- ``eta_dot = J(eta) @ nu`` with ``J = blockdiag(R(phi, theta, psi), T(phi, theta))``
  (Fossen 2011, eq. 2.40).

Two families of functions are provided:

- reference functions returning new arrays (``smtrx``, ``rzyx``, ``tzyx``, ``jacobian``,
  ``jacobian_inv``, ``coriolis_from_mass``, ``thruster_matrix``): readable numpy, the
  ground truth of the tests;
- hot-path functions filling preallocated arrays (``jacobian_into``,
  ``jacobian_transpose_into``), backed by numba kernels (about 1 us a call). The
  ``*_nb`` kernels are also used inside the jitted plant (``hil_sim.plant``); they return a
  status code instead of raising, because the exception is raised outside jitted code.

``T(theta)`` is singular at ``theta = +-90 deg``: every function that needs ``T`` raises
:class:`EulerSingularityError` when ``|cos(theta)| < COS_THETA_MIN`` instead of returning
``inf``/``NaN``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

__all__ = [
    "COS_THETA_MIN",
    "STATUS_EULER_SINGULAR",
    "STATUS_OK",
    "EulerSingularityError",
    "coriolis_from_mass",
    "jacobian",
    "jacobian_into",
    "jacobian_inv",
    "jacobian_transpose",
    "jacobian_transpose_into",
    "nominal_accel_nb",
    "rzyx",
    "smtrx",
    "thruster_matrix",
    "tzyx",
    "wrap_to_pi",
]

FloatArray = npt.NDArray[np.float64]

COS_THETA_MIN: float = 1.0e-3
"""Smallest admissible ``|cos(theta)|`` (dimensionless) for the Euler-rate matrix ``T``.

``|cos(theta)| < 1e-3`` means ``theta`` within about 1.0e-3 rad (0.057 deg) of +-90 deg,
where ``1/cos(theta)`` would exceed 1000 (T entries > 1000 rad/s per rad/s). Closer than
that the Euler-angle representation is declared singular.
"""

UNIT_VECTOR_TOL: float = 1.0e-6
"""Tolerance (dimensionless) on ``| ||d|| - 1 |`` for thruster direction vectors."""

STATUS_OK: int = 0
"""Kernel status: success."""
STATUS_EULER_SINGULAR: int = 1
"""Kernel status: ``|cos(theta)| < COS_THETA_MIN`` (output left unspecified)."""


def wrap_to_pi(angle_rad: float) -> float:
    """Wrap an angle to (−π, π] (rad)."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


class EulerSingularityError(ValueError):
    """The pitch angle is too close to +-90 deg for the zyx Euler-angle kinematics.

    Raised instead of producing ``inf``/``NaN`` (Fossen 2011, sec. 2.2.1: ``T(theta)`` is
    undefined at ``theta = +-pi/2``).
    """


def _singularity_message(theta_rad: float) -> str:
    return (
        f"Euler-angle singularity: pitch theta = {theta_rad!r} rad "
        f"({math.degrees(theta_rad):.4f} deg) gives |cos(theta)| = {abs(math.cos(theta_rad)):.3e}"
        f" < COS_THETA_MIN = {COS_THETA_MIN:.1e}; the zyx Euler-rate matrix T(theta) is "
        "singular at theta = +-90 deg (use quaternions for such attitudes)"
    )


def _as_vector(a: npt.ArrayLike, n: int, name: str) -> FloatArray:
    v = np.asarray(a, dtype=np.float64)
    if v.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {v.shape}")
    return v


def smtrx(a: npt.ArrayLike) -> FloatArray:
    """Skew-symmetric cross-product matrix ``S(a)`` with ``S(a) @ b == np.cross(a, b)``.

    Fossen 2011, eq. 2.9 (``Smtrx`` in PythonVehicleSimulator).

    Args:
        a: vector (3,), any unit (the result has the unit of ``a``).

    Returns:
        ``S(a)`` (3, 3), ``S(a).T == -S(a)``.
    """
    x, y, z = _as_vector(a, 3, "a")
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rzyx(phi: float, theta: float, psi: float) -> FloatArray:
    """Rotation matrix ``R`` from body to NED for zyx Euler angles.

    ``v_ned = R @ v_body``. Fossen 2011, eq. 2.18 (``Rzyx`` in PythonVehicleSimulator).

    Args:
        phi: roll (rad).
        theta: pitch (rad).
        psi: yaw (rad).

    Returns:
        ``R`` (3, 3), orthonormal with ``det(R) = 1``; defined for all angles.
    """
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
            [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
            [-sth, cth * sphi, cth * cphi],
        ]
    )


def tzyx(phi: float, theta: float) -> FloatArray:
    """Euler-rate matrix ``T`` mapping body angular rates to zyx Euler-angle rates.

    ``[phi_dot, theta_dot, psi_dot] = T @ [p, q, r]`` (rad/s). Fossen 2011, eq. 2.29
    (``Tzyx`` in PythonVehicleSimulator).

    Args:
        phi: roll (rad).
        theta: pitch (rad).

    Returns:
        ``T`` (3, 3), dimensionless.

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN``.
    """
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    if not abs(cth) >= COS_THETA_MIN:  # also catches NaN
        if math.isnan(theta):
            raise ValueError("tzyx: pitch theta is NaN")
        raise EulerSingularityError(_singularity_message(theta))
    return np.array(
        [
            [1.0, sphi * sth / cth, cphi * sth / cth],
            [0.0, cphi, -sphi],
            [0.0, sphi / cth, cphi / cth],
        ]
    )


def jacobian(eta: npt.ArrayLike) -> FloatArray:
    """Kinematic Jacobian ``J(eta) = blockdiag(R, T)`` with ``eta_dot = J @ nu``.

    Fossen 2011, eq. 2.40.

    Args:
        eta: ``[x, y, z, phi, theta, psi]`` (m, m, m, rad, rad, rad), shape (6,). The
            position part is not used.

    Returns:
        ``J`` (6, 6); maps body velocity (m/s, rad/s) to NED rates (m/s, rad/s).

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN``.
    """
    e = _as_vector(eta, 6, "eta")
    J = np.zeros((6, 6))
    J[:3, :3] = rzyx(e[3], e[4], e[5])
    J[3:, 3:] = tzyx(e[3], e[4])
    return J


def jacobian_inv(eta: npt.ArrayLike) -> FloatArray:
    """Inverse Jacobian ``J(eta)^-1 = blockdiag(R^T, T^-1)`` with ``nu = J^-1 @ eta_dot``.

    Uses the closed forms ``R^-1 = R^T`` and (Fossen 2011, eq. 2.30)
    ``T^-1 = [[1, 0, -s(theta)], [0, c(phi), c(theta) s(phi)], [0, -s(phi), c(theta) c(phi)]]``.

    Args:
        eta: ``[x, y, z, phi, theta, psi]`` (m, rad), shape (6,).

    Returns:
        ``J^-1`` (6, 6); maps NED rates (m/s, rad/s) to body velocity (m/s, rad/s).

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN`` (``T^-1`` itself is
            finite there but singular, so ``J`` would not be invertible).
    """
    e = _as_vector(eta, 6, "eta")
    phi, theta = float(e[3]), float(e[4])
    cth = math.cos(theta)
    if not abs(cth) >= COS_THETA_MIN:
        if math.isnan(theta):
            raise ValueError("jacobian_inv: pitch theta is NaN")
        raise EulerSingularityError(_singularity_message(theta))
    cphi, sphi, sth = math.cos(phi), math.sin(phi), math.sin(theta)
    Ji = np.zeros((6, 6))
    Ji[:3, :3] = rzyx(phi, theta, e[5]).T
    Ji[3:, 3:] = np.array([[1.0, 0.0, -sth], [0.0, cphi, cth * sphi], [0.0, -sphi, cth * cphi]])
    return Ji


def jacobian_transpose(eta: npt.ArrayLike) -> FloatArray:
    """``J(eta)^T`` (6, 6): maps an NED generalised force to a body wrench, ``tau = J^T tau_bar``.

    Args:
        eta: ``[x, y, z, phi, theta, psi]`` (m, rad), shape (6,).

    Returns:
        ``J^T`` (6, 6); maps (N, N*m per rad) in NED/Euler coordinates to (N, N*m) in body.

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN``.
    """
    return jacobian(eta).T.copy()


def coriolis_from_mass(M: npt.ArrayLike, nu: npt.ArrayLike) -> FloatArray:
    """Coriolis-centripetal matrix ``C(nu)`` from a 6x6 mass matrix (Fossen's ``m2c``).

    Fossen 2011, eq. 3.46 / Thm 3.2 (parametrisation of Sagatun and Fossen):
    with ``M`` symmetric and ``nu = [nu1, nu2]`` (linear, angular),

        ``C = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]]``.

    ``C`` is skew-symmetric for every ``nu`` (``C + C^T = 0``), so ``nu^T C nu = 0``: it does
    no work. ``M`` is symmetrised (``(M + M^T)/2``) as in Fossen's ``m2c``, since added-mass
    data are often slightly unsymmetric.

    Args:
        M: mass matrix (6, 6) (kg, kg*m, kg*m^2 blocks).
        nu: body velocity ``[u, v, w, p, q, r]`` (m/s, rad/s), shape (6,).

    Returns:
        ``C(nu)`` (6, 6); ``C @ nu`` is in (N, N*m).
    """
    Mm = np.asarray(M, dtype=np.float64)
    if Mm.shape != (6, 6):
        raise ValueError(f"M must have shape (6, 6), got {Mm.shape}")
    n = _as_vector(nu, 6, "nu")
    Ms = 0.5 * (Mm + Mm.T)
    a = Ms[:3, :3] @ n[:3] + Ms[:3, 3:] @ n[3:]
    b = Ms[3:, :3] @ n[:3] + Ms[3:, 3:] @ n[3:]
    C = np.zeros((6, 6))
    C[:3, 3:] = -smtrx(a)
    C[3:, :3] = -smtrx(a)
    C[3:, 3:] = -smtrx(b)
    return C


def thruster_matrix(positions_m: npt.ArrayLike, directions: npt.ArrayLike) -> FloatArray:
    """Thrust configuration matrix ``B`` (6, n) with ``tau = B @ f`` (Fossen 2011, sec. 12.3).

    Column ``i`` is ``[d_i; r_i x d_i]``: the body wrench (N, N*m) of a unit force (1 N)
    along ``d_i`` applied at ``r_i``. Body frame: x forward, y starboard, z down.

    Args:
        positions_m: thruster positions ``r_i`` relative to the body origin (m), shape (n, 3).
        directions: unit thrust directions ``d_i`` (dimensionless), shape (n, 3); positive
            thrust pushes the vehicle along ``d_i``.

    Returns:
        ``B`` (6, n): rows 0-2 in N per N, rows 3-5 in N*m per N (= m).

    Raises:
        ValueError: on shape mismatch, non-finite entries, or a direction whose norm differs
            from 1 by more than ``UNIT_VECTOR_TOL``.
    """
    r = np.asarray(positions_m, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 1:
        raise ValueError(f"positions_m must have shape (n, 3) with n >= 1, got {r.shape}")
    if d.shape != r.shape:
        raise ValueError(f"directions must have shape {r.shape} like positions_m, got {d.shape}")
    if not (np.isfinite(r).all() and np.isfinite(d).all()):
        raise ValueError("positions_m and directions must be finite")
    norms = np.linalg.norm(d, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > UNIT_VECTOR_TOL)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"directions[{i}] = {d[i].tolist()} has norm {norms[i]:.9g}; unit vectors required"
        )
    B = np.empty((6, r.shape[0]))
    B[:3, :] = d.T
    B[3:, :] = np.cross(r, d).T
    return B


# ---------------------------------------------------------------------------------------
# numba kernels (hot path). They never raise: they return STATUS_* codes.
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def jacobian_into_nb(phi: float, theta: float, psi: float, out: FloatArray) -> int:
    """Fill ``out`` (6, 6) with ``J(eta)``; return a STATUS_* code (numba kernel)."""
    cth = math.cos(theta)
    if not abs(cth) >= COS_THETA_MIN:
        return STATUS_EULER_SINGULAR
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    sth = math.sin(theta)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    for i in range(6):
        for j in range(6):
            out[i, j] = 0.0
    out[0, 0] = cpsi * cth
    out[0, 1] = -spsi * cphi + cpsi * sth * sphi
    out[0, 2] = spsi * sphi + cpsi * cphi * sth
    out[1, 0] = spsi * cth
    out[1, 1] = cpsi * cphi + sphi * sth * spsi
    out[1, 2] = -cpsi * sphi + sth * spsi * cphi
    out[2, 0] = -sth
    out[2, 1] = cth * sphi
    out[2, 2] = cth * cphi
    out[3, 3] = 1.0
    out[3, 4] = sphi * sth / cth
    out[3, 5] = cphi * sth / cth
    out[4, 4] = cphi
    out[4, 5] = -sphi
    out[5, 4] = sphi / cth
    out[5, 5] = cphi / cth
    return STATUS_OK


@njit(cache=True)
def jacobian_transpose_into_nb(phi: float, theta: float, psi: float, out: FloatArray) -> int:
    """Fill ``out`` (6, 6) with ``J(eta)^T``; return a STATUS_* code (numba kernel)."""
    status = jacobian_into_nb(phi, theta, psi, out)
    if status != STATUS_OK:
        return status
    for i in range(6):
        for j in range(i + 1, 6):
            tmp = out[i, j]
            out[i, j] = out[j, i]
            out[j, i] = tmp
    return STATUS_OK


def _check_into_args(eta: FloatArray, out: FloatArray) -> None:
    if eta.shape != (6,):
        raise ValueError(f"eta must have shape (6,), got {eta.shape}")
    if out.shape != (6, 6) or out.dtype != np.float64:
        raise ValueError(f"out must be a float64 (6, 6) array, got {out.dtype} {out.shape}")


def jacobian_into(eta: FloatArray, out: FloatArray) -> FloatArray:
    """Fill the preallocated ``out`` (6, 6) float64 with ``J(eta)`` and return it.

    Hot-path version of :func:`jacobian` (no allocation, about 1 us). Same units and maths.

    Args:
        eta: ``[x, y, z, phi, theta, psi]`` (m, rad), shape (6,).
        out: float64 array (6, 6), overwritten.

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN`` (``out`` then unspecified).
        ValueError: on wrong shapes/dtype or NaN pitch.
    """
    _check_into_args(eta, out)
    phi, theta, psi = float(eta[3]), float(eta[4]), float(eta[5])
    if jacobian_into_nb(phi, theta, psi, out) != STATUS_OK:
        if math.isnan(theta):
            raise ValueError("jacobian_into: pitch theta is NaN")
        raise EulerSingularityError(_singularity_message(theta))
    return out


def jacobian_transpose_into(eta: FloatArray, out: FloatArray) -> FloatArray:
    """Fill the preallocated ``out`` (6, 6) float64 with ``J(eta)^T`` and return it.

    Hot-path version of :func:`jacobian_transpose`: the controller's
    ``tau_body = J^T @ tau_bar`` (N, N*m). No allocation, about 1 us.

    Raises:
        EulerSingularityError: if ``|cos(theta)| < COS_THETA_MIN``.
        ValueError: on wrong shapes/dtype or NaN pitch.
    """
    _check_into_args(eta, out)
    phi, theta, psi = float(eta[3]), float(eta[4]), float(eta[5])
    if jacobian_transpose_into_nb(phi, theta, psi, out) != STATUS_OK:
        if math.isnan(theta):
            raise ValueError("jacobian_transpose_into: pitch theta is NaN")
        raise EulerSingularityError(_singularity_message(theta))
    return out


# ---------------------------------------------------------------------------------------
# the nominal decoupled dynamics, for the estimator's process model and the laws' priors
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def nominal_accel_nb(
    eta: FloatArray,
    eta_dot: FloatArray,
    tau: FloatArray,
    mass: FloatArray,
    d_lin: FloatArray,
    d_quad: FloatArray,
    J: FloatArray,
    nu: FloatArray,
    out: FloatArray,
) -> int:
    """Earth-frame acceleration η̈ (6,) the nominal model gives for the body wrench ``tau``
    (N, N·m) at ``eta`` (m, rad) and ``eta_dot`` (m/s, rad/s); ``J`` (6, 6) and ``nu`` (6,)
    are scratch.

    ``ν = J⁻¹ η̇``; ``M ν̇ = τ − C(ν)ν − D(ν)ν`` with the diagonal nominal ``M`` (``mass``),
    ``C`` from ``M`` (Fossen's m2c) and ``D(ν)ν = d_lin ν + d_quad ν|ν|``; then
    ``η̈₁ = R (ν̇₁ + ω × ν₁)`` and ``η̈₂ = T ν̇₂`` (the small ``Ṫ ω`` is left to ``d``).
    Returns a STATUS_* code (``out`` untouched unless OK).
    """
    status = jacobian_into_nb(eta[3], eta[4], eta[5], J)
    if status != STATUS_OK:
        return status
    sphi = math.sin(eta[3])
    cphi = math.cos(eta[3])
    sth = math.sin(eta[4])
    cth = math.cos(eta[4])
    for k in range(3):  # ν₁ = Rᵀ η̇₁
        nu[k] = J[0, k] * eta_dot[0] + J[1, k] * eta_dot[1] + J[2, k] * eta_dot[2]
    nu[3] = eta_dot[3] - sth * eta_dot[5]  # ω = T⁻¹ η̇₂
    nu[4] = cphi * eta_dot[4] + cth * sphi * eta_dot[5]
    nu[5] = -sphi * eta_dot[4] + cth * cphi * eta_dot[5]
    u, v, w, p, q, r = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    a0, a1, a2 = mass[0] * u, mass[1] * v, mass[2] * w
    b0, b1, b2 = mass[3] * p, mass[4] * q, mass[5] * r
    # −C(ν)ν = [a × ω; a × ν₁ + b × ω]
    f0 = a1 * r - a2 * q
    f1 = a2 * p - a0 * r
    f2 = a0 * q - a1 * p
    f3 = (a1 * w - a2 * v) + (b1 * r - b2 * q)
    f4 = (a2 * u - a0 * w) + (b2 * p - b0 * r)
    f5 = (a0 * v - a1 * u) + (b0 * q - b1 * p)
    acc0 = (tau[0] + f0 - d_lin[0] * u - d_quad[0] * u * abs(u)) / mass[0] + (q * w - r * v)
    acc1 = (tau[1] + f1 - d_lin[1] * v - d_quad[1] * v * abs(v)) / mass[1] + (r * u - p * w)
    acc2 = (tau[2] + f2 - d_lin[2] * w - d_quad[2] * w * abs(w)) / mass[2] + (p * v - q * u)
    al0 = (tau[3] + f3 - d_lin[3] * p - d_quad[3] * p * abs(p)) / mass[3]
    al1 = (tau[4] + f4 - d_lin[4] * q - d_quad[4] * q * abs(q)) / mass[4]
    al2 = (tau[5] + f5 - d_lin[5] * r - d_quad[5] * r * abs(r)) / mass[5]
    for k in range(3):
        out[k] = J[k, 0] * acc0 + J[k, 1] * acc1 + J[k, 2] * acc2
        out[3 + k] = J[3 + k, 3] * al0 + J[3 + k, 4] * al1 + J[3 + k, 5] * al2
    return STATUS_OK
