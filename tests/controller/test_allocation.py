import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.allocation import ThrustAllocator
from controller.config import load_system_config


@pytest.fixture(scope="module")
def alloc() -> ThrustAllocator:
    c = load_system_config()
    return ThrustAllocator.from_config(c.vehicle, c.allocation)


def fresh() -> ThrustAllocator:
    c = load_system_config()
    return ThrustAllocator.from_config(c.vehicle, c.allocation)


def test_layout_is_fully_actuated(alloc: ThrustAllocator) -> None:
    assert alloc.B.shape == (6, 8)
    assert alloc.rank == 6


def test_feasible_wrench_is_reproduced_exactly(alloc: ThrustAllocator) -> None:
    tau = np.array([20.0, -10.0, 30.0, 2.0, -3.0, 4.0])
    f = alloc.allocate(tau)
    np.testing.assert_allclose(alloc.B @ f, tau, atol=1e-9)
    assert (f <= alloc.f_max).all() and (f >= alloc.f_min).all()
    np.testing.assert_allclose(alloc.scales, 1.0)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-2000.0, 2000.0), min_size=6, max_size=6))
def test_limits_always_respected_and_levels_only_shortened(tau_l: list[float]) -> None:
    a = fresh()
    tau = np.array(tau_l)
    f = a.allocate(tau)
    assert (f <= a.f_max + 1e-9).all() and (f >= a.f_min - 1e-9).all()
    achieved = a.B @ f
    # each priority level is delivered as alpha * its demand: same direction, never bent
    for lv, alpha in zip(a.levels, a.scales, strict=True):
        assert 0.0 <= alpha <= 1.0
        np.testing.assert_allclose(achieved[list(lv)], alpha * tau[list(lv)], atol=1e-6)


def test_infeasible_heave_keeps_attitude_and_sheds_surge() -> None:
    a = fresh()
    # more heave than four vertical thrusters give (4 × 49 N) plus a surge demand
    tau = np.array([80.0, 0.0, 400.0, 0.0, 0.0, 0.0])
    f = a.allocate(tau)
    achieved = a.B @ f
    assert achieved[2] == pytest.approx(196.0, rel=1e-6)  # all the heave there is
    assert abs(achieved[3]) < 1e-9 and abs(achieved[4]) < 1e-9  # no roll/pitch created
    assert achieved[0] == pytest.approx(80.0)  # surge thrusters are independent here


def test_infeasible_surge_is_scaled_not_turned() -> None:
    a = fresh()
    tau = np.array([300.0, 150.0, 0.0, 0.0, 0.0, 0.0])
    f = a.allocate(tau)
    achieved = a.B @ f
    ratio = achieved[1] / achieved[0]
    assert ratio == pytest.approx(0.5, rel=1e-6)  # direction of (surge, sway) preserved
    assert achieved[0] < 300.0
    assert abs(achieved[5]) < 1e-9


def test_yaw_has_priority_over_translation() -> None:
    a = fresh()
    tau = np.array([200.0, 0.0, 0.0, 0.0, 0.0, 30.0])
    f = a.allocate(tau)
    achieved = a.B @ f
    assert achieved[5] == pytest.approx(30.0, rel=1e-6)
    assert 0.0 < achieved[0] < 200.0


def test_plain_clipping_would_have_bent_the_wrench() -> None:
    """The reason for the priorities: clip B⁺τ and the roll/pitch moments appear."""
    a = fresh()
    tau = np.array([0.0, 0.0, 150.0, 20.0, 0.0, 0.0])
    clipped = np.clip(np.linalg.pinv(a.B) @ tau, a.f_min, a.f_max)
    bent = a.B @ clipped
    ours = a.B @ a.allocate(tau)
    assert abs(bent[3] / bent[2] - 20.0 / 150.0) > 1e-3
    # heave and roll share the top level: shortened together, the ratio kept
    assert ours[3] / ours[2] == pytest.approx(20.0 / 150.0, rel=1e-9)
    assert ours[2] <= 150.0 + 1e-9


def test_force_to_speed_uses_forward_and_reverse_coefficients(alloc: ThrustAllocator) -> None:
    f = np.array([49.0, -29.4, 0.0, 12.25, -7.35, 1e-12, -1e-12, 4.9])
    n = alloc.forces_to_speeds(f)
    np.testing.assert_allclose(n[:5], [50.0, -50.0, 0.0, 25.0, -25.0])
    back = ThrustAllocator.speeds_to_forces(n, alloc.ct_fwd, alloc.ct_rev)
    np.testing.assert_allclose(back, f, atol=1e-9)


def test_non_finite_demand_gives_neutral(alloc: ThrustAllocator) -> None:
    f = alloc.allocate(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert (f == 0.0).all()


def test_lost_thruster_is_reallocated_on_the_rest() -> None:
    a = fresh()
    avail = np.ones(8, dtype=bool)
    avail[4] = False  # a vertical thruster
    a.set_available(avail)
    tau = np.array([10.0, 5.0, 40.0, 1.0, -1.0, 2.0])
    f = a.allocate(tau)
    assert f[4] == 0.0
    np.testing.assert_allclose(a.B @ f, tau, atol=1e-9)
    assert a.forces_to_speeds()[4] == 0.0
