"""``OpenSetClassifier``: a reject option on top of any classifier's open-set score."""

import numpy as np
import pytest
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.linear_model import LogisticRegression
from sklearn.preprocessing import StandardScaler
from sklearn.utils.estimator_checks import check_param_validation, parametrize_with_checks

from sklearn_acil import (
    ACILClassifier,
    IncrementalPipeline,
    OpenSetClassifier,
    SessionAligner,
    make_incremental_pipeline,
    make_variant,
)


def _toy_stream(seed=0, n_features=10, spread=0.15):
    """Six well-separated places; 0-3 are learned in two calls, 4 and 5 never."""
    rng = np.random.default_rng(seed)
    centers = 3.0 * rng.normal(size=(6, n_features))

    def rows(labels, n):
        y = np.repeat(labels, n)
        return centers[y] + spread * rng.normal(size=(len(y), n_features)), y

    calls = [rows([0, 1], 30), rows([2, 3], 30)]
    held_out = rows([0, 1, 2, 3, 4], 20)
    test = rows([0, 1, 2, 3, 4, 5], 25)
    return calls, held_out, test


@pytest.mark.parametrize("kind", ["max-softmax", "mahalanobis", "relative-mahalanobis", "cosine", "variance"])
def test_never_learned_places_get_the_unknown_label(kind):
    calls, (X_val, y_val), (X, y) = _toy_stream()
    clf = OpenSetClassifier(ACILClassifier(), kind=kind)
    for X_call, y_call in calls:
        clf.partial_fit(X_call, y_call, classes=np.arange(6))
    clf.tune_threshold(X_val, y_val, target_precision=1.0)
    answers = clf.predict(X)
    np.testing.assert_array_equal(answers[y >= 4], -1)
    assert np.mean(answers[y < 4] == y[y < 4]) >= 0.95


@pytest.mark.parametrize("target", [0.6, 0.8, 0.9, 0.97, 1.0])
def test_tuned_threshold_meets_its_target_precision_on_its_rows(target):
    # Overlapping places: precision is traded against recall.
    calls, (X_val, y_val), _ = _toy_stream(seed=3, spread=2.5)
    clf = OpenSetClassifier(ACILClassifier(), kind="max-softmax")
    for X_call, y_call in calls:
        clf.partial_fit(X_call, y_call)
    clf.tune_threshold(X_val, y_val, target_precision=target)
    answers = clf.predict(X_val)
    accepted = answers != -1
    if accepted.any():
        assert np.mean(answers[accepted] == y_val[accepted]) >= target
    # A lower threshold would accept the next score down and miss the target, or
    # accept nothing new: the one chosen is not needlessly strict.
    scores = clf.score_samples(X_val)
    below = scores < clf.threshold
    if below.any() and np.isfinite(clf.threshold):
        lower = scores[below].max()
        wider = scores >= lower
        hits = clf.estimator_.predict(X_val)[wider] == y_val[wider]
        assert hits.mean() < target or hits.sum() <= (answers[accepted] == y_val[accepted]).sum()


def test_threshold_none_accepts_everything_and_proba_is_unchanged():
    calls, _, (X, _) = _toy_stream()
    clf = OpenSetClassifier(ACILClassifier()).fit(*calls[0])
    np.testing.assert_array_equal(clf.predict(X), clf.estimator_.predict(X))
    np.testing.assert_array_equal(clf.predict_proba(X), clf.estimator_.predict_proba(X))
    np.testing.assert_array_equal(clf.decision_function(X), clf.estimator_.decision_function(X))
    clf.set_params(threshold=np.inf)
    np.testing.assert_array_equal(clf.predict(X), -1)
    np.testing.assert_array_equal(clf.predict_proba(X), clf.estimator_.predict_proba(X))


def test_an_unreachable_target_rejects_everything():
    calls, (X_val, y_val), _ = _toy_stream()
    clf = OpenSetClassifier(ACILClassifier()).fit(*calls[0])
    # Only classes 0 and 1 learned; the rows of 2-4 always get a wrong answer.
    wrong_first = np.argsort(-clf.score_samples(X_val))
    y_bad = y_val.copy()
    y_bad[wrong_first[0]] = 3  # the most confident answer is now wrong
    clf.tune_threshold(X_val, y_bad, target_precision=1.0)
    assert clf.threshold > clf.score_samples(X_val).max() or not np.isfinite(clf.threshold)
    assert np.all(clf.predict(X_val) == -1)


def test_string_labels_and_a_string_unknown():
    calls, (X_val, y_val), (X, y) = _toy_stream()
    names = np.array(["a", "b", "c", "d", "e", "f"])
    clf = OpenSetClassifier(ACILClassifier(), kind="cosine", unknown_label="unknown place")
    for X_call, y_call in calls:
        clf.partial_fit(X_call, names[y_call])
    clf.tune_threshold(X_val, names[y_val], target_precision=1.0)
    answers = clf.predict(X)
    assert set(answers[y >= 4]) == {"unknown place"}
    numeric_unknown = clone(clf).set_params(unknown_label=-1)
    numeric_unknown.fit(*calls[0][:1], names[calls[0][1]]).set_params(threshold=np.inf)
    assert numeric_unknown.predict(X[:3]).dtype == object


def test_inside_an_incremental_pipeline():
    calls, (X_val, y_val), (X, y) = _toy_stream()
    pipe = make_incremental_pipeline(SessionAligner(), OpenSetClassifier(ACILClassifier(), kind="relative-mahalanobis"))
    for X_call, y_call in calls:
        pipe.partial_fit(X_call, y_call, classes=np.arange(6))
    pipe[-1].tune_threshold(pipe[:-1].transform(X_val), y_val, target_precision=1.0)
    np.testing.assert_array_equal(pipe.predict(X)[y >= 4], -1)


def test_wrapping_a_pipeline_reads_the_final_steps_kind():
    calls, (X_val, y_val), (X, y) = _toy_stream()
    pipe = IncrementalPipeline([("scale", StandardScaler()), ("acil", ACILClassifier())])
    clf = OpenSetClassifier(pipe, kind="mahalanobis")
    for X_call, y_call in calls:
        clf.partial_fit(X_call, y_call, classes=np.arange(6))
    fitted = clf.estimator_
    expected = fitted[-1].score_samples(fitted[:-1].transform(X), kind="mahalanobis")
    np.testing.assert_allclose(clf.score_samples(X), expected)
    clf.tune_threshold(X_val, y_val, target_precision=1.0)
    np.testing.assert_array_equal(clf.predict(X)[y >= 4], -1)


def test_an_estimator_with_predict_proba_only():
    calls, (X_val, y_val), (X, y) = _toy_stream()
    X_train = np.vstack([c[0] for c in calls])
    y_train = np.concatenate([c[1] for c in calls])
    clf = OpenSetClassifier(LogisticRegression()).fit(X_train, y_train)
    np.testing.assert_allclose(clf.score_samples(X), clf.predict_proba(X).max(axis=1))
    clf.set_params(kind="energy")
    assert clf.score_samples(X).shape == (len(X),)
    clf.set_params(kind="mahalanobis")
    with pytest.raises(ValueError, match="gives no score of kind"):
        clf.score_samples(X)


class _NearestFrameClassifier(ClassifierMixin, BaseEstimator):
    """A retrieval stand-in: label of the nearest stored row, score_samples its cosine."""

    def partial_fit(self, X, y, classes=None):
        rows = X / np.linalg.norm(X, axis=1, keepdims=True)
        self.rows_ = np.vstack([getattr(self, "rows_", np.zeros((0, X.shape[1]))), rows])
        self.labels_ = np.concatenate([getattr(self, "labels_", np.zeros(0, dtype=int)), y])
        self.classes_ = np.unique(self.labels_)
        return self

    def fit(self, X, y):
        return self.partial_fit(X, y)

    def _cosines(self, X):
        return (X / np.linalg.norm(X, axis=1, keepdims=True)) @ self.rows_.T

    def predict(self, X):
        return self.labels_[self._cosines(X).argmax(axis=1)]

    def score_samples(self, X):
        return self._cosines(X).max(axis=1)


def test_an_estimator_with_its_own_score_samples():
    calls, (X_val, y_val), (X, y) = _toy_stream()
    clf = OpenSetClassifier(_NearestFrameClassifier(), kind=None)
    for X_call, y_call in calls:
        clf.partial_fit(X_call, y_call)
    np.testing.assert_allclose(clf.score_samples(X), clf.estimator_.score_samples(X))
    clf.tune_threshold(X_val, y_val, target_precision=1.0)
    np.testing.assert_array_equal(clf.predict(X)[y >= 4], -1)
    with pytest.raises(ValueError, match="gives no score"):
        clf.set_params(kind="max-softmax").score_samples(X)


def test_a_teacher_variant_needs_its_statistics_for_feature_kinds():
    calls, (X_val, y_val), _ = _toy_stream()
    clf = OpenSetClassifier(make_variant("slam", random_state=0), kind="cosine").fit(*calls[0])
    with pytest.raises(ValueError, match="keep_feature_statistics"):
        clf.tune_threshold(X_val, y_val)
    kept = OpenSetClassifier(make_variant("slam", random_state=0, keep_feature_statistics=True), kind="cosine")
    assert kept.fit(*calls[0]).tune_threshold(X_val, y_val).threshold is not None


def test_tune_threshold_refuses_bad_targets_and_rows_without_learned_labels():
    calls, (X_val, y_val), _ = _toy_stream()
    clf = OpenSetClassifier(ACILClassifier()).fit(*calls[0])
    with pytest.raises(ValueError, match="target_precision"):
        clf.tune_threshold(X_val, y_val, target_precision=0.0)
    with pytest.raises(ValueError, match="has_match"):
        clf.tune_threshold(X_val[y_val == 4], y_val[y_val == 4])
    assert clf.threshold is None


def test_a_failed_first_call_leaves_it_unfitted():
    clf = OpenSetClassifier(ACILClassifier())
    with pytest.raises(ValueError):
        clf.partial_fit(np.full((3, 2), np.nan), [0, 1, 0])
    assert not hasattr(clf, "estimator_")


def test_param_validation():
    check_param_validation("OpenSetClassifier", OpenSetClassifier(ACILClassifier()))


@parametrize_with_checks(
    [OpenSetClassifier(ACILClassifier()), OpenSetClassifier(ACILClassifier(), kind="mahalanobis", threshold=-1e9)]
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


def _guide_blocks():
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "user_guide" / "open_set.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


@pytest.mark.parametrize("index", range(2))
def test_each_user_guide_example_runs_alone(index, capsys):
    blocks = _guide_blocks()
    assert len(blocks) == 2
    exec(compile(blocks[index], f"open_set.md block {index + 1}", "exec"), {"__name__": "__main__"})
    out = capsys.readouterr().out
    if index == 0:
        assert "answered 'unknown': 1.0" in out


def test_the_knn_retrieval_baseline_with_its_nearest_frame_similarity():
    from baselines import KNNRetrieval

    calls, (X_val, y_val), (X, y) = _toy_stream()
    clf = OpenSetClassifier(KNNRetrieval(), kind=None)
    for X_call, y_call in calls:
        clf.partial_fit(X_call, y_call, classes=np.arange(6))
    np.testing.assert_allclose(clf.score_samples(X), clf.estimator_.score_samples(X))
    clf.tune_threshold(X_val, y_val, target_precision=1.0)
    answers = clf.predict(X)
    np.testing.assert_array_equal(answers[y >= 4], -1)
    assert np.mean(answers[y < 4] == y[y < 4]) >= 0.95


def test_the_recommended_place_recognizer_with_its_logits():
    from sklearn_acil import make_place_recognizer

    calls, (X_val, y_val), (X, y) = _toy_stream()
    clf = OpenSetClassifier(make_place_recognizer(n_codes=4), kind="max-logit")
    for X_call, y_call in calls:
        clf.partial_fit(X_call, y_call, classes=np.arange(6))
    logits = clf.decision_function(X)
    np.testing.assert_allclose(clf.score_samples(X), logits[:, clf.estimator_[-1].learned_mask_].max(axis=1))
    clf.tune_threshold(X_val, y_val, target_precision=1.0)
    answers = clf.predict(X)
    accepted = answers != -1
    assert np.all(answers[accepted] == y[accepted])
