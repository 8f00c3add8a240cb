"""The frozen GMM partition and its responsibilities."""

import numpy as np
import pytest

from sklearn_acil._mixture import fit_partition, partition_temperature, responsibilities


def test_temperature_law():
    assert partition_temperature(0.01, 1.0, 8) == 0.09


def test_responsibilities_by_hand():
    centers = np.array([[1.0, 0.0], [0.0, 1.0]])
    X = np.array([[1.0, 0.0]])
    # squared distances 0 and 2: gamma = softmax(0, -2 / T)
    gamma = responsibilities(X, centers, temperature=0.5)
    assert np.allclose(gamma, [[1 / (1 + np.exp(-4.0)), np.exp(-4.0) / (1 + np.exp(-4.0))]])
    assert np.array_equal(responsibilities(X, centers[:1], 0.5), [[1.0]])


def test_partition_uses_at_most_the_distinct_rows_and_warns():
    X = np.repeat(np.eye(3), 4, axis=0)
    with pytest.warns(UserWarning, match="3 distinct row.*n_components=8.*has 3 component"):
        centers = fit_partition(X, 8, np.ones(12), random_state=0)
    assert centers.shape == (3, 3)
    with pytest.warns(UserWarning, match="has 1 component"):
        one = fit_partition(X[:1], 8, np.ones(1), random_state=0)
    assert np.array_equal(one, X[:1])


def test_partition_is_deterministic_under_a_seed():
    X = np.random.default_rng(0).normal(size=(50, 4))
    a = fit_partition(X, 5, np.ones(50), random_state=3)
    b = fit_partition(X, 5, np.ones(50), random_state=3)
    assert np.array_equal(a, b)
