"""controller.kinematics: rotations, Euler rates, Jacobian, Coriolis, thruster matrix."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.kinematics import (
    COS_THETA_MIN,
    EulerSingularityError,
    coriolis_from_mass,
    jacobian,
    jacobian_into,
    jacobian_inv,
    jacobian_transpose,
    jacobian_transpose_into,
    rzyx,
    smtrx,
    thruster_matrix,
    tzyx,
)

angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch = st.floats(-1.5, 1.5, allow_nan=False)  # rad, away from +-90 deg


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_smtrx_is_cross_product_and_skew() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        S = smtrx(a)
        np.testing.assert_allclose(S @ b, np.cross(a, b), atol=1e-14)
        np.testing.assert_array_equal(S.T, -S)


def test_smtrx_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"\(3,\)"):
        smtrx([1.0, 2.0])


@pytest.mark.parametrize(
    ("angles", "body", "ned"),
    [
        ((0.0, 0.0, math.pi / 2), [1, 0, 0], [0, 1, 0]),  # yaw 90: forward points east
        ((0.0, 0.0, math.pi / 2), [0, 1, 0], [-1, 0, 0]),  # starboard points south
        ((0.0, math.pi / 2, 0.0), [1, 0, 0], [0, 0, -1]),  # nose up: forward points up
        ((math.pi / 2, 0.0, 0.0), [0, 1, 0], [0, 0, 1]),  # roll 90 stbd down: y points down
        ((0.0, 0.0, math.pi), [1, 0, 0], [-1, 0, 0]),
    ],
)
def test_rzyx_known_rotations(angles: tuple[float, float, float], body: list, ned: list) -> None:
    np.testing.assert_allclose(rzyx(*angles) @ np.array(body, float), ned, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(angle, angle, angle)
def test_rzyx_orthonormal_and_equals_zyx_composition(phi: float, th: float, psi: float) -> None:
    R = rzyx(phi, th, psi)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(R, _rz(psi) @ _ry(th) @ _rx(phi), atol=1e-14)


@settings(max_examples=100, deadline=None)
@given(angle, pitch, angle, st.lists(st.floats(-2, 2), min_size=3, max_size=3))
def test_tzyx_is_consistent_with_rotation_kinematics(
    phi: float, th: float, psi: float, w: list[float]
) -> None:
    """R(Theta)' = R S(omega) when Theta' = T(Theta) omega (Fossen 2011, eq. 2.28)."""
    omega = np.array(w)
    rates = tzyx(phi, th) @ omega
    h = 1e-6
    ang = np.array([phi, th, psi])
    R_dot = (rzyx(*(ang + h * rates)) - rzyx(*(ang - h * rates))) / (2 * h)
    np.testing.assert_allclose(R_dot, rzyx(phi, th, psi) @ smtrx(omega), atol=1e-7)


def test_tzyx_identity_at_level_attitude() -> None:
    np.testing.assert_array_equal(tzyx(0.0, 0.0), np.eye(3))


@pytest.mark.parametrize("theta", [math.pi / 2, -math.pi / 2, math.pi / 2 - 5e-4, 3 * math.pi / 2])
def test_euler_singularity_raises_everywhere(theta: float) -> None:
    eta = np.array([0.0, 0.0, 0.0, 0.1, theta, 0.2])
    out = np.empty((6, 6))
    for call in (
        lambda: tzyx(0.1, theta),
        lambda: jacobian(eta),
        lambda: jacobian_inv(eta),
        lambda: jacobian_transpose(eta),
        lambda: jacobian_into(eta, out),
        lambda: jacobian_transpose_into(eta, out),
    ):
        with pytest.raises(EulerSingularityError, match="singular"):
            call()
    assert issubclass(EulerSingularityError, ValueError)


def test_no_singularity_just_outside_threshold() -> None:
    theta = math.pi / 2 - 2 * COS_THETA_MIN  # |cos| ~ 2e-3
    T = tzyx(0.0, theta)
    assert np.isfinite(T).all()
    assert abs(T[2, 2]) > 400.0


def test_nan_pitch_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="NaN"):
        tzyx(0.0, math.nan)
    with pytest.raises(ValueError, match="NaN"):
        jacobian_into(np.array([0, 0, 0, 0, math.nan, 0.0]), np.empty((6, 6)))


def test_jacobian_blocks_inverse_and_fast_versions() -> None:
    rng = np.random.default_rng(2)
    out = np.full((6, 6), np.nan)
    out_t = np.full((6, 6), np.nan)
    for _ in range(50):
        eta = np.concatenate([rng.normal(size=3), rng.uniform(-1.5, 1.5, size=3)])
        J = jacobian(eta)
        np.testing.assert_array_equal(J[:3, 3:], 0.0)
        np.testing.assert_array_equal(J[3:, :3], 0.0)
        np.testing.assert_allclose(J[:3, :3], rzyx(*eta[3:]), atol=0)
        np.testing.assert_allclose(J[3:, 3:], tzyx(eta[3], eta[4]), atol=0)
        np.testing.assert_allclose(jacobian_inv(eta) @ J, np.eye(6), atol=1e-12)
        assert jacobian_into(eta, out) is out
        np.testing.assert_allclose(out, J, rtol=1e-15, atol=1e-15)
        jacobian_transpose_into(eta, out_t)
        np.testing.assert_allclose(out_t, J.T, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(jacobian_transpose(eta), J.T, atol=0)


def test_jacobian_into_rejects_bad_buffers() -> None:
    with pytest.raises(ValueError, match="out"):
        jacobian_into(np.zeros(6), np.zeros((6, 5)))
    with pytest.raises(ValueError, match="eta"):
        jacobian_into(np.zeros(5), np.zeros((6, 6)))


def _random_spd(rng: np.random.Generator) -> np.ndarray:
    A = rng.normal(size=(6, 6))
    return A @ A.T + 6 * np.eye(6)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_coriolis_does_no_work_general_mass(seed: int) -> None:
    rng = np.random.default_rng(seed)
    M = _random_spd(rng)
    nu = rng.normal(size=6) * 2
    C = coriolis_from_mass(M, nu)
    assert abs(nu @ C @ nu) <= 1e-12 * (1 + np.abs(C).max() * (nu @ nu))
    np.testing.assert_allclose(C + C.T, 0.0, atol=1e-13)


def test_coriolis_diagonal_mass_skew_and_explicit_form() -> None:
    M = np.diag([141.78, 178.51, 159.39, 49.25, 44.0, 57.82])
    rng = np.random.default_rng(3)
    for _ in range(20):
        nu = rng.normal(size=6)
        C = coriolis_from_mass(M, nu)
        np.testing.assert_array_equal(C + C.T, 0.0)
        v, w = nu[:3], nu[3:]
        m, inertia = np.diag(M)[:3], np.diag(M)[3:]
        # Kirchhoff: force w x (M11 v); moment v x (M11 v) (Munk) + w x (M22 w)
        expected = np.concatenate(
            [np.cross(w, m * v), np.cross(v, m * v) + np.cross(w, inertia * w)]
        )
        np.testing.assert_allclose(C @ nu, expected, atol=1e-12)


def test_coriolis_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(6, 6\)"):
        coriolis_from_mass(np.eye(3), np.zeros(6))
    with pytest.raises(ValueError, match=r"\(6,\)"):
        coriolis_from_mass(np.eye(6), np.zeros(3))


def test_thruster_matrix_simple_layout() -> None:
    positions = np.array(
        [
            [0.0, 0.5, 0.0],  # starboard horizontal, pushes forward
            [0.0, -0.5, 0.0],  # port horizontal, pushes forward
            [0.4, 0.0, 0.0],  # front vertical, pushes down
            [0.0, 0.0, 0.2],  # low lateral, pushes starboard
        ]
    )
    directions = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    B = thruster_matrix(positions, directions)
    assert B.shape == (6, 4)
    np.testing.assert_allclose(B[:, 0], [1, 0, 0, 0, 0, -0.5], atol=1e-15)  # yaw to port
    np.testing.assert_allclose(B[:, 1], [1, 0, 0, 0, 0, 0.5], atol=1e-15)
    np.testing.assert_allclose(B[:, 2], [0, 0, 1, 0, -0.4, 0], atol=1e-15)  # nose down
    np.testing.assert_allclose(B[:, 3], [0, 1, 0, -0.2, 0, 0], atol=1e-15)  # roll to port
    # differential surge thrust gives pure yaw
    np.testing.assert_allclose(B @ [1.0, -1.0, 0, 0], [0, 0, 0, 0, 0, -1.0], atol=1e-15)


def test_thruster_matrix_validates_inputs() -> None:
    with pytest.raises(ValueError, match="norm"):
        thruster_matrix([[0.0, 0, 0]], [[1.0, 1.0, 0]])
    with pytest.raises(ValueError, match="shape"):
        thruster_matrix([[0.0, 0, 0]], [[1.0, 0, 0], [0, 1.0, 0]])
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        thruster_matrix([0.0, 0, 0], [1.0, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        thruster_matrix([[math.nan, 0, 0]], [[1.0, 0, 0]])
