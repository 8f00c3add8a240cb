"""AnalyticClassifier.coef_ and component_coef_: the ridge weights W^T at the current reg."""

import numpy as np
import pytest
from sklearn.preprocessing import normalize
from sklearn.random_projection import GaussianRandomProjection

from sklearn_acil import ACILClassifier, AnalyticClassifier, GMMACILClassifier, make_variant

# Unit rows, so the rows the ridge regression learns are these themselves.
X_HAND = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8], [0.8, -0.6], [-0.6, 0.8]])
Y_HAND = np.array([0, 1, 1, 0, 2])


def _ridge_coef(Z, y, reg):
    """``solve(Z^T Z + reg I, Z^T Y).T`` with one-hot ``Y``."""
    Y = np.eye(len(np.unique(y)))[y]
    return np.linalg.solve(Z.T @ Z + reg * np.eye(Z.shape[1]), Z.T @ Y).T


def _blobs(seed=0, n_rows=90, n_features=6, n_classes=4):
    rng = np.random.default_rng(seed)
    y = rng.integers(0, n_classes, size=n_rows)
    return rng.normal(size=(n_classes, n_features))[y] + 0.5 * rng.normal(size=(n_rows, n_features)), y


@pytest.mark.parametrize("solver", ["auto", "cholesky", "woodbury"])
def test_coef_is_the_closed_form_ridge_solution(solver):
    est = ACILClassifier(reg=0.3, solver=solver)
    est.partial_fit(X_HAND[:3], Y_HAND[:3], classes=[0, 1, 2]).partial_fit(X_HAND[3:], Y_HAND[3:])
    assert est.coef_.shape == (3, 2)
    np.testing.assert_allclose(est.coef_, _ridge_coef(X_HAND, Y_HAND, 0.3), rtol=1e-9, atol=1e-12)


def test_coef_follows_set_params_reg():
    est = ACILClassifier(reg=0.1).fit(X_HAND, Y_HAND)
    before = est.coef_
    est.set_params(reg=2.5)
    np.testing.assert_allclose(est.coef_, _ridge_coef(X_HAND, Y_HAND, 2.5), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(before, _ridge_coef(X_HAND, Y_HAND, 0.1), rtol=1e-9, atol=1e-12)


def test_coef_is_read_only_and_its_writes_cannot_reach_the_state():
    est = ACILClassifier().fit(X_HAND, Y_HAND)
    coef = est.coef_
    with pytest.raises(ValueError, match="read-only"):
        coef[0, 0] = 1.0
    with pytest.raises(ValueError):
        coef.setflags(write=True)
    assert not est.component_coef_.flags.writeable
    assert est.coef_ is not coef  # each read is a fresh array


def test_decision_function_is_cosine_logits_of_coef_on_the_learned_rows():
    X, y = _blobs()
    projection = GaussianRandomProjection(n_components=4, random_state=0)
    est = AnalyticClassifier(projection=projection, kappa=3.0).fit(X, y)
    Z = normalize(est.projection_.transform(X))
    coef = est.coef_
    assert coef.shape == (4, 4)  # (n_classes, the projection's width)
    directions = coef / np.linalg.norm(coef, axis=1, keepdims=True)
    np.testing.assert_allclose(est.decision_function(X), 3.0 * Z @ directions.T, rtol=1e-12, atol=1e-12)


def test_classes_not_learned_have_zero_rows():
    est = ACILClassifier().partial_fit(X_HAND[Y_HAND < 2], Y_HAND[Y_HAND < 2], classes=[0, 1, 2])
    assert np.all(est.coef_[2] == 0.0) and np.all(est.coef_[:2] != 0.0)


def test_coef_of_teacher_targets_is_the_single_student_map():
    X, y = _blobs(seed=1)
    est = make_variant("uacil").fit(X, y)
    np.testing.assert_array_equal(est.coef_, est.component_coef_[0])
    assert not hasattr(est, "intercept_")


def test_mixture_has_no_coef_but_component_coefs():
    X, y = _blobs(seed=2)
    est = GMMACILClassifier(n_components=3, random_state=0).fit(X, y)
    assert not hasattr(est, "coef_")
    with pytest.raises(AttributeError, match="n_components=1"):
        est.coef_
    assert est.component_coef_.shape == (3, 4, 6)


def test_unfitted_estimator_has_no_coef():
    assert not hasattr(ACILClassifier(), "coef_")
    assert not hasattr(ACILClassifier(), "component_coef_")
