"""Tests of IncrementalPipeline: partial_fit through every step, frozen steps, all-or-nothing calls, routing."""

import joblib
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn import config_context
from sklearn.base import BaseEstimator, TransformerMixin, clone
from sklearn.exceptions import UnsetMetadataPassedError
from sklearn.linear_model import SGDClassifier
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import Normalizer, StandardScaler
from sklearn.random_projection import GaussianRandomProjection
from sklearn.svm import SVC

from sklearn_acil import (
    ACILClassifier,
    AnalyticDomainAdapter,
    MomentAligner,
    SessionAligner,
    SLAMClassifier,
)
from sklearn_acil._pipeline import IncrementalPipeline, make_incremental_pipeline


class _PartialFitRecorder(TransformerMixin, BaseEstimator):
    """Identity step with partial_fit, recording the metadata it receives."""

    def partial_fit(self, X, y=None, sample_weight=None):
        self.received_ = [*getattr(self, "received_", []), ("partial_fit", sample_weight)]
        self.n_features_in_ = np.asarray(X).shape[1]
        return self

    def transform(self, X, scale=None):
        self.received_ = [*getattr(self, "received_", []), ("transform", scale)]
        return np.asarray(X) * (1.0 if scale is None else scale)


class _FitOnceRecorder(TransformerMixin, BaseEstimator):
    """Identity step without partial_fit, recording its fit calls."""

    def fit(self, X, y=None, sample_weight=None):
        self.fits_ = [*getattr(self, "fits_", []), sample_weight]
        return self

    def transform(self, X):
        return np.asarray(X)


def _tasks(n_tasks=3, n_rows=40, n_features=12, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=2.0, size=(2 * n_tasks, n_features))
    tasks = []
    for task in range(n_tasks):
        y = rng.integers(2 * task, 2 * task + 2, size=n_rows)
        shift = rng.normal(scale=task, size=n_features)
        X = centres[y] + shift + rng.normal(size=(n_rows, n_features))
        tasks.append((X, y))
    return tasks


def _chain():
    return [
        AnalyticDomainAdapter(),
        StandardScaler(),
        GaussianRandomProjection(6, random_state=0),
        Normalizer(),
        SGDClassifier(random_state=0),
    ]


@pytest.mark.parametrize("update_scaler", [False, True], ids=["frozen", "updated"])
def test_partial_fit_equals_chaining_the_steps_by_hand(update_scaler):
    classes = np.arange(6)
    pipe = make_incremental_pipeline(
        *_chain(), update_steps=["standardscaler"] if update_scaler else None
    )
    adda, scaler, projection, normalizer, sgd = (clone(step) for step in _chain())
    for task, (X, y) in enumerate(_tasks()):
        pipe.partial_fit(X, y, classes=classes)
        Xt = adda.partial_fit_transform(X, y)
        if task == 0 or update_scaler:
            scaler.partial_fit(Xt)
        Xt = scaler.transform(Xt)
        if task == 0:
            projection.fit(Xt)
        Xt = projection.transform(Xt)
        if task == 0:
            normalizer.fit(Xt)
        Xt = normalizer.transform(Xt)
        sgd.partial_fit(Xt, y, classes=classes)
        assert_allclose(pipe[-1].coef_, sgd.coef_, rtol=0, atol=1e-10)
        assert_allclose(pipe[-1].intercept_, sgd.intercept_, rtol=0, atol=1e-10)
    X_test = _tasks(seed=1)[2][0]
    by_hand = sgd.decision_function(
        normalizer.transform(projection.transform(scaler.transform(adda.transform(X_test))))
    )
    assert_allclose(pipe.decision_function(X_test), by_hand, rtol=0, atol=1e-10)
    assert_array_equal(pipe.classes_, classes)


def test_fit_once_steps_are_not_refitted():
    projection = GaussianRandomProjection(5)  # unseeded: a refit would draw anew
    recorder = _FitOnceRecorder()
    pipe = make_incremental_pipeline(projection, recorder, SGDClassifier(random_state=0))
    tasks = _tasks()
    pipe.partial_fit(*tasks[0], classes=np.arange(6))
    components = projection.components_.copy()
    for X, y in tasks[1:]:
        pipe.partial_fit(X, y)
    assert_array_equal(projection.components_, components)
    assert recorder.fits_ == [None]


def test_partial_fit_continues_after_fit():
    tasks = _tasks()
    pipe = make_incremental_pipeline(
        MomentAligner(), GaussianRandomProjection(5), SGDClassifier(random_state=0)
    )
    pipe.fit(*tasks[0])
    components = pipe[1].components_.copy()
    pipe.partial_fit(*tasks[0])
    assert_array_equal(pipe[1].components_, components)
    assert pipe[0].n_calls_ == 2


def test_fit_predict_score_are_the_ordinary_pipeline():
    X, y = _tasks()[0]
    ours = IncrementalPipeline(
        [("scale", StandardScaler()), ("clf", SGDClassifier(random_state=0))]
    ).fit(X, y)
    theirs = Pipeline(
        [("scale", StandardScaler()), ("clf", SGDClassifier(random_state=0))]
    ).fit(X, y)
    assert_array_equal(ours.predict(X), theirs.predict(X))
    assert ours.score(X, y) == theirs.score(X, y)


def test_partial_fit_needs_a_final_step_with_partial_fit():
    pipe = make_incremental_pipeline(StandardScaler(), SVC())
    assert not hasattr(pipe, "partial_fit")


def test_step_params_reach_steps_without_routing():
    X, y = _tasks()[0]
    weights = np.linspace(0.5, 2.0, len(y))
    pipe = make_incremental_pipeline(
        _PartialFitRecorder(), _FitOnceRecorder(), SGDClassifier(random_state=0)
    )
    pipe.partial_fit(
        X,
        y,
        classes=np.arange(6),
        _partialfitrecorder__sample_weight=weights,
        _fitoncerecorder__sample_weight=weights,
        sgdclassifier__sample_weight=weights,
    )
    (method, received), transform_call = pipe[0].received_
    assert method == "partial_fit" and received is weights
    assert transform_call == ("transform", None)
    assert pipe[1].fits_[0] is weights
    by_hand = SGDClassifier(random_state=0).partial_fit(
        X, y, classes=np.arange(6), sample_weight=weights
    )
    assert_allclose(pipe[-1].coef_, by_hand.coef_, rtol=0, atol=1e-10)


def test_metadata_routing_reaches_steps():
    X, y = _tasks()[0]
    weights = np.linspace(0.5, 2.0, len(y))
    with config_context(enable_metadata_routing=True):
        pipe = make_incremental_pipeline(
            _PartialFitRecorder()
            .set_partial_fit_request(sample_weight=True)
            .set_transform_request(scale=True),
            _FitOnceRecorder().set_fit_request(sample_weight=True),
            SGDClassifier(random_state=0).set_partial_fit_request(sample_weight=True),
        )
        pipe.partial_fit(X, y, classes=np.arange(6), sample_weight=weights, scale=2.0)
        assert pipe[0].received_ == [("partial_fit", weights), ("transform", 2.0)]
        assert pipe[1].fits_[0] is weights
        by_hand = SGDClassifier(random_state=0).partial_fit(
            2.0 * X, y, classes=np.arange(6), sample_weight=weights
        )
        assert_allclose(pipe[-1].coef_, by_hand.coef_, rtol=0, atol=1e-10)


def test_metadata_routing_rejects_unrequested_metadata():
    X, y = _tasks()[0]
    with config_context(enable_metadata_routing=True):
        pipe = make_incremental_pipeline(_PartialFitRecorder(), SGDClassifier())
        with pytest.raises(UnsetMetadataPassedError):
            pipe.partial_fit(X, y, classes=np.arange(6), sample_weight=np.ones(len(y)))


def test_bad_parameter_names_are_rejected():
    X, y = _tasks()[0]
    pipe = make_incremental_pipeline(StandardScaler(), SGDClassifier())
    with pytest.raises(ValueError, match="does not accept the sample_weight"):
        pipe.partial_fit(X, y, sample_weight=np.ones(len(y)))
    with pytest.raises(ValueError, match="names no step"):
        pipe.partial_fit(X, y, nostep__sample_weight=np.ones(len(y)))


def _lifelong_stream(n_tasks=10, classes_per_task=10, n_features=1024, seed=0):
    """Class-incremental stream with a session shift per task, and shifted test rows.

    Each class is a centre plus noise; each task's training rows come from their
    own session (an offset and per-feature gains), test rows of every class from
    one more, unseen session.
    """
    rng = np.random.default_rng(seed)
    n_classes = n_tasks * classes_per_task
    centres = rng.normal(size=(n_classes, n_features))

    def session(y, strength):
        offset = strength * rng.normal(size=n_features)
        gains = 1.0 + 0.2 * strength * rng.normal(size=n_features)
        noise = 0.8 * rng.normal(size=(len(y), n_features))
        return (centres[y] + noise) * gains + offset

    tasks = []
    for task in range(n_tasks):
        y = np.repeat(np.arange(task * classes_per_task, (task + 1) * classes_per_task), 20)
        tasks.append((session(y, 0.0 if task == 0 else 0.5), y))
    y_test = np.repeat(np.arange(n_classes), 5)
    return tasks, (session(y_test, 0.5), y_test)


def test_paper_chain_streams_ten_tasks_with_slam():
    tasks, (X_test, y_test) = _lifelong_stream()
    pipe = make_incremental_pipeline(
        AnalyticDomainAdapter(),
        GaussianRandomProjection(384, random_state=0),
        Normalizer(),
        SLAMClassifier(random_state=0),
    )
    for X, y in tasks:
        pipe.partial_fit(X, y, classes=np.arange(100))
    assert pipe[0].n_calls_ == 10
    assert_array_equal(pipe.classes_, np.arange(100))
    predicted = pipe.predict(X_test)
    # 100 classes, chance 1%: the first task's classes are still recognised after
    # nine more tasks (no forgetting), and so are the last ones.
    assert np.mean(predicted[y_test < 10] == y_test[y_test < 10]) > 0.5
    assert np.mean(predicted == y_test) > 0.5


def test_neural_adapter_streams_in_the_pipeline():
    pytest.importorskip("torch")
    from sklearn_acil import DisentangledDomainAdapter

    tasks = _tasks()
    pipe = make_incremental_pipeline(
        DisentangledDomainAdapter(bottleneck=4, style_dim=2, max_epochs=2, random_state=0),
        Normalizer(),
        SGDClassifier(random_state=0),
    )
    adapter = clone(pipe[0])
    sgd = clone(pipe[-1])
    for X, y in tasks:
        pipe.partial_fit(X, y, classes=np.arange(6))
        Xt = Normalizer().transform(adapter.partial_fit_transform(X))
        sgd.partial_fit(Xt, y, classes=np.arange(6))
    assert pipe[0].n_calls_ == 3
    assert_allclose(pipe[-1].coef_, sgd.coef_, rtol=0, atol=1e-10)


# --- Which steps keep learning ------------------------------------------------


class _StreamSafeRecorder(_PartialFitRecorder):
    """A third-party step that declares itself stream-safe."""

    _stream_safe = True


def test_default_freezes_a_standard_scaler_after_the_first_call():
    tasks = _tasks()
    pipe = make_incremental_pipeline(StandardScaler(), SGDClassifier(random_state=0))
    pipe.partial_fit(*tasks[0], classes=np.arange(6))
    frozen = joblib.hash(pipe[0])
    by_hand = StandardScaler().fit(tasks[0][0])
    sgd = SGDClassifier(random_state=0).partial_fit(
        by_hand.transform(tasks[0][0]), tasks[0][1], classes=np.arange(6)
    )
    for X, y in tasks[1:]:
        pipe.partial_fit(X, y)
        sgd.partial_fit(by_hand.transform(X), y)
    assert joblib.hash(pipe[0]) == frozen
    assert pipe[0].n_samples_seen_ == len(tasks[0][0])
    assert_allclose(pipe[-1].coef_, sgd.coef_, rtol=0, atol=1e-10)


def test_opting_in_updates_the_scaler():
    tasks = _tasks()
    pipe = make_incremental_pipeline(
        StandardScaler(), SGDClassifier(random_state=0), update_steps=["standardscaler"]
    )
    for X, y in tasks:
        pipe.partial_fit(X, y, classes=np.arange(6))
    every_row = np.vstack([X for X, _ in tasks])
    assert pipe[0].n_samples_seen_ == len(every_row)
    assert_allclose(pipe[0].mean_, every_row.mean(axis=0), rtol=1e-12)
    assert_allclose(pipe[0].var_, every_row.var(axis=0), rtol=1e-12)


def test_stream_safe_steps_keep_learning():
    tasks = _tasks()
    pipe = make_incremental_pipeline(
        MomentAligner(),
        SessionAligner(),
        _StreamSafeRecorder(),
        _PartialFitRecorder(),
        SGDClassifier(random_state=0),
    )
    for X, y in tasks:
        pipe.partial_fit(X, y, classes=np.arange(6))
    assert pipe[0].n_calls_ == len(tasks)
    assert pipe[1].n_samples_seen_ == sum(len(y) for _, y in tasks)
    methods = [method for method, _ in pipe[2].received_]
    assert methods.count("partial_fit") == len(tasks)
    methods = [method for method, _ in pipe[3].received_]
    assert methods.count("partial_fit") == 1 and methods.count("transform") == len(tasks)


def test_a_prefitted_step_is_not_refitted():
    tasks = _tasks()
    scaler = StandardScaler().fit(tasks[2][0])
    fitted = joblib.hash(scaler)
    pipe = make_incremental_pipeline(scaler, SGDClassifier(random_state=0))
    for X, y in tasks:
        pipe.partial_fit(X, y, classes=np.arange(6))
    assert joblib.hash(scaler) == fitted


@pytest.mark.parametrize(
    "update_steps, message",
    [
        (["nostep"], "no step of the pipeline"),
        (["sgdclassifier"], "final step"),
        (["gaussianrandomprojection"], "no partial_fit"),
    ],
)
def test_update_steps_are_checked_before_anything_learns(update_steps, message):
    X, y = _tasks()[0]
    pipe = make_incremental_pipeline(
        StandardScaler(),
        GaussianRandomProjection(4, random_state=0),
        SGDClassifier(random_state=0),
        update_steps=update_steps,
    )
    before = joblib.hash(pipe)
    with pytest.raises(ValueError, match=message):
        pipe.partial_fit(X, y, classes=np.arange(6))
    assert joblib.hash(pipe) == before


# --- All-or-nothing calls -------------------------------------------------------


def test_a_bad_sample_weight_for_the_classifier_leaves_the_aligner_unchanged():
    # The case of issue 11: the aligner must not keep the failed call's rows.
    tasks = _tasks()
    pipe = make_incremental_pipeline(MomentAligner(), ACILClassifier())
    X, y = tasks[0]
    with pytest.raises(ValueError):
        pipe.partial_fit(5 * X + 3, y, acilclassifier__sample_weight=-np.ones(len(y)))
    assert not hasattr(pipe[0], "n_calls_")
    pipe.partial_fit(X, y)
    before = joblib.hash(pipe)
    X, y = tasks[1]
    with pytest.raises(ValueError):
        pipe.partial_fit(5 * X + 3, y, acilclassifier__sample_weight=-np.ones(len(y)))
    assert joblib.hash(pipe) == before
    assert pipe[0].n_calls_ == 1


def _learns_then_fails(method):
    def learns_then_fails(self, *args, **kwargs):
        method(self, *args, **kwargs)  # change the step's state first
        raise RuntimeError("injected failure")

    return learns_then_fails


def _fails(method):
    def fails(self, *args, **kwargs):
        raise RuntimeError("injected failure")

    return fails


# (step index, class, method) of the injected failure, for the pipeline below:
# a stream-safe aligner, an opted-in scaler, a frozen projection, an aligner
# at the end of the chain, and the final classifier (which updates coef_ in place).
FAILURES = [
    (0, AnalyticDomainAdapter, "partial_fit_transform", _learns_then_fails),
    (1, StandardScaler, "partial_fit", _learns_then_fails),
    (1, StandardScaler, "transform", _fails),
    (2, GaussianRandomProjection, "transform", _fails),
    (3, SessionAligner, "partial_fit_transform", _learns_then_fails),
    (4, SGDClassifier, "partial_fit", _learns_then_fails),
]


@pytest.mark.parametrize(
    "index, cls, method, failure", FAILURES, ids=[f"{c.__name__}.{m}" for _, c, m, _ in FAILURES]
)
def test_a_failure_in_any_step_restores_every_step(monkeypatch, index, cls, method, failure):
    def pipeline():
        return make_incremental_pipeline(
            AnalyticDomainAdapter(),
            StandardScaler(),
            GaussianRandomProjection(6, random_state=0),
            SessionAligner(),
            SGDClassifier(random_state=0),
            update_steps=["standardscaler"],
        )

    tasks = _tasks()
    pipe, never_failed = pipeline(), pipeline()
    for X, y in tasks[:2]:
        pipe.partial_fit(X, y, classes=np.arange(6))
        never_failed.partial_fit(X, y, classes=np.arange(6))
    steps = list(pipe.steps)
    before = [joblib.hash(step) for _, step in steps]
    with monkeypatch.context() as patch:
        patch.setattr(cls, method, failure(getattr(cls, method)))
        with pytest.raises(RuntimeError, match="injected failure"):
            pipe.partial_fit(*tasks[2])
    assert isinstance(pipe[index], cls)
    assert pipe.steps == steps
    assert [joblib.hash(step) for _, step in pipe.steps] == before
    # ... and the stream goes on as if the failed call never happened.
    pipe.partial_fit(*tasks[2])
    never_failed.partial_fit(*tasks[2])
    assert_allclose(pipe[-1].coef_, never_failed[-1].coef_, rtol=0, atol=1e-12)


def test_an_analytic_final_step_is_restored_without_a_deep_copy(monkeypatch):
    # The analytic classifiers only rebind their attributes (_rebinds_state):
    # the pipeline keeps their attribute dict, and a failed call inside the
    # classifier still leaves every step byte-identical.
    import copy

    import sklearn_acil._analytic as analytic

    tasks = _tasks()
    pipe = make_incremental_pipeline(SessionAligner(), SLAMClassifier(random_state=0))
    for X, y in tasks[:2]:
        pipe.partial_fit(X, y, classes=np.arange(6))
    before = [joblib.hash(step) for _, step in pipe.steps]
    copied = []
    real_deepcopy = copy.deepcopy

    def recording_deepcopy(value, *args, **kwargs):
        copied.append(type(value).__name__)
        return real_deepcopy(value, *args, **kwargs)

    def absorb_fails(*args, **kwargs):
        raise RuntimeError("injected failure")

    with monkeypatch.context() as patch:
        patch.setattr("sklearn_acil._utils.copy.deepcopy", recording_deepcopy)
        patch.setattr(analytic, "absorb", absorb_fails)
        with pytest.raises(RuntimeError, match="injected failure"):
            pipe.partial_fit(*tasks[2])
    assert copied == ["SessionAligner"]
    assert [joblib.hash(step) for _, step in pipe.steps] == before
    reference = make_incremental_pipeline(SessionAligner(), SLAMClassifier(random_state=0))
    for X, y in tasks:
        reference.partial_fit(X, y, classes=np.arange(6))
    pipe.partial_fit(*tasks[2])
    assert_array_equal(pipe.decision_function(tasks[2][0]), reference.decision_function(tasks[2][0]))


def test_a_failed_call_restores_a_neural_final_step(monkeypatch):
    pytest.importorskip("torch")
    from baselines import FineTuneClassifier

    from _check_instances import NET_SMALL

    def pipeline():
        return make_incremental_pipeline(
            GaussianRandomProjection(8, random_state=0), FineTuneClassifier(**NET_SMALL)
        )

    tasks = _tasks()
    pipe, never_failed = pipeline(), pipeline()
    pipe.partial_fit(*tasks[0], classes=np.arange(6))
    never_failed.partial_fit(*tasks[0], classes=np.arange(6))
    X_test = tasks[1][0]
    before = pipe.predict_proba(X_test)
    net = pipe[-1]
    with monkeypatch.context() as patch:
        patch.setattr(
            FineTuneClassifier,
            "partial_fit",
            _learns_then_fails(FineTuneClassifier.partial_fit),
        )
        with pytest.raises(RuntimeError, match="injected failure"):
            pipe.partial_fit(*tasks[1])
    assert pipe[-1] is net
    assert_allclose(pipe.predict_proba(X_test), before, rtol=0, atol=0)
    # The restored network and its optimizer train on as if nothing had failed.
    pipe.partial_fit(*tasks[1])
    never_failed.partial_fit(*tasks[1])
    assert not np.allclose(pipe.predict_proba(X_test), before)
    assert_allclose(pipe.predict_proba(X_test), never_failed.predict_proba(X_test), atol=1e-6)
