"""RanPAC: the streamed ridge on random ReLU features equals the joint one; GCV by brute force."""

import doctest
import pickle

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import baselines.ranpac
from baselines import RanPAC

CALL_SIZES = [11, 1, 60, 4, 90, 34]


def _stream(seed=0, n_features=10):
    rng = np.random.default_rng(seed)
    order = np.array([6, 3, 9, 0, 4, 8, 1, 5, 2, 7])
    centers = rng.normal(size=(10, n_features))
    y = np.concatenate(
        [rng.choice(order[2 * (i % 5) : 2 * (i % 5) + 2], size) for i, size in enumerate(CALL_SIZES)]
    )
    X = centers[y] + 0.7 * rng.normal(size=(y.size, n_features))
    X_test = centers[rng.integers(0, 10, 50)] + 0.7 * rng.normal(size=(50, n_features))
    return X, y, X_test


def _streamed(estimator, X, y, calls=slice(None)):
    bounds = np.cumsum([0, *CALL_SIZES])
    for start, end in list(zip(bounds[:-1], bounds[1:]))[calls]:
        estimator.partial_fit(X[start:end], y[start:end])
    return estimator


@pytest.mark.parametrize("reg", ["gcv", 0.5])
def test_streamed_equals_joint(reg):
    X, y, X_test = _stream()
    streamed = _streamed(RanPAC(n_components=48, reg=reg, random_state=0), X, y)
    joint = RanPAC(n_components=48, reg=reg, random_state=0).fit(X, y)
    assert_array_equal(streamed.projection_, joint.projection_)
    assert_allclose(streamed.gram_, joint.gram_, rtol=1e-12)
    assert_allclose(streamed.cross_, joint.cross_, rtol=1e-12)
    assert streamed.reg_ == joint.reg_
    assert_allclose(streamed.coef_, joint.coef_, rtol=1e-9, atol=1e-9 * np.abs(joint.coef_).max())
    scores = joint.decision_function(X_test)
    assert_allclose(
        streamed.decision_function(X_test), scores, rtol=1e-9, atol=1e-9 * np.abs(scores).max()
    )
    assert_array_equal(streamed.predict(X_test), joint.predict(X_test))


def test_ridge_weights_by_hand():
    X, y, _ = _stream()
    ranpac = _streamed(RanPAC(n_components=24, reg=2.0, random_state=1), X, y)
    features = np.maximum(X @ ranpac.projection_, 0.0)
    targets = (y[:, None] == ranpac.classes_[None, :]).astype(float)
    expected = np.linalg.solve(features.T @ features + 2.0 * np.eye(24), features.T @ targets)
    assert_allclose(ranpac.coef_, expected, rtol=1e-9, atol=1e-12)
    assert ranpac.reg_ == 2.0


def test_gcv_scores_and_choice_by_brute_force():
    X, y, _ = _stream()
    ranpac = _streamed(RanPAC(n_components=24, random_state=2), X, y)
    features = np.maximum(X @ ranpac.projection_, 0.0)
    targets = (y[:, None] == ranpac.classes_[None, :]).astype(float)
    n = X.shape[0]
    grid = 10.0 ** np.arange(-8, 14)
    expected = []
    for reg in grid:
        inverse = np.linalg.inv(features.T @ features + reg * np.eye(24))
        residual = targets - features @ inverse @ features.T @ targets
        dof = np.trace(features @ inverse @ features.T)
        expected.append(np.sum(residual**2) / n / (1 - dof / n) ** 2)
    assert_allclose(ranpac.gcv_scores_, expected, rtol=1e-6)
    assert ranpac.reg_ == grid[np.argmin(expected)]
    # The choice is interior: the grid brackets it.
    assert grid[0] < ranpac.reg_ < grid[-1]


def test_gcv_skips_values_that_use_every_degree_of_freedom():
    # More random features than rows: a tiny ridge interpolates, no residual is left.
    X, y, _ = _stream()
    ranpac = RanPAC(n_components=64, random_state=0).fit(X[:20], y[:20])
    assert np.isinf(ranpac.gcv_scores_[0])
    assert np.isfinite(ranpac.gcv_scores_[-1])
    assert np.isfinite(ranpac.coef_).all()


def test_projection_is_drawn_once_and_frozen():
    X, y, _ = _stream()
    ranpac = _streamed(RanPAC(n_components=16, random_state=3), X, y, calls=slice(0, 2))
    projection = ranpac.projection_.copy()
    _streamed(ranpac, X, y, calls=slice(2, None))
    assert_array_equal(ranpac.projection_, projection)
    assert_array_equal(
        RanPAC(n_components=16, random_state=3).fit(X, y).projection_, projection
    )
    assert ranpac.projection_.shape == (X.shape[1], 16)


def test_pickled_mid_stream_continues_identically():
    X, y, X_test = _stream()
    ranpac = _streamed(RanPAC(n_components=32, random_state=0), X, y, calls=slice(0, 3))
    restored = pickle.loads(pickle.dumps(ranpac))
    _streamed(ranpac, X, y, calls=slice(3, None))
    _streamed(restored, X, y, calls=slice(3, None))
    assert_array_equal(restored.decision_function(X_test), ranpac.decision_function(X_test))


def test_declared_classes_without_rows_are_never_predicted():
    X, y, X_test = _stream()
    ranpac = RanPAC(n_components=32, random_state=0).partial_fit(
        X[y < 5], y[y < 5], classes=np.arange(10)
    )
    assert np.all(np.isneginf(ranpac.decision_function(X_test)[:, 5:]))
    assert_array_equal(ranpac.predict_proba(X_test)[:, 5:], 0.0)
    assert_allclose(ranpac.predict_proba(X_test).sum(axis=1), 1.0)
    assert np.all(ranpac.predict(X_test) < 5)


def test_a_failed_call_changes_nothing():
    X, y, _ = _stream()
    ranpac = _streamed(RanPAC(n_components=16, random_state=0), X, y, calls=slice(0, 3))
    before = pickle.dumps(ranpac)
    with pytest.raises(ValueError, match="features"):
        ranpac.partial_fit(X[:4, :3], y[:4])
    with pytest.raises(ValueError, match="Mix of label input types"):
        ranpac.partial_fit(X[:2], ["a", "b"])
    assert pickle.dumps(ranpac) == before


def test_docstring_examples_run():
    result = doctest.testmod(baselines.ranpac, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0
