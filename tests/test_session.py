"""Tests of SessionAligner and its online helper: reference moments, Eq. 1-2, causal alignment."""

import copy

import joblib
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.exceptions import NotFittedError
from sklearn.linear_model import RidgeClassifier

from sklearn_acil import ACILClassifier, SessionAligner, make_incremental_pipeline
from sklearn_acil.alignment import OnlineSession

EPS = 1e-5


def _session(n_rows=230, n_features=5, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n_rows, n_features)) * rng.uniform(0.5, 3.0, n_features) + 4.0


def _fitted(seed=1, **params):
    return SessionAligner(**params).fit(_session(400, seed=seed))


def test_streamed_reference_moments_equal_the_moments_of_all_rows():
    rows = _session(1000) * 1e3 + 1e4
    aligner = SessionAligner()
    start = 0
    for size in (1, 7, 100, 3, 250, 2, 637):
        aligner.partial_fit(rows[start : start + size])
        start += size
    assert start == len(rows)
    assert aligner.n_samples_seen_ == len(rows)
    assert_allclose(aligner.mean_, rows.mean(axis=0), rtol=1e-12, atol=0)
    assert_allclose(aligner.var_, rows.var(axis=0), rtol=1e-12, atol=0)


def test_fit_starts_over():
    first, second = _session(seed=0), _session(seed=1)
    aligner = SessionAligner().partial_fit(first).fit(second)
    assert aligner.n_samples_seen_ == len(second)
    assert_allclose(aligner.mean_, second.mean(axis=0), rtol=1e-12)
    assert_allclose(aligner.var_, second.var(axis=0), rtol=1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_training_output_is_the_rows_unchanged(dtype):
    rows = _session().astype(dtype)
    aligner = SessionAligner(mode="causal")
    for out in (aligner.fit_transform(rows), aligner.partial_fit_transform(rows)):
        assert out.dtype == dtype
        assert out is not rows
        assert_array_equal(out, rows)
    assert aligner.n_samples_seen_ == 2 * len(rows)
    assert aligner.transform(rows).dtype == dtype


def test_session_mode_is_eq_1_2_with_the_reference_moments():
    aligner = _fitted()
    X = _session(seed=2) * 3.0 - 7.0
    mu_src = X.mean(axis=0)
    sigma2_src = ((X - mu_src) ** 2).mean(axis=0) + EPS  # Eq. 1
    mu_ref = aligner.mean_
    sigma2_ref = aligner.var_
    expected = (X - mu_src) / np.sqrt(sigma2_src) * np.sqrt(sigma2_ref + EPS) + mu_ref  # Eq. 2
    assert_allclose(aligner.transform(X), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("warm_up", [1, 10, 50])
def test_causal_mode_equals_a_literal_loop_over_rows(warm_up):
    aligner = _fitted(mode="causal", warm_up=warm_up)
    X = _session(seed=3) * 2.0 + 1.0
    expected = np.empty_like(X)
    for i in range(len(X)):
        seen = X[: i + 1]
        if i + 1 < warm_up:
            expected[i] = X[i]
            continue
        mean, var = seen.mean(axis=0), seen.var(axis=0)
        expected[i] = (X[i] - mean) / np.sqrt(var + EPS) * np.sqrt(aligner.var_ + EPS) + aligner.mean_
    assert_allclose(aligner.transform(X), expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("chunk", [1, 7, 100])
def test_online_session_over_chunks_equals_causal_mode(chunk):
    aligner = _fitted(mode="causal")
    X = _session(seed=4)
    online = aligner.new_session()
    assert isinstance(online, OnlineSession)
    parts = [online.transform(X[start : start + chunk]) for start in range(0, len(X), chunk)]
    assert online.n_frames_seen_ == len(X)
    assert_allclose(np.vstack(parts), aligner.transform(X), rtol=1e-10, atol=1e-10)


def test_online_session_keeps_the_reference_it_started_with():
    aligner = _fitted(mode="causal")
    X = _session(seed=5)
    expected = aligner.transform(X)
    online = aligner.new_session()
    head = online.transform(X[:50])
    aligner.partial_fit(_session(seed=6) + 10.0)
    tail = online.transform(X[50:])
    assert_allclose(np.vstack([head, tail]), expected, rtol=1e-10, atol=1e-10)


def test_online_session_needs_a_fitted_aligner_and_the_right_width():
    with pytest.raises(NotFittedError):
        SessionAligner().new_session()
    online = _fitted().new_session()
    with pytest.raises(ValueError, match="features"):
        online.transform(np.ones((3, 2)))
    assert online.n_frames_seen_ == 0


def test_failed_partial_fit_changes_nothing():
    aligner = _fitted()
    before = joblib.hash(aligner)
    with pytest.raises(ValueError):
        aligner.partial_fit(np.ones((4, 3)))
    with pytest.raises(ValueError):
        aligner.partial_fit(np.full((4, 5), np.nan))
    assert joblib.hash(aligner) == before


def _shifted_stream(seed=0, n_classes=12, n_features=20, n_sessions=4):
    """Class-incremental training rows and test sessions, each session shifted by a known affine map.

    Every test session holds every class equally often, as the training rows
    do, so its unshifted moments are those of the training rows up to sampling
    noise. Session ``s`` is ``x * gains_s + offset_s`` (positive gains).
    """
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=0.8, size=(n_classes, n_features))

    def rows(y):
        return centres[y] + rng.normal(size=(len(y), n_features))

    tasks = [np.repeat(np.arange(3 * t, 3 * t + 3), 60) for t in range(n_classes // 3)]
    tasks = [(rows(y), y) for y in tasks]
    sessions = []
    for _ in range(n_sessions):
        y = rng.permutation(np.repeat(np.arange(n_classes), 40))
        clean = rows(y)
        gains = rng.uniform(0.3, 3.0, n_features)
        offset = rng.normal(scale=3.0, size=n_features)
        sessions.append((clean, clean * gains + offset, y))
    return tasks, sessions


def test_session_alignment_recovers_the_unshifted_accuracy():
    tasks, sessions = _shifted_stream()
    pipe = make_incremental_pipeline(SessionAligner(), ACILClassifier())
    for X, y in tasks:
        pipe.partial_fit(X, y, classes=np.arange(12))
    no_alignment = copy.copy(pipe).set_params(sessionaligner="passthrough")
    clean, raw, aligned = [], [], []
    for X_clean, X_shifted, y in sessions:  # one predict per session
        clean.append(np.mean(no_alignment.predict(X_clean) == y))
        raw.append(np.mean(no_alignment.predict(X_shifted) == y))
        aligned.append(np.mean(pipe.predict(X_shifted) == y))
    clean, raw, aligned = (100 * np.mean(acc) for acc in (clean, raw, aligned))
    assert clean > 80  # the task is learnable ...
    assert raw < clean - 30  # ... the shift breaks it ...
    assert abs(aligned - clean) <= 1.0  # ... and session alignment undoes it


def test_mode_copies_evaluate_one_pipeline_without_changing_it():
    tasks, sessions = _shifted_stream(n_sessions=1)
    X_train = np.vstack([X for X, _ in tasks])
    pipe = make_incremental_pipeline(SessionAligner(), RidgeClassifier())
    pipe.fit(X_train, np.concatenate([y for _, y in tasks]))
    before = joblib.hash(pipe)
    fitted = pipe.named_steps["sessionaligner"]
    no_alignment = copy.copy(pipe).set_params(sessionaligner="passthrough")
    causal = copy.copy(pipe).set_params(
        sessionaligner=copy.copy(fitted).set_params(mode="causal")
    )
    _, X, _ = sessions[0]
    classifier = pipe[-1]
    by_hand = {
        "none": X,
        "session": SessionAligner().fit(X_train).transform(X),
        "causal": SessionAligner(mode="causal").fit(X_train).transform(X),
    }
    for view, mode in [(no_alignment, "none"), (pipe, "session"), (causal, "causal")]:
        assert_allclose(
            view.decision_function(X), classifier.decision_function(by_hand[mode]), rtol=1e-12
        )
    assert joblib.hash(pipe) == before
    assert fitted.mode == "session"


def test_online_session_follows_set_output_and_feature_names():
    pd = pytest.importorskip("pandas")
    columns = [f"f{i}" for i in range(5)]
    train = pd.DataFrame(_session(seed=7), columns=columns)
    aligner = SessionAligner(mode="causal").set_output(transform="pandas").fit(train)
    frames = pd.DataFrame(_session(seed=8), columns=columns)
    online = aligner.new_session()
    out = pd.concat([online.transform(frames.iloc[:20]), online.transform(frames.iloc[20:])])
    assert list(out.columns) == columns
    assert_array_equal(out.index, frames.index)
    assert_allclose(out.to_numpy(), aligner.transform(frames).to_numpy(), rtol=1e-10, atol=1e-10)
    with pytest.warns(UserWarning, match="feature names"):
        online.transform(frames.to_numpy()[:3])
