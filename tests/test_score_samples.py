"""``AnalyticClassifier.score_samples``: each kind by hand, and exact streamed statistics.

The feature-space kinds read the Gram matrix and class sums of the student rows:
from R and Q for one-hot targets, from a kept copy (``keep_feature_statistics``)
otherwise. Both must equal the sums over the rows themselves after any split into
calls, a merge, an unlearn, Dask, pickle and skops.
"""

import pickle
from dataclasses import astuple

import numpy as np
import pytest
from scipy.special import logsumexp

from sklearn_acil import ACILClassifier, AnalyticClassifier, make_variant
from sklearn_acil._analytic import SCORE_KINDS, _components_gram_factor
from sklearn_acil._array_api import to_numpy
from sklearn_acil._scores import FeatureModel
from sklearn_acil._targets import l2_rows

EXACT = 1e-12
KEPT = ["vanilla", "uacil", "hacil", "gmm-acil", "slam"]


def _relative(a, b):
    a, b = np.asarray(to_numpy(a)), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


# --- each kind on a hand example ---------------------------------------------------

# Two places in the plane: two frames of (1, 0) and two of (0, 1); reg = 0.1, kappa = 16.
HAND_X = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
HAND_Y = np.array([0, 0, 1, 1])
QUERIES = np.array([[1.0, 0.0], [0.6, 0.8]])


def test_each_kind_on_a_hand_example():
    clf = ACILClassifier(reg=0.1).fit(HAND_X, HAND_Y)
    score = {kind: clf.score_samples(QUERIES, kind=kind) for kind in SCORE_KINDS}
    # W = (G + 0.1 I)^-1 Q = I * 2 / 2.1: unit columns e_0, e_1; logits 16 z.
    np.testing.assert_allclose(score["max-logit"], [16.0, 16 * 0.8], rtol=EXACT)
    np.testing.assert_allclose(score["energy"], [np.log(np.exp(16.0) + 1), np.log(np.exp(9.6) + np.exp(12.8))], rtol=EXACT)
    np.testing.assert_allclose(score["max-softmax"], [1 / (1 + np.exp(-16.0)), 1 / (1 + np.exp(-3.2))], rtol=EXACT)
    # R = diag(2.1): z^T R^-1 z = 1 / 2.1 for both unit queries.
    np.testing.assert_allclose(score["variance"], [-1 / 2.1, -1 / 2.1], rtol=EXACT)
    # No within-class scatter: Sigma = 0.1 I / 4. (0.6, 0.8) to (0, 1): 0.4 / 0.025 = 16.
    np.testing.assert_allclose(score["mahalanobis"], [0.0, -16.0], atol=1e-10)
    # Background: mean (0.5, 0.5), scatter [[1, -1], [-1, 1]] (eigenvalue 2 along (1, -1), 0
    # along (1, 1)), Sigma_0 = (scatter + 0.1 I) / 4. (1, 0) - mean = (0.5, -0.5): 0.5 / 0.525.
    # (0.6, 0.8) - mean = (0.1, 0.3): along (1,-1)/sqrt2: -0.2/sqrt2, along (1,1)/sqrt2: 0.4/sqrt2.
    background = [0.5 / 0.525, 0.02 / 0.525 + 0.08 / 0.025]
    np.testing.assert_allclose(score["relative-mahalanobis"], [background[0], background[1] - 16.0], rtol=1e-10)
    np.testing.assert_allclose(score["cosine"], [1.0, 0.8], rtol=EXACT)


def _reference_scores(student, y, learned_classes, query, reg):
    """The feature-space kinds computed from the rows by numpy, from their definitions."""
    means = np.array([student[y == c].mean(axis=0) for c in learned_classes])
    n = len(student)
    within = sum((student[y == c] - m).T @ (student[y == c] - m) for c, m in zip(learned_classes, means))
    sigma = (within + reg * np.eye(student.shape[1])) / n
    centred = query[:, None, :] - means[None]
    md = np.einsum("ncd,de,nce->nc", centred, np.linalg.inv(sigma), centred)
    mu0 = student.mean(axis=0)
    sigma0 = ((student - mu0).T @ (student - mu0) + reg * np.eye(student.shape[1])) / n
    md0 = np.einsum("nd,de,ne->n", query - mu0, np.linalg.inv(sigma0), query - mu0)
    cosine = (query @ means.T) / np.linalg.norm(means, axis=1)
    return {"mahalanobis": -md.min(1), "relative-mahalanobis": md0 - md.min(1), "cosine": cosine.max(1)}


def _blobs(seed=0, n_features=6, n_classes=5, n_rows=150, spread=0.5):
    rng = np.random.default_rng(seed)
    y = rng.integers(0, n_classes, n_rows)
    X = rng.normal(size=(n_classes, n_features))[y] + spread * rng.normal(size=(n_rows, n_features))
    return X, y, rng.normal(size=(20, n_features))


@pytest.mark.parametrize("name", ["acil", "slam"])
def test_feature_kinds_equal_their_definitions(name):
    X, y, query = _blobs()
    learned = y < 4  # class 4 is declared, never learned
    if name == "acil":
        clf = ACILClassifier(reg=0.3)
    else:
        clf = make_variant("slam", reg=0.3, random_state=0, keep_feature_statistics=True)
    clf.partial_fit(X[learned], y[learned], classes=np.arange(5))
    reference = _reference_scores(l2_rows(X[learned]), y[learned], range(4), l2_rows(query), 0.3)
    for kind, expected in reference.items():
        assert _relative(clf.score_samples(query, kind=kind), expected) <= 1e-9, kind


def test_logit_kinds_read_only_learned_classes():
    X, y, query = _blobs()
    clf = ACILClassifier().partial_fit(X[y < 3], y[y < 3], classes=np.arange(5))
    logits = clf.decision_function(query)[:, :3]
    np.testing.assert_allclose(clf.score_samples(query, kind="max-logit"), logits.max(1), rtol=EXACT)
    np.testing.assert_allclose(clf.score_samples(query, kind="energy"), logsumexp(logits, axis=1), rtol=EXACT)
    np.testing.assert_allclose(clf.score_samples(query), clf.predict_proba(query).max(1), rtol=EXACT)
    np.testing.assert_allclose(clf.score_samples(query, kind="variance"), -clf.novelty_score(query), rtol=EXACT)


def test_a_learned_place_scores_above_a_never_learned_one():
    X, y, query = _blobs(spread=0.2)
    clf = ACILClassifier().fit(X[y < 4], y[y < 4])
    for kind in SCORE_KINDS:
        scores = clf.score_samples(X, kind=kind)
        assert np.median(scores[y < 4]) > np.median(scores[y == 4]), kind


def test_bad_kind_and_missing_statistics_raise_and_change_nothing():
    X, y, _ = _blobs()
    clf = ACILClassifier().fit(X, y)
    with pytest.raises(ValueError, match="kind must be one of"):
        clf.score_samples(X, kind="entropy")
    teacher = make_variant("vanilla").fit(X, y)
    with pytest.raises(ValueError, match="keep_feature_statistics=True"):
        teacher.score_samples(X, kind="mahalanobis")
    assert teacher.score_samples(X, kind="energy").shape == (len(X),)
    with pytest.raises(ValueError, match="features"):
        clf.score_samples(X[:, :3], kind="cosine")


# --- exact streamed statistics -------------------------------------------------------


def _direct(X, y, classes, weights=None):
    """Gram matrix and class sums of the student rows (no projection), by numpy."""
    student = l2_rows(X)
    weights = np.ones(len(X)) if weights is None else weights
    sums = np.stack([(weights[y == c, None] * student[y == c]).sum(0) for c in classes], axis=1)
    return (weights[:, None] * student).T @ student, sums


def _state_statistics(clf):
    gram, sums, counts = clf._snapshot.feature_statistics(_components_gram_factor(clf.get_params()))
    return gram, sums, counts


def _uneven_calls(seed=1):
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(6, 8))
    labels = [[0, 1], [1, 4], [2, 3, 4], [5], [0, 2, 5]]
    sizes = [37, 5, 60, 1, 22]
    calls = []
    for classes, size in zip(labels, sizes):
        y = np.asarray(classes)[rng.integers(0, len(classes), size)]
        calls.append((centers[y] + 0.4 * rng.normal(size=(size, 8)), y, rng.uniform(0.5, 2.0, size)))
    return calls


def _stream(clf, calls):
    for X, y, w in calls:
        clf.partial_fit(X, y, sample_weight=w)
    return clf


def _all_rows(calls):
    return tuple(np.concatenate(parts) for parts in zip(*calls))


def _check_statistics(clf, X, y, w, rtol=EXACT):
    gram, sums = _direct(X, y, clf.classes_[clf.learned_mask_], w)
    got_gram, got_sums, counts = _state_statistics(clf)
    assert _relative(got_gram, gram) <= rtol
    assert _relative(got_sums, sums) <= rtol
    np.testing.assert_allclose(counts, [w[y == c].sum() for c in clf.classes_[clf.learned_mask_]], rtol=EXACT)


@pytest.mark.parametrize("name", KEPT)
def test_kept_statistics_equal_the_batch_ones_after_uneven_calls(name):
    calls = _uneven_calls()
    clf = _stream(make_variant(name, random_state=0, keep_feature_statistics=True, solver="woodbury"), calls)
    _check_statistics(clf, *_all_rows(calls))


def test_statistics_in_the_one_hot_state_equal_the_batch_ones():
    calls = _uneven_calls()
    _check_statistics(_stream(ACILClassifier(solver="cholesky"), calls), *_all_rows(calls))
    # H-infinity scales the Gram term by a constant eta: divided out.
    _check_statistics(_stream(ACILClassifier(solver="cholesky", hinf_gamma=3.0), calls), *_all_rows(calls))
    # Experts without eta_gmm: their Q and Gram parts add up to the rows' sums.
    mixture = AnalyticClassifier(solver="cholesky", n_components=3, random_state=0)
    _check_statistics(_stream(mixture, calls), *_all_rows(calls))
    # The Woodbury form stores only K: R comes from one inversion (rounding ~ cond(R) eps).
    _check_statistics(_stream(ACILClassifier(solver="woodbury"), calls), *_all_rows(calls), rtol=1e-9)


def test_statistics_and_models_are_cached_per_gram_factor_and_reg():
    # One state read with several factors and regs, in an order where a cache that
    # mixed them up would answer with an earlier entry.
    calls = _uneven_calls()
    snapshot = _stream(ACILClassifier(solver="cholesky"), calls)._snapshot
    gram, sums, counts = (a.copy() for a in snapshot.feature_statistics(1.0))
    doubled = snapshot.feature_statistics(0.5)
    assert _relative(doubled[0], 2 * gram) <= EXACT
    np.testing.assert_array_equal(doubled[1], sums)
    np.testing.assert_array_equal(doubled[2], counts)
    # No factor: the Gram matrix is not in R (teacher targets), and nothing is kept.
    assert snapshot.feature_statistics(None) is None
    for reg, factor in [(0.1, 1.0), (0.7, 1.0), (0.1, 0.5)]:
        expected = FeatureModel.from_statistics(gram / factor, sums, counts, reg)
        for got, want in zip(astuple(snapshot.feature_model(reg, factor)), astuple(expected)):
            assert _relative(got, want) <= 1e-10, (reg, factor)
    assert snapshot.feature_model(0.1, None) is None


def test_a_merge_with_rows_whose_statistics_were_not_kept_keeps_none():
    # Statistics are kept from the first call only: an estimator that starts keeping
    # them later has none, and a merge with it cannot have all the rows' sums.
    calls = _uneven_calls()
    kept = _stream(make_variant("uacil", keep_feature_statistics=True), calls[:2])
    late = _stream(make_variant("uacil"), calls[2:]).set_params(keep_feature_statistics=True)
    for first, second in [(kept, late), (late, kept)]:
        merged = pickle.loads(pickle.dumps(first)).merge(second)
        assert merged._snapshot.feature_gram is None and merged._snapshot.feature_class_sums is None
        with pytest.raises(ValueError, match="keep_feature_statistics=True"):
            merged.score_samples(calls[0][0], kind="mahalanobis")


def test_one_hot_state_keeps_no_copy():
    calls = _uneven_calls()
    clf = _stream(ACILClassifier(keep_feature_statistics=True), calls)
    assert clf._snapshot.feature_gram is None
    assert _stream(make_variant("vanilla"), calls)._snapshot.feature_gram is None


@pytest.mark.parametrize("name", ["acil", "uacil", "slam"])
def test_statistics_stay_exact_after_a_merge_and_an_unlearn(name):
    calls = _uneven_calls()
    params = {"keep_feature_statistics": True, "solver": "cholesky", "random_state": 0}
    build = (lambda: ACILClassifier(**params)) if name == "acil" else (lambda: make_variant(name, **params))
    first = _stream(build(), calls[:3])
    # The same partition (GMM experts) and projection: start from a copy of the first call.
    second = pickle.loads(pickle.dumps(_stream(build(), calls[:1])))
    second = _stream(second, calls[3:])
    merged = first.merge(second)
    X, y, w = _all_rows(calls + calls[:1])
    _check_statistics(merged, X, y, w)
    # Unlearn a whole earlier call (the teacher variants remove whole calls).
    merged.unlearn(*calls[1])
    kept = [calls[0], calls[2], calls[3], calls[4], calls[0]]
    _check_statistics(merged, *_all_rows(kept))


def test_an_unlearned_class_leaves_the_feature_kinds():
    calls = _uneven_calls()
    clf = _stream(make_variant("hacil", keep_feature_statistics=True), calls)
    clf.unlearn(*calls[2])  # the only call with class 3
    assert not clf.learned_mask_[list(clf.classes_).index(3)]
    _check_statistics(clf, *_all_rows(calls[:2] + calls[3:]))
    assert clf.score_samples(calls[0][0], kind="mahalanobis").shape == (len(calls[0][0]),)


def test_dask_statistics_equal_the_in_memory_ones():
    da = pytest.importorskip("dask.array")
    from sklearn_acil.distributed import dask_partial_fit

    calls = _uneven_calls()
    in_memory = _stream(make_variant("uacil", keep_feature_statistics=True), calls)
    clf = make_variant("uacil", keep_feature_statistics=True)
    for X, y, w in calls:
        dask_partial_fit(clf, da.from_array(X, chunks=9), y, sample_weight=da.from_array(w, chunks=9))
    for got, expected in zip(_state_statistics(clf), _state_statistics(in_memory)):
        assert _relative(got, expected) <= EXACT
    _check_statistics(clf, *_all_rows(calls))


def test_statistics_survive_pickle_and_skops_and_go_on():
    sio = pytest.importorskip("skops.io")
    from sklearn_acil.persistence import trusted_types

    calls = _uneven_calls()
    clf = _stream(make_variant("slam", random_state=0, keep_feature_statistics=True), calls[:3])
    clf.score_samples(calls[0][0], kind="relative-mahalanobis")  # fills the cache that is saved
    copies = [pickle.loads(pickle.dumps(clf)), sio.loads(sio.dumps(clf), trusted=trusted_types())]
    _stream(clf, calls[3:])
    query = calls[2][0]
    for copy in copies:
        _stream(copy, calls[3:])
        for kind in SCORE_KINDS:
            np.testing.assert_array_equal(copy.score_samples(query, kind=kind), clf.score_samples(query, kind=kind))


def test_a_failed_call_leaves_the_statistics_unchanged():
    calls = _uneven_calls()
    clf = _stream(make_variant("vanilla", keep_feature_statistics=True), calls[:2])
    before = [a.copy() for a in _state_statistics(clf)]
    bad = calls[2][0].copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError):
        clf.partial_fit(bad, calls[2][1])
    for got, expected in zip(_state_statistics(clf), before):
        np.testing.assert_array_equal(got, expected)


def _array_api_scores(est, calls, query, asarray):
    """Every kind's scores of ``query`` after streaming ``calls``, all in ``asarray``'s namespace."""
    import sklearn

    with sklearn.config_context(array_api_dispatch=True):
        for X, y, w in calls:
            est.partial_fit(asarray(X), asarray(y), sample_weight=asarray(w))
        return {kind: est.score_samples(asarray(query), kind=kind) for kind in SCORE_KINDS}


def test_score_samples_on_the_array_api_equals_numpy():
    torch = pytest.importorskip("torch")

    calls = _uneven_calls()
    query = calls[2][0]
    for build in (lambda: ACILClassifier(), lambda: make_variant("slam", random_state=0, keep_feature_statistics=True)):
        ref = _stream(build(), calls)
        scores = _array_api_scores(build(), calls, query, torch.asarray)
        for kind, got in scores.items():
            assert isinstance(got, torch.Tensor), kind
            assert _relative(got, ref.score_samples(query, kind=kind)) <= 1e-10, kind


def test_feature_kinds_on_array_api_strict_equal_numpy():
    # The strict namespace takes no numpy boolean mask and no partial index: the
    # feature kinds must select the learned classes the portable way there too.
    xps = pytest.importorskip("array_api_strict")

    calls = _uneven_calls()
    query = calls[2][0]
    ref = _stream(ACILClassifier(), calls)
    for kind, got in _array_api_scores(ACILClassifier(), calls, query, xps.asarray).items():
        assert _relative(np.asarray(got), ref.score_samples(query, kind=kind)) <= 1e-10, kind


def test_keep_feature_statistics_is_a_validated_parameter():
    X, y, _ = _blobs()
    with pytest.raises(ValueError, match="keep_feature_statistics"):
        AnalyticClassifier(keep_feature_statistics="yes").fit(X, y)
