"""Targets, scaling factors and cosine logits against small hand computations (Eq. 9-14, 17)."""

import math

import numpy as np
import pytest

from sklearn_acil._targets import (
    cosine_logits,
    l2_rows,
    mix_targets,
    eta_gmm,
    eta_hinf,
    onehot_targets,
    place_columns,
)


def _sigmoid(t):
    return 1.0 / (1.0 + math.exp(-t))


def test_cosine_logits_by_hand():
    # x = (3, 4) has norm 5; the first weight column normalizes to (1, 0), the
    # second (never learned) stays zero.
    X = np.array([[0.6, 0.8]])
    W = np.array([[2.0, 0.0], [0.0, 0.0]])
    assert np.allclose(cosine_logits(X, W, kappa=16.0), [[9.6, 0.0]])


def test_eta_factors_by_hand():
    assert eta_gmm(10, 100) == pytest.approx(1.0 + 0.25 / 1.05, rel=1e-15)
    assert eta_gmm(100, 100) == pytest.approx(1.0 + 0.25 / 1.5, rel=1e-15)
    assert eta_hinf(5.0) == pytest.approx(0.96, rel=1e-15)


def test_softmax_targets_by_hand():
    scaled = np.array([[16.0, 0.0], [0.0, 16.0]]) / 2.0
    targets = mix_targets(scaled)
    assert targets[0, 0] == pytest.approx(_sigmoid(8.0), rel=1e-14)
    assert targets[1, 1] == pytest.approx(_sigmoid(8.0), rel=1e-14)


def test_unscented_targets_by_hand():
    # S = (0, 1) and (2, 1): column 0 has population std 1 (ddof=0), column 1 std 0,
    # so the spread 0.6 * std is (0.6, 0).
    scaled = np.array([[0.0, 1.0], [2.0, 1.0]])
    targets = mix_targets(scaled, spread=np.array([0.6, 0.0]))
    # Row 0: S = (0, 1), S+ = (0.6, 1), S- = (-0.6, 1).
    expected_00 = 0.6 * _sigmoid(-1.0) + 0.2 * _sigmoid(-0.4) + 0.2 * _sigmoid(-1.6)
    # Row 1: S = (2, 1), S+ = (2.6, 1), S- = (1.4, 1).
    expected_10 = 0.6 * _sigmoid(1.0) + 0.2 * _sigmoid(1.6) + 0.2 * _sigmoid(0.4)
    assert targets[0, 0] == pytest.approx(expected_00, rel=1e-14)
    assert targets[1, 0] == pytest.approx(expected_10, rel=1e-14)
    assert np.allclose(targets.sum(axis=1), 1.0)


def test_onehot_and_placement():
    assert np.array_equal(onehot_targets(np.array([2, 0]), 3), [[0, 0, 1], [1, 0, 0]])
    assert np.array_equal(onehot_targets(np.array([2, 0]), 3, as_sparse=True).toarray(), [[0, 0, 1], [1, 0, 0]])
    placed = place_columns(np.array([[0.25, 0.75]]), np.array([1, 3]), 4)
    assert np.array_equal(placed, [[0.0, 0.25, 0.0, 0.75]])


@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1e-160, 1.0, 1e160, 1e200, 1e300])
def test_l2_rows_do_not_overflow_or_underflow(scale):
    X = np.random.default_rng(0).normal(size=(6, 40))
    X[3] = 0.0
    expected = X / np.maximum(np.linalg.norm(X, axis=1, keepdims=True), 1e-300)
    got = l2_rows(X * scale)
    assert np.allclose(got, expected, rtol=1e-14, atol=1e-15)
    assert not got[3].any()


def test_l2_rows_by_hand_at_every_scale():
    X = np.array([[3e200, 4e200], [3.0, 4.0], [3e-200, 4e-200], [0.0, 0.0]])
    got = l2_rows(X)
    assert np.allclose(got[:3], np.tile([0.6, 0.8], (3, 1)), rtol=1e-15, atol=0)
    assert np.array_equal(got[1], [0.6, 0.8])
    assert np.array_equal(got[3], [0.0, 0.0])
