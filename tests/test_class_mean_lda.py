"""NearestClassMean and StreamingLDA streamed over uneven calls against their batch closed forms."""

import doctest
import pickle

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.linalg import pinvh
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.neighbors import NearestCentroid

import baselines.class_mean
import baselines.streaming_lda
from baselines import NearestClassMean, StreamingLDA

CALL_SIZES = [9, 1, 40, 3, 57, 20]


def _stream(seed=0, n_features=8):
    """Labels arrive in an unsorted order (new ones sort before known ones), two per call."""
    rng = np.random.default_rng(seed)
    order = np.array([6, 3, 9, 0, 4, 8, 1, 5, 2, 7])
    centers = 2.0 * rng.normal(size=(10, n_features))
    y = np.concatenate(
        [rng.choice(order[2 * (i % 5) : 2 * (i % 5) + 2], size) for i, size in enumerate(CALL_SIZES)]
    )
    # Anisotropic noise with correlated features: a shared covariance worth estimating.
    mixing = rng.normal(size=(n_features, n_features))
    X = centers[y] + rng.normal(size=(y.size, n_features)) @ mixing + 5.0
    X_test = centers[rng.integers(0, 10, 80)] + rng.normal(size=(80, n_features)) @ mixing + 5.0
    return X, y, X_test


def _streamed(estimator, X, y, stop=None):
    bounds = np.cumsum([0, *CALL_SIZES])
    for start, end in zip(bounds[:-1], bounds[1:]):
        if stop is not None and start >= stop:
            break
        estimator.partial_fit(X[start:end], y[start:end])
    return estimator


def _class_means(X, y):
    labels = np.unique(y)
    return labels, np.array([X[y == label].mean(axis=0) for label in labels])


@pytest.mark.parametrize("metric", ["cosine", "euclidean"])
def test_streamed_class_means_equal_the_batch_means(metric):
    X, y, X_test = _stream()
    ncm = _streamed(NearestClassMean(metric=metric), X, y)
    rows = X / np.linalg.norm(X, axis=1, keepdims=True) if metric == "cosine" else X
    labels, means = _class_means(rows, y)
    assert_array_equal(ncm.classes_, labels)
    assert_allclose(ncm.means_, means, rtol=1e-10, atol=1e-12)
    assert_array_equal(ncm.class_count_, np.bincount(y))
    if metric == "cosine":
        unit_means = means / np.linalg.norm(means, axis=1, keepdims=True)
        unit_test = X_test / np.linalg.norm(X_test, axis=1, keepdims=True)
        expected = unit_test @ unit_means.T
    else:
        expected = -np.linalg.norm(X_test[:, None] - means[None], axis=2)
    assert_allclose(ncm.decision_function(X_test), expected, rtol=1e-10, atol=1e-12)
    assert_array_equal(ncm.predict(X_test), labels[np.argmax(expected, axis=1)])


def test_euclidean_class_means_predict_as_sklearns_nearest_centroid():
    X, y, X_test = _stream()
    ncm = _streamed(NearestClassMean(metric="euclidean"), X, y)
    assert_array_equal(ncm.predict(X_test), NearestCentroid().fit(X, y).predict(X_test))


def _batch_lda(X, y, shrinkage):
    labels, means = _class_means(X, y)
    centered = X - means[np.searchsorted(labels, y)]
    covariance = centered.T @ centered / X.shape[0]
    shrunk = (1 - shrinkage) * covariance + shrinkage * np.eye(X.shape[1])
    coef = means @ pinvh(shrunk)
    return means, covariance, coef, -0.5 * np.sum(coef * means, axis=1)


@pytest.mark.parametrize("shrinkage", [1e-4, 0.3])
def test_streamed_lda_equals_the_batch_closed_form(shrinkage):
    X, y, X_test = _stream()
    slda = _streamed(StreamingLDA(shrinkage=shrinkage), X, y)
    means, covariance, coef, intercept = _batch_lda(X, y, shrinkage)
    assert_allclose(slda.means_, means, rtol=1e-10)
    assert_allclose(slda.covariance_, covariance, rtol=1e-10, atol=1e-10 * np.abs(covariance).max())
    assert_allclose(slda.coef_, coef, rtol=1e-10, atol=1e-10 * np.abs(coef).max())
    assert_allclose(slda.intercept_, intercept, rtol=1e-10)
    scores = X_test @ coef.T + intercept
    assert_allclose(slda.decision_function(X_test), scores, rtol=1e-10, atol=1e-10 * np.abs(scores).max())
    assert_array_equal(slda.predict(X_test), np.unique(y)[np.argmax(scores, axis=1)])


# Two labels of the stream have a single row, which sklearn warns about.
@pytest.mark.filterwarnings("ignore:Only one sample available")
def test_lda_covariance_is_sklearns_pooled_within_class_covariance():
    X, y, _ = _stream()
    slda = _streamed(StreamingLDA(), X, y)
    reference = LinearDiscriminantAnalysis(store_covariance=True).fit(X, y)
    assert_allclose(slda.covariance_, reference.covariance_, rtol=1e-10)


def test_lda_probabilities_are_the_softmax_of_the_discriminants():
    X, y, X_test = _stream()
    slda = _streamed(StreamingLDA(shrinkage=0.3), X, y)
    scores = slda.decision_function(X_test)
    expected = np.exp(scores - scores.max(axis=1, keepdims=True))
    assert_allclose(slda.predict_proba(X_test), expected / expected.sum(axis=1, keepdims=True))


def test_lda_by_hand_on_two_classes():
    # Class 0: (0,0), (2,0); class 1: (0,2), (2,2). Means (1,0), (1,2); within-class
    # deviations (+-1, 0): Sigma = [[4/4, 0], [0, 0]]; shrinkage 0.5 gives diag(1, 0.5).
    slda = StreamingLDA(shrinkage=0.5).partial_fit([[0, 0], [0, 2]], [0, 1])
    slda.partial_fit([[2, 0], [2, 2]], [0, 1])
    assert_allclose(slda.covariance_, [[1.0, 0.0], [0.0, 0.0]])
    # Lambda = diag(1, 2): coef = (1, 0) and (1, 4); intercepts -1/2 and -(1 + 8)/2.
    assert_allclose(slda.coef_, [[1.0, 0.0], [1.0, 4.0]])
    assert_allclose(slda.intercept_, [-0.5, -4.5])
    # Binary decision: class 1's discriminant minus class 0's, at (1, 1): 0.5 - 0.5.
    assert_allclose(slda.decision_function([[1.0, 1.0], [0.0, 3.0]]), [0.0, 12.0 - 4.5 + 0.5])


@pytest.mark.parametrize(
    "make", [NearestClassMean, lambda: StreamingLDA(shrinkage=0.1)], ids=["ncm", "slda"]
)
def test_pickled_mid_stream_continues_identically(make):
    X, y, X_test = _stream()
    estimator = _streamed(make(), X, y, stop=50)
    restored = pickle.loads(pickle.dumps(estimator))
    bounds = np.cumsum([0, *CALL_SIZES])
    for start, end in zip(bounds[:-1], bounds[1:]):
        if start >= 50:
            estimator.partial_fit(X[start:end], y[start:end])
            restored.partial_fit(X[start:end], y[start:end])
    assert_array_equal(restored.decision_function(X_test), estimator.decision_function(X_test))


@pytest.mark.parametrize("make", [NearestClassMean, StreamingLDA], ids=["ncm", "slda"])
def test_declared_classes_without_rows_are_never_predicted(make):
    X, y, X_test = _stream()
    estimator = make().partial_fit(X[y < 5], y[y < 5], classes=np.arange(10))
    assert_array_equal(estimator.classes_, np.arange(10))
    assert_array_equal(estimator.class_count_[5:], 0)
    scores = estimator.decision_function(X_test)
    assert np.all(np.isneginf(scores[:, 5:]))
    assert np.all(estimator.predict(X_test) < 5)
    if hasattr(estimator, "predict_proba"):
        assert_array_equal(estimator.predict_proba(X_test)[:, 5:], 0.0)


@pytest.mark.parametrize("make", [NearestClassMean, StreamingLDA], ids=["ncm", "slda"])
def test_a_failed_call_changes_nothing(make):
    X, y, _ = _stream()
    estimator = _streamed(make(), X, y, stop=50)
    before = pickle.dumps(estimator)
    with pytest.raises(ValueError, match="features"):
        estimator.partial_fit(X[:5, :3], y[:5])
    with pytest.raises(ValueError, match="Mix of label input types"):
        estimator.partial_fit(X[:2], ["a", "b"])
    with pytest.raises(ValueError, match="infinity"):
        estimator.partial_fit(np.full((2, X.shape[1]), np.inf), y[:2])
    assert pickle.dumps(estimator) == before


def test_fit_forgets_the_stream():
    X, y, X_test = _stream()
    streamed = _streamed(StreamingLDA(), X, y)
    refit = streamed.fit(X[y < 5], y[y < 5])
    fresh = StreamingLDA().fit(X[y < 5], y[y < 5])
    assert_array_equal(refit.classes_, np.arange(5))
    assert_array_equal(refit.decision_function(X_test), fresh.decision_function(X_test))


@pytest.mark.parametrize("module", [baselines.class_mean, baselines.streaming_lda])
def test_docstring_examples_run(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted > 0
