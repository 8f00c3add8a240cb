"""Tests of Vanilla DA (Eq. 1-2) and Analytic A-DDA (Eq. 1-6)."""

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sklearn_acil import AnalyticDomainAdapter, MomentAligner
from sklearn_acil.alignment._moments import _moment_align, _source_moments
from sklearn_acil.alignment._task import _class_prototypes, _geometric_projection


def _stream(seed=0, n_tasks=3, n_rows=60, n_features=5):
    rng = np.random.default_rng(seed)
    calls = []
    for task in range(n_tasks):
        X = rng.normal(2.0 * task, 1.0 + task, size=(n_rows, n_features))
        y = rng.integers(3 * task, 3 * task + 3, size=n_rows)
        calls.append((X, y))
    return calls


def test_moment_alignment_matches_hand_computation():
    # Task 1: mean (1, 2), population variance (1, 4). Task 2: mean (12, 1),
    # variance (4, 0). Eq. 2, feature 0: 1 +- 2 * sqrt((1 + eps) / (4 + eps));
    # feature 1 is constant in task 2, so it lands on the task-1 mean 2.
    eps = 0.25
    task1 = np.array([[0.0, 0.0], [2.0, 4.0]])
    task2 = np.array([[10.0, 1.0], [14.0, 1.0]])
    aligner = MomentAligner(eps=eps)
    aligner.partial_fit(task1)
    assert_array_equal(aligner.reference_mean_, [1.0, 2.0])
    assert_array_equal(aligner.reference_var_, [1.0, 4.0])
    step = 2.0 * np.sqrt(1.25 / 4.25)
    expected = np.array([[1.0 - step, 2.0], [1.0 + step, 2.0]])
    assert_allclose(aligner.partial_fit_transform(task2), expected, rtol=1e-12)


def test_source_moments_add_eps_once_and_use_population_variance():
    X = np.array([[1.0], [3.0], [8.0]])
    mean, var = _source_moments(X, eps=0.5)
    assert_allclose(mean, [4.0])
    assert_allclose(var, [((9.0 + 1.0 + 16.0) / 3.0) + 0.5])
    # Eq. 2 adds eps to the reference variance itself.
    out = _moment_align(X, mean, var, np.array([0.0]), np.array([1.5]), eps=0.5)
    assert_allclose(out, (X - 4.0) / np.sqrt(var) * np.sqrt(2.0))


def test_prototypes_match_hand_computation():
    X = np.array([[0.0, 0.0], [2.0, 2.0], [5.0, 1.0]])
    y = np.array(["b", "b", "a"])
    assert_array_equal(_class_prototypes(X, y), [[5.0, 1.0], [1.0, 1.0]])


def test_geometric_projection_matches_hand_computation():
    # Prototypes (1, 0), (-1, 0): Sigma_proto = diag(1, 0) (Eq. 4), so Eq. 5 gives
    # diag(1 - alpha + alpha / (1 + reg), 1 - alpha).
    alpha, reg = 0.01, 0.1
    P = _geometric_projection(np.array([[1.0, 0.0], [-1.0, 0.0]]), alpha, reg)
    assert_allclose(P, np.diag([1 - alpha + alpha / (1 + reg), 1 - alpha]), rtol=1e-12)


def test_geometric_projection_equals_direct_d_by_d_formula():
    rng = np.random.default_rng(1)
    prototypes = rng.normal(size=(7, 12))
    alpha, reg = 0.3, 0.1
    centred = prototypes - prototypes.mean(axis=0)
    sigma = centred.T @ centred / 7  # Eq. 4
    identity = np.eye(12)
    direct = identity + alpha * (sigma @ np.linalg.inv(sigma + reg * identity) - identity)
    assert_allclose(_geometric_projection(prototypes, alpha, reg), direct, atol=1e-12)


def test_adda_matches_hand_computation():
    base = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    eps, alpha, reg = 1e-5, 0.01, 0.1
    adda = AnalyticDomainAdapter(alpha=alpha, reg=reg, eps=eps)
    # Task 1 has mean 0 and variance 1 per feature.
    assert_array_equal(adda.partial_fit_transform(base, [0, 1, 0, 1]), base)
    # Task 2 = 3 * base + 5: moment alignment scales base by f (Eq. 1-2); the
    # prototypes of labels 2, 3 are (+-f, 0); Eq. 4-6 then scale feature 0 by
    # 1 - alpha + alpha f^2 / (f^2 + reg) and feature 1 by 1 - alpha.
    f = 3.0 * np.sqrt((1.0 + eps) / (9.0 + eps))
    out = adda.partial_fit_transform(3.0 * base + 5.0, [2, 2, 3, 3])
    scale = np.array([1 - alpha + alpha * f**2 / (f**2 + reg), 1 - alpha])
    assert_allclose(out, f * base * scale, rtol=1e-12)
    assert_allclose(adda.geometric_projection_, np.diag(scale), atol=1e-12)


@pytest.mark.parametrize("Estimator", [MomentAligner, AnalyticDomainAdapter])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_first_call_is_identity_and_dtype_is_kept(Estimator, dtype):
    X, y = _stream()[0]
    X = X.astype(dtype)
    est = Estimator()
    out = est.partial_fit_transform(X, y)
    assert out.dtype == dtype
    assert_array_equal(out, X)
    X2, y2 = _stream()[1]
    assert est.partial_fit_transform(X2.astype(dtype), y2).dtype == dtype
    assert est.transform(X2.astype(dtype)).dtype == dtype


@pytest.mark.parametrize("Estimator", [MomentAligner, AnalyticDomainAdapter])
def test_transform_is_identity_by_default(Estimator):
    est = Estimator()
    for X, y in _stream():
        est.partial_fit(X, y)
    X_test = np.random.default_rng(5).normal(7.0, 4.0, size=(20, 5))
    assert_array_equal(est.transform(X_test), X_test)
    assert est.n_calls_ == 3


def test_later_calls_are_aligned_to_task1_moments():
    calls = _stream()
    aligner = MomentAligner()
    reference = aligner.partial_fit_transform(*calls[0])
    for X, y in calls[1:]:
        out = aligner.partial_fit_transform(X, y)
        assert_allclose(out.mean(axis=0), reference.mean(axis=0), atol=1e-10)
        assert_allclose(out.var(axis=0), reference.var(axis=0), rtol=1e-4)
    # The reference stays task 1's.
    assert_allclose(aligner.reference_mean_, calls[0][0].mean(axis=0))


@pytest.mark.parametrize("Estimator", [MomentAligner, AnalyticDomainAdapter])
def test_batch_inference_aligns_given_rows(Estimator):
    calls = _stream()
    est = Estimator(inference="batch")
    for X, y in calls:
        est.partial_fit(X, y)
    X_test = np.random.default_rng(5).normal(7.0, 4.0, size=(50, 5))
    out = est.transform(X_test)
    moment_aligned = MomentAligner(inference="batch").fit(calls[0][0]).transform(X_test)
    assert_allclose(moment_aligned.mean(axis=0), calls[0][0].mean(axis=0), atol=1e-10)
    if Estimator is MomentAligner:
        assert_allclose(out, moment_aligned)
    else:
        assert_allclose(out, moment_aligned @ est.geometric_projection_.T)


def test_fit_drops_the_stream():
    calls = _stream()
    est = AnalyticDomainAdapter()
    for X, y in calls:
        est.partial_fit(X, y)
    X, y = calls[2]
    assert_array_equal(est.fit_transform(X, y), X)
    assert est.n_calls_ == 1
    assert_allclose(est.reference_mean_, X.mean(axis=0))
    assert_array_equal(est.geometric_projection_, np.eye(5))


def _state(est):
    return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(est).items()}


def _assert_same_state(before, est):
    after = vars(est)
    assert before.keys() == after.keys()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            assert_array_equal(value, after[key])
        else:
            assert value == after[key]


@pytest.mark.parametrize("Estimator", [MomentAligner, AnalyticDomainAdapter])
def test_failed_call_leaves_state_unchanged(Estimator):
    calls = _stream()
    est = Estimator()
    fresh = _state(est)
    bad = calls[0][0].copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        est.partial_fit(pd.DataFrame(bad, columns=list("abcde")), calls[0][1])
    _assert_same_state(fresh, est)

    est.partial_fit(*calls[0])
    before = _state(est)
    with pytest.raises(ValueError, match="features"):
        est.partial_fit(calls[1][0][:, :3], calls[1][1])
    _assert_same_state(before, est)
    with pytest.raises(ValueError, match="NaN"):
        est.fit(bad, calls[1][1])
    _assert_same_state(before, est)


def test_adda_requires_classification_labels():
    adda = AnalyticDomainAdapter()
    X, y = _stream()[0]
    with pytest.raises(ValueError, match="requires y"):
        adda.partial_fit(X)
    with pytest.raises(ValueError, match="Unknown label type"):
        adda.partial_fit(X, np.linspace(0, 1, len(X)))
    assert not hasattr(adda, "n_calls_")


def test_partial_fit_transform_follows_set_output():
    X, y = _stream()[0]
    frame = pd.DataFrame(X, columns=[f"f{i}" for i in range(5)])
    adda = AnalyticDomainAdapter().set_output(transform="pandas")
    out = adda.partial_fit_transform(frame, y)
    assert isinstance(out, pd.DataFrame)
    assert list(out.columns) == list(frame.columns)
    out2 = adda.partial_fit_transform(frame + 1.0, y + 10)
    assert isinstance(out2, pd.DataFrame)
    assert_array_equal(adda.get_feature_names_out(), frame.columns)


@pytest.mark.parametrize("Estimator", [MomentAligner, AnalyticDomainAdapter])
def test_pickle_mid_stream_continues_identically(Estimator):
    import pickle

    calls = _stream()
    est = Estimator(inference="batch")
    est.partial_fit(*calls[0])
    copy = pickle.loads(pickle.dumps(est))
    for X, y in calls[1:]:
        assert_array_equal(est.partial_fit_transform(X, y), copy.partial_fit_transform(X, y))
    assert_array_equal(est.transform(calls[0][0]), copy.transform(calls[0][0]))


@pytest.mark.parametrize("Estimator", [MomentAligner, AnalyticDomainAdapter])
def test_single_row_calls_stream(Estimator):
    calls = _stream()
    est = Estimator()
    est.partial_fit(calls[0][0][:1], calls[0][1][:1])
    out = est.partial_fit_transform(calls[1][0][:1], calls[1][1][:1])
    assert np.all(np.isfinite(out))
    # A single row has no spread: it lands on the reference mean (scaled by
    # P_geom = (1 - alpha) I for one prototype in A-DDA).
    scale = 1.0 if Estimator is MomentAligner else 1.0 - est.alpha
    assert_allclose(out[0], scale * calls[0][0][0])
