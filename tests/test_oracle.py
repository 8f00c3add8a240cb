"""The estimator against an oracle written from the equations with numpy alone (tests/_oracle.py).

``test_analytic.py`` checks forgetting immunity against a closed form assembled from the
package's own target functions; here nothing of the package's maths is reused, so a
wrong softmax, std, eps_stable, eta or cosine inside the package shows up as a
mismatch. Single-component estimators are compared through the public
``decision_function`` and ``predict_proba`` (Eq. 17 exactly); mixtures through the
Gram and cross statistics of each component, which any mixture logits are built on.
"""

import numpy as np
import pytest
from _oracle import Params, component_statistics, single_component_logits, softmax
from _streams import blobs
from sklearn.random_projection import GaussianRandomProjection

from sklearn_acil import AnalyticClassifier, make_variant

N_CLASSES = 9


def _stream(seed, n_rows=240, n_features=7):
    return blobs(
        n_classes=N_CLASSES, n_rows=n_rows, n_features=n_features, scale=1.0, noise=0.7, seed=seed
    )


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _class_incremental_calls(y, rng, n_tasks=3):
    """Calls of a class-incremental stream, each task's rows split in two calls."""
    calls = []
    for task in np.array_split(np.arange(N_CLASSES), n_tasks):
        rows = rng.permutation(np.flatnonzero(np.isin(y, task)))
        calls.extend(np.array_split(rows, [len(rows) // 3]))
    return calls


def _learn(est, X, y, calls, weights):
    for rows in calls:
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES), sample_weight=weights[rows])
    return est


def _weights(n_rows, seed):
    """Non-integer row weights, a tenth of them zero."""
    rng = np.random.default_rng(seed)
    return np.where(rng.random(n_rows) < 0.1, 0.0, rng.uniform(0.2, 2.5, size=n_rows))


def _student_rows(est, X):
    return X if est.projection_ is None else est.projection_.transform(X)


def _mixture_statistics(est):
    """``(R_k, Q_k)`` the estimator keeps for each component (it stores R with ``solver="cholesky"``)."""
    return [(state.precision, state.cross) for state in est._snapshot.components]


# Every single-component form of the paper, with non-default scalars so that a
# constant hard-coded in the package (kappa 16, T 2, alpha 0.6, reg 0.1) would show.
SINGLE_COMPONENT = {
    "acil": dict(targets="onehot"),
    "acil-kappa": dict(targets="onehot", kappa=5.0, reg=0.3),
    "vanilla": dict(targets="teacher"),
    "vanilla-scalars": dict(targets="teacher", kappa=7.0, temperature=3.0, reg=0.05),
    "uacil": dict(targets="teacher", unscented=True),
    "uacil-alpha": dict(targets="teacher", unscented=True, unscented_alpha=1.3, kappa=9.0),
    "hacil": dict(targets="teacher", hinf_gamma=5.0),
    "u+h": dict(targets="teacher", unscented=True, hinf_gamma=2.0),
    "eta-gmm-one-component": dict(targets="teacher", gmm_scaling=True),
    "slam-one-component": dict(targets="teacher", unscented=True, gmm_scaling=True, hinf_gamma=5.0),
    "onehot-all-factors": dict(targets="onehot", gmm_scaling=True, hinf_gamma=3.0),
}


@pytest.mark.parametrize("name", sorted(SINGLE_COMPONENT))
def test_single_component_logits_equal_equation_17_of_the_oracle(name):
    X, y = _stream(0)
    rng = np.random.default_rng(1)
    calls = _class_incremental_calls(y, rng)
    weights = _weights(len(y), seed=2)
    probe = np.random.default_rng(3).normal(size=(60, X.shape[1]))
    est = _learn(AnalyticClassifier(**SINGLE_COMPONENT[name], solver="cholesky"), X, y, calls, weights)

    precision, cross, learned = component_statistics(
        X, X, y, calls, Params.of(est), np.arange(N_CLASSES), est.partition_centers_, weights
    )
    expected = single_component_logits(probe, precision[0], cross[0], learned, est.kappa)
    assert np.array_equal(est.learned_mask_, learned)
    assert _relative(est.decision_function(probe), expected) < 1e-9
    proba = np.zeros_like(expected)
    proba[:, learned] = softmax(expected[:, learned])
    assert np.allclose(est.predict_proba(probe), proba, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("solver", ["woodbury", "auto"])
@pytest.mark.parametrize("name", ["acil", "uacil-alpha", "slam-one-component"])
def test_every_solver_meets_the_oracle(name, solver):
    X, y = _stream(4)
    calls = [rows for rows in np.array_split(np.random.default_rng(5).permutation(len(y)), 12)]
    weights = _weights(len(y), seed=6)
    est = _learn(AnalyticClassifier(**SINGLE_COMPONENT[name], solver=solver), X, y, calls, weights)
    precision, cross, learned = component_statistics(
        X, X, y, calls, Params.of(est), np.arange(N_CLASSES), est.partition_centers_, weights
    )
    expected = single_component_logits(X, precision[0], cross[0], learned, est.kappa)
    assert _relative(est.decision_function(X), expected) < 1e-9


def test_projected_student_and_raw_teacher_meet_the_oracle():
    X, y = _stream(7, n_features=20)
    calls = _class_incremental_calls(y, np.random.default_rng(8))
    weights = _weights(len(y), seed=9)
    est = make_variant("u+h", projection=GaussianRandomProjection(6, random_state=0), solver="cholesky")
    _learn(est, X, y, calls, weights)
    Z = _student_rows(est, X)
    precision, cross, learned = component_statistics(
        X, Z, y, calls, Params.of(est), np.arange(N_CLASSES), est.partition_centers_, weights
    )
    expected = single_component_logits(Z, precision[0], cross[0], learned, est.kappa)
    assert _relative(est.decision_function(X), expected) < 1e-9


@pytest.mark.parametrize("name", ["gmm-acil", "u+g", "g+h", "slam"])
@pytest.mark.parametrize("n_components", [3, 8])
def test_mixture_component_statistics_equal_the_oracle(name, n_components):
    X, y = _stream(10)
    calls = _class_incremental_calls(y, np.random.default_rng(11), n_tasks=4)
    weights = _weights(len(y), seed=12)
    est = make_variant(name, n_components=n_components, solver="cholesky", random_state=0)
    _learn(est, X, y, calls, weights)
    assert len(est.partition_centers_) == n_components
    precision, cross, learned = component_statistics(
        X, X, y, calls, Params.of(est), np.arange(N_CLASSES), est.partition_centers_, weights
    )
    assert np.array_equal(est.learned_mask_, learned)
    kept = _mixture_statistics(est)
    assert len(kept) == n_components
    for (got_precision, got_cross), want_precision, want_cross in zip(kept, precision, cross):
        assert _relative(got_precision, want_precision) < 1e-12
        assert _relative(got_cross, want_cross) < 1e-12


def test_oracle_is_not_the_package_on_a_hand_computed_call():
    # One call, two orthonormal rows of two classes, unit weights. Teacher: R = 1.1 I,
    # eps = 1.1e-5, so the logits are 16 I; S = 8 I; targets sigmoid(+-8) (Eq. 7-9).
    # Student: R = 0.1 I + I, Q = targets, W = targets / 1.1; cosine logits 16 * W / ||W||.
    X = np.eye(2)
    y = np.array([0, 1])
    est = AnalyticClassifier(targets="teacher", solver="cholesky").fit(X, y)
    high, low = 1 / (1 + np.exp(-8.0)), 1 / (1 + np.exp(8.0))
    norm = np.hypot(high, low)
    expected = 16.0 * np.array([[high, low], [low, high]]) / norm
    precision, cross, learned = component_statistics(
        X, X, y, [np.arange(2)], Params.of(est), np.arange(2), est.partition_centers_
    )
    oracle = single_component_logits(X, precision[0], cross[0], learned, 16.0)
    assert np.allclose(oracle, expected, rtol=1e-12, atol=0)
    binary = expected[:, 1] - expected[:, 0]
    assert np.allclose(est.decision_function(X), binary, rtol=1e-12, atol=0)
