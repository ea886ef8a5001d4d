import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller.control.fuzzy import FuzzyPartition

S_RANGE = (0.5, 0.1, 1.0, 0.2, 0.3, 2.0)


def test_partition_sums_to_one_everywhere() -> None:
    fz = FuzzyPartition(S_RANGE, 13)
    for s in np.linspace(-5.0, 5.0, 1001):
        w = fz.weights(np.full(6, s) * np.array(S_RANGE))
        assert w.shape == (6, 13)
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
        assert (w >= 0.0).all()
        # at most two neighbouring rules fire
        assert ((w > 0.0).sum(axis=1) <= 2).all()


@given(st.lists(st.floats(-1e6, 1e6), min_size=6, max_size=6))
def test_partition_sums_to_one_property(s: list[float]) -> None:
    fz = FuzzyPartition(S_RANGE, 13)
    np.testing.assert_allclose(fz.weights(np.array(s)).sum(axis=1), 1.0, atol=1e-12)


def test_each_rule_value_is_hit_at_its_centre() -> None:
    fz = FuzzyPartition(S_RANGE, 13)
    theta = np.random.default_rng(1).normal(size=(6, 13))
    k = np.zeros(6, dtype=np.intp)
    a = np.zeros(6)
    out = np.zeros(6)
    centres = fz.centres
    assert centres.shape == (6, 13)
    np.testing.assert_allclose(centres[:, 0], -np.array(S_RANGE))
    np.testing.assert_allclose(centres[:, -1], np.array(S_RANGE))
    for r in range(13):
        fz.locate(centres[:, r], k, a)
        fz.evaluate(theta, k, a, out)
        np.testing.assert_allclose(out, theta[:, r], atol=1e-12)
        w = fz.weights(centres[:, r])
        np.testing.assert_allclose(w[:, r], 1.0, atol=1e-12)


def test_shoulders_hold_outer_value_beyond_universe() -> None:
    fz = FuzzyPartition(S_RANGE, 13)
    theta = np.arange(6 * 13, dtype=float).reshape(6, 13)
    k = np.zeros(6, dtype=np.intp)
    a = np.zeros(6)
    out = np.zeros(6)
    fz.locate(np.full(6, 1e9), k, a)
    fz.evaluate(theta, k, a, out)
    np.testing.assert_allclose(out, theta[:, -1])
    fz.locate(np.full(6, -1e9), k, a)
    fz.evaluate(theta, k, a, out)
    np.testing.assert_allclose(out, theta[:, 0])


def test_midpoint_interpolates_linearly() -> None:
    fz = FuzzyPartition((1.0,) * 6, 3)  # centres -1, 0, 1
    theta = np.tile(np.array([0.0, 2.0, 10.0]), (6, 1))
    k = np.zeros(6, dtype=np.intp)
    a = np.zeros(6)
    out = np.zeros(6)
    fz.locate(np.full(6, 0.25), k, a)
    fz.evaluate(theta, k, a, out)
    np.testing.assert_allclose(out, 2.0 + 0.25 * 8.0)


def test_update_distributes_by_firing_strength() -> None:
    fz = FuzzyPartition((1.0,) * 6, 3)
    theta = np.zeros((6, 3))
    k = np.zeros(6, dtype=np.intp)
    a = np.zeros(6)
    fz.locate(np.full(6, -0.25), k, a)  # between rule 0 (w .25) and rule 1 (w .75)
    fz.update(theta, k, a, np.full(6, 4.0))
    np.testing.assert_allclose(theta[:, 0], 1.0)
    np.testing.assert_allclose(theta[:, 1], 3.0)
    np.testing.assert_allclose(theta[:, 2], 0.0)
