"""Saved mid-stream (pickle, joblib, skops), loaded, two more calls: the same as never saved."""

import pickle

import joblib
import numpy as np
import pytest
from sklearn.base import BaseEstimator
from sklearn.preprocessing import Normalizer
from sklearn.random_projection import GaussianRandomProjection

import sklearn_acil
from sklearn_acil import (
    ACILClassifier,
    AnalyticClassifier,
    AnalyticDomainAdapter,
    GMMACILClassifier,
    HACILClassifier,
    MomentAligner,
    OpenSetClassifier,
    SessionAligner,
    SLAMClassifier,
    TaskSpecialistTeacher,
    UACILClassifier,
    make_incremental_pipeline,
    make_place_recognizer,
)
from sklearn_acil._spatial import SpatialQuantizer
from sklearn_acil.persistence import _MOVED_TYPES, TRUSTED_TYPES, trusted_types

sio = pytest.importorskip("skops.io")
from skops.io.exceptions import UntrustedTypesFoundException  # noqa: E402

N_CLASSES = 9
N_FEATURES = 10


def _tasks(seed=0, n_rows=270):
    """Three class-incremental tasks; each later task is shifted, as a new session."""
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(N_CLASSES, N_FEATURES))
    y = rng.integers(0, N_CLASSES, size=n_rows)
    X = centers[y] + 0.5 * rng.normal(size=(n_rows, N_FEATURES))
    tasks = []
    for t in range(3):
        rows = y // 3 == t
        tasks.append((X[rows] * (1 + 0.2 * t) + 0.3 * t, y[rows]))
    return X, y, tasks


def _classifier_case(make):
    """Learn by partial_fit; what must match is the decision function."""

    def learn(est, X, y, t):
        est.partial_fit(X, y, classes=np.arange(N_CLASSES) if t == 0 else None)

    def output(est, X):
        return [est.predict_proba(X), est.predict(X)]

    return make, learn, output


def _aligner_case(make):
    """Learn by partial_fit_transform; its training output must match too."""

    def learn(est, X, y, t):
        return est.partial_fit_transform(X, y)

    def output(est, X):
        return [est.transform(X)]

    return make, learn, output


def _fit_once_case(make, columns=slice(None)):
    """Fitted once: the later calls only use it."""

    def learn(est, X, y, t):
        if t == 0:
            est.fit(X[:, columns], y)
        return est.transform(X[:, columns]) if hasattr(est, "transform") else est.predict(X)

    def output(est, X):
        if hasattr(est, "transform"):
            return [est.transform(X[:, columns])]
        return [est.decision_function(X), est.predict(X)]

    return make, learn, output


NUMPY_CASES = {
    "AnalyticClassifier": _classifier_case(lambda: AnalyticClassifier(solver="auto")),
    "ACILClassifier-woodbury": _classifier_case(lambda: ACILClassifier(solver="woodbury")),
    "UACILClassifier": _classifier_case(UACILClassifier),
    "GMMACILClassifier": _classifier_case(lambda: GMMACILClassifier(random_state=0)),
    "HACILClassifier": _classifier_case(HACILClassifier),
    "SLAMClassifier-projection": _classifier_case(
        lambda: SLAMClassifier(
            random_state=0, projection=GaussianRandomProjection(6, random_state=0)
        )
    ),
    "TaskSpecialistTeacher": _fit_once_case(TaskSpecialistTeacher),
    "MomentAligner": _aligner_case(lambda: MomentAligner(inference="batch")),
    "AnalyticDomainAdapter": _aligner_case(lambda: AnalyticDomainAdapter(inference="batch")),
    "SessionAligner": _aligner_case(lambda: SessionAligner(mode="causal")),
    "SpatialQuantizer": _fit_once_case(
        lambda: SpatialQuantizer(method="kmeans", n_places=5, random_state=0), slice(0, 2)
    ),
    "IncrementalPipeline": _classifier_case(
        lambda: make_incremental_pipeline(
            AnalyticDomainAdapter(), Normalizer(), SLAMClassifier(random_state=0)
        )
    ),
    "OpenSetClassifier": _classifier_case(
        lambda: OpenSetClassifier(
            SLAMClassifier(random_state=0, keep_feature_statistics=True), kind="cosine", threshold=0.5
        )
    ),
    "make_place_recognizer": _classifier_case(lambda: make_place_recognizer(n_codes=4)),
}


def _torch_cases():
    from baselines import FineTuneClassifier

    from sklearn_acil import DisentangledDomainAdapter

    return {
        "DisentangledDomainAdapter": _aligner_case(
            lambda: DisentangledDomainAdapter(bottleneck=4, style_dim=2, max_epochs=3, random_state=0)
        ),
        "FineTuneClassifier": _classifier_case(
            lambda: FineTuneClassifier(hidden_units=8, max_epochs=2, random_state=0)
        ),
    }


TORCH_CASES = _torch_cases()


def _round_trip(est, how, tmp_path):
    if how == "pickle":
        return pickle.loads(pickle.dumps(est))
    if how == "joblib":
        joblib.dump(est, tmp_path / "est.joblib")
        return joblib.load(tmp_path / "est.joblib")
    data = sio.dumps(est)
    return sio.loads(data, trusted=trusted_types())


def _assert_saved_mid_stream_continues_identically(case, how, tmp_path):
    make, learn, output = case
    X, y, tasks = _tasks()
    uninterrupted = make()
    expected_calls = []
    for t, (Xt, yt) in enumerate(tasks):
        expected_calls.append(learn(uninterrupted, Xt, yt, t))
        if t == 0:
            # The same history as the saved one: a prediction after the first call
            # (after it, the analytic classifier keeps W up to date in each call,
            # equal to the W solved later to rounding, not bit for bit).
            output(uninterrupted, X)
    expected = output(uninterrupted, X)

    est = make()
    got_calls = [learn(est, *tasks[0], 0)]
    output(est, X)  # fills lazy caches (the analytic W), which must survive too
    est = _round_trip(est, how, tmp_path)
    got_calls += [learn(est, Xt, yt, t) for t, (Xt, yt) in enumerate(tasks) if t > 0]
    for got, want in zip(got_calls + output(est, X), expected_calls + expected, strict=True):
        if want is None:
            assert got is None
        else:
            assert np.array_equal(np.asarray(got), np.asarray(want))


@pytest.mark.parametrize("how", ["pickle", "joblib", "skops"])
@pytest.mark.parametrize("name", sorted(NUMPY_CASES))
def test_numpy_estimator_saved_mid_stream_continues_identically(name, how, tmp_path):
    _assert_saved_mid_stream_continues_identically(NUMPY_CASES[name], how, tmp_path)


@pytest.mark.parametrize("how", ["pickle", "joblib"])
@pytest.mark.parametrize("name", sorted(TORCH_CASES))
def test_torch_estimator_saved_mid_stream_continues_identically(name, how, tmp_path):
    _assert_saved_mid_stream_continues_identically(TORCH_CASES[name], how, tmp_path)


def _fitted_dumps():
    X, y, tasks = _tasks(1)
    for make, learn, _ in NUMPY_CASES.values():
        est = make()
        learn(est, *tasks[0], 0)
        yield sio.dumps(est)
    labels = np.array([f"place-{c}" for c in y], dtype=object)
    yield sio.dumps(ACILClassifier().partial_fit(X, labels))


def test_trusted_types_are_what_skops_reports_for_our_estimators():
    reported = set()
    for data in _fitted_dumps():
        reported |= set(sio.get_untrusted_types(data=data))
    assert reported == set(TRUSTED_TYPES) - set(_MOVED_TYPES)
    assert trusted_types() == sorted(TRUSTED_TYPES)


@pytest.mark.parametrize("how", ["pickle", "skops"])
@pytest.mark.parametrize("old_path", _MOVED_TYPES)
def test_estimator_saved_under_its_old_module_path_loads_and_continues(old_path, how, monkeypatch):
    """A file saved before the aligners and presets moved names their old module path."""
    old_module, name = old_path.rsplit(".", 1)
    make, learn, output = next(case for key, case in NUMPY_CASES.items() if key.split("-")[0] == name)
    X, _, tasks = _tasks()
    uninterrupted, est = make(), make()
    expected = [learn(uninterrupted, Xt, yt, t) for t, (Xt, yt) in enumerate(tasks)][1:]
    learn(est, *tasks[0], 0)
    with monkeypatch.context() as patch:
        patch.setattr(type(est), "__module__", old_module)
        data = pickle.dumps(est) if how == "pickle" else sio.dumps(est)
    if how == "pickle":
        assert old_module.encode() in data
        est = pickle.loads(data)
    else:
        assert old_path in sio.get_untrusted_types(data=data)
        est = sio.loads(data, trusted=trusted_types())
    assert type(est) is type(uninterrupted)
    got = [learn(est, Xt, yt, t) for t, (Xt, yt) in enumerate(tasks) if t > 0]
    for got, want in zip(got + output(est, X), expected + output(uninterrupted, X), strict=True):
        assert np.array_equal(np.asarray(got), np.asarray(want))


def test_every_numpy_estimator_of_the_package_is_trusted():
    torch_based = {"DisentangledDomainAdapter"}
    exported = {
        f"{obj.__module__}.{obj.__qualname__}"
        for name in sklearn_acil.__all__
        if name not in torch_based
        and isinstance(obj := getattr(sklearn_acil, name), type)
        and issubclass(obj, BaseEstimator)
    }
    assert exported <= set(trusted_types())


def test_skops_refuses_to_load_without_the_trusted_list():
    X, y, _ = _tasks(2)
    data = sio.dumps(SLAMClassifier(random_state=0).partial_fit(X, y))
    with pytest.raises(UntrustedTypesFoundException):
        sio.loads(data)


def test_preset_pickled_under_its_former_module_loads():
    # Pickles written before the presets moved to sklearn_acil._presets name them
    # sklearn_acil._analytic.<Preset> (protocol 0 spells the class path as text).
    X, y, tasks = _tasks()
    clf = SLAMClassifier(random_state=0).partial_fit(*tasks[0], classes=np.arange(N_CLASSES))
    data = pickle.dumps(clf, protocol=0)
    assert b"sklearn_acil._presets\nSLAMClassifier" in data
    old = pickle.loads(data.replace(b"sklearn_acil._presets\n", b"sklearn_acil._analytic\n"))
    assert type(old) is SLAMClassifier
    np.testing.assert_array_equal(old.decision_function(X), clf.decision_function(X))
