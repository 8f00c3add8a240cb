"""The class-incremental protocol on a tiny generated stream."""

import numpy as np
import pytest
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.linear_model import SGDClassifier
from sklearn.utils import Bunch

from benchmarks.experiment import run_methods
from benchmarks.protocol import ClassIncrementalStream, run_protocol, split_tasks, stream_from_bunch
from benchmarks.registry import Method


class RecordingClassifier(ClassifierMixin, BaseEstimator):
    """Remembers the calls it gets and predicts a fixed label map.

    Predicts the true label for classes learned so far except the ones in
    ``wrong``, which it maps to the smallest learned class; unlearned classes are
    predicted as the smallest learned class too (a learner never predicts them).
    """

    def __init__(self, wrong=()):
        self.wrong = wrong

    def partial_fit(self, X, y, classes=None):
        self.calls_ = getattr(self, "calls_", []) + [(np.unique(y).tolist(), None if classes is None else list(classes))]
        self.learned_ = sorted(set(getattr(self, "learned_", [])) | set(np.unique(y).tolist()))
        return self

    def predict(self, X):
        labels = X[:, 0].astype(int)  # the tiny stream stores the label in column 0
        known = np.isin(labels, self.learned_) & ~np.isin(labels, self.wrong)
        return np.where(known, labels, self.learned_[0])


def _labelled_stream(n_classes=6, n_tasks=3, per_class=4, sessions=("a", "b")):
    rng = np.random.default_rng(0)
    y = np.repeat(np.arange(n_classes), per_class)
    X = np.column_stack([y, rng.normal(size=y.size)])
    tests = {s: (X.copy(), y.copy()) for s in sessions}
    return ClassIncrementalStream(X, y, tests, split_tasks(y, n_tasks))


def test_split_tasks_in_label_order():
    tasks = split_tasks([5, 3, 9, 0, 1, 2, 3], 3)
    assert [t.tolist() for t in tasks] == [[0, 1], [2, 3], [5, 9]]
    with pytest.raises(ValueError, match="n_tasks"):
        split_tasks([0, 1], 3)


def test_one_partial_fit_per_task_with_all_classes_declared():
    stream = _labelled_stream()
    estimator = RecordingClassifier()
    run_protocol(estimator, stream)
    assert [labels for labels, _ in estimator.calls_] == [[0, 1], [2, 3], [4, 5]]
    assert all(classes == list(range(6)) for _, classes in estimator.calls_)


def test_seen_all_and_matrix_of_a_perfect_learner():
    record = run_protocol(RecordingClassifier(), _labelled_stream())[None]
    # perfect on learned classes: Seen 1 after each task, All = learned share of rows
    np.testing.assert_allclose(record.seen, 1.0)
    np.testing.assert_allclose(record.all[:, 0], [2 / 6, 4 / 6, 1.0])
    expected = np.array([[1, 0, 0], [1, 1, 0], [1, 1, 1]], dtype=float)
    np.testing.assert_allclose(record.session_matrix, expected)
    assert record.matrix.shape == (2, 3, 3)


def test_unseen_classes_masked_from_seen_but_counted_in_all():
    # class 1 always wrong: after task 0, Seen = 1/2 (class 0 of {0, 1}), All = 1/6
    record = run_protocol(RecordingClassifier(wrong=(1,)), _labelled_stream())[None]
    np.testing.assert_allclose(record.seen[:, 0], [1 / 2, 3 / 4, 5 / 6])
    np.testing.assert_allclose(record.all[:, 0], [1 / 6, 3 / 6, 5 / 6])
    np.testing.assert_allclose(record.session_matrix[:, 0], [0.5, 0.5, 0.5])


def test_each_session_evaluated_separately():
    stream = _labelled_stream()
    X_b, y_b = stream.tests["b"]
    keep = y_b != 0  # session b has no row of class 0
    stream.tests["b"] = (X_b[keep], y_b[keep])
    record = run_protocol(RecordingClassifier(wrong=(1,)), stream)[None]
    assert record.sessions == ["a", "b"]
    # after task 0 in session b the only learned class present is 1, always wrong
    assert record.seen[0, 1] == 0.0
    assert record.matrix[1, 0, 0] == 0.0
    assert record.seen[0, 0] == 0.5


def test_several_predictors_share_one_training_run():
    estimator = RecordingClassifier()
    records = run_protocol(
        estimator,
        _labelled_stream(),
        predictors={"right": lambda est, X: est.predict(X), "zero": lambda est, X: np.zeros(len(X), dtype=int)},
    )
    assert len(estimator.calls_) == 3
    np.testing.assert_allclose(records["right"].seen, 1.0)
    np.testing.assert_allclose(records["zero"].all[:, 0], 1 / 6)
    assert records["right"].fit_time == records["zero"].fit_time


def test_each_call_predicts_one_whole_session_in_time_order():
    stream = _labelled_stream(sessions=("a", "b", "c"))
    for offset, session in enumerate(stream.sessions):
        X, y = stream.tests[session]
        stream.tests[session] = (X[offset:], y[offset:])  # sessions of different lengths
    calls = []

    def recording(estimator, X):
        calls.append(X.copy())
        return estimator.predict(X)

    run_protocol(RecordingClassifier(), stream, predictors={"a row": recording, "another": recording})
    # per task, per predictor, one call per session, each the session's rows exactly
    expected = [stream.tests[s][0] for _ in range(3) for _ in range(2) for s in ("a", "b", "c")]
    assert len(calls) == len(expected)
    for seen, rows in zip(calls, expected):
        np.testing.assert_array_equal(seen, rows)


def test_final_only_evaluations_run_after_the_last_task():
    calls = []

    def counting(estimator, X):
        calls.append(len(X))
        return estimator.predict(X)

    records = run_protocol(RecordingClassifier(), _labelled_stream(), predictors={"every": _predict, "last": counting}, final_only={"last"})
    assert len(calls) == 2  # one call per session, after task 3 only
    assert np.isnan(records["last"].all[:2]).all() and np.isnan(records["last"].matrix[:, :2]).all()
    np.testing.assert_array_equal(records["last"].all[2], records["every"].all[2])
    np.testing.assert_array_equal(records["last"].session_matrix[2], records["every"].session_matrix[2])
    with pytest.raises(ValueError, match="final_only"):
        run_protocol(RecordingClassifier(), _labelled_stream(), predictors={"every": _predict}, final_only={"other"})


def _predict(estimator, X):
    return estimator.predict(X)


def test_peak_memory_counts_allocations_of_the_run():
    class Allocating(RecordingClassifier):
        def partial_fit(self, X, y, classes=None):
            self.buffer_ = np.ones(2**20)  # 8 MiB kept
            return super().partial_fit(X, y, classes)

    record = run_protocol(Allocating(), _labelled_stream())[None]
    assert record.peak_memory >= 8 * 2**20
    assert record.wall_time == record.fit_time + record.predict_time


def test_stream_from_bunch_uses_split_and_sessions():
    rng = np.random.default_rng(0)
    session = ["s1"] * 8 + ["s1"] * 4 + ["s2"] * 4
    split = ["train"] * 8 + ["test"] * 8
    y = np.array([0, 1, 2, 3] * 4)
    import pandas as pd

    frame = pd.DataFrame({"session": session, "split": split, "place": y})
    bunch = Bunch(frame=frame, data=rng.normal(size=(16, 3)), target=y, train_session="s1", test_sessions=["s1", "s2"])
    stream = stream_from_bunch(bunch, n_tasks=2)
    assert stream.X_train.shape == (8, 3)
    assert stream.sessions == ["s1", "s2"]
    assert [t.tolist() for t in stream.tasks] == [[0, 1], [2, 3]]
    assert stream.task_sizes() == [4, 4]
    bunch.test_sessions = ["s1", "s3"]
    with pytest.raises(ValueError, match="s3"):
        stream_from_bunch(bunch)


def test_stream_from_bunch_sorts_each_test_session_by_timestamp():
    import pandas as pd

    rng = np.random.default_rng(0)
    n_test = 6
    session = ["s1"] * 4 + ["s2"] * n_test
    split = ["train"] * 4 + ["test"] * n_test
    y = np.array([0, 1, 0, 1] + [0, 1, 0, 1, 0, 1])
    timestamp = np.array([0, 1, 2, 3] + [50, 10, 40, 10, 30, 20])  # shuffled, with a tie
    frame = pd.DataFrame({"session": session, "split": split, "timestamp": timestamp, "place": y})
    X = rng.normal(size=(len(y), 3))
    bunch = Bunch(frame=frame, data=X, target=y, train_session="s1", test_sessions=["s2"])
    X_test, y_test = stream_from_bunch(bunch, n_tasks=1).tests["s2"]
    order = 4 + np.array([1, 3, 5, 4, 2, 0])  # by time, the tie (rows 1 and 3) in table order
    np.testing.assert_array_equal(X_test, X[order])
    np.testing.assert_array_equal(y_test, y[order])


def test_run_methods_records_failure_and_keeps_going():
    stream = _labelled_stream()

    class Broken(RecordingClassifier):
        def partial_fit(self, X, y, classes=None):
            raise RuntimeError("boom")

    methods = [
        (Method(rows=("broken",), da_mode="No DA", family="baseline", build=lambda ctx: Broken()), ("broken",)),
        (
            Method(
                rows=("sgd",),
                da_mode="No DA",
                family="baseline",
                build=lambda ctx: SGDClassifier(random_state=ctx.random_state),
            ),
            ("sgd",),
        ),
        (
            Method(rows=("absent",), da_mode="No DA", family="baseline", build=None, requires=lambda: "torch missing"),
            ("absent",),
        ),
    ]
    results = run_methods(methods, stream, seeds=[0, 1], progress=False)
    by_name = {r.row: r for r in results}
    assert by_name["broken"].status == "failed" and "boom" in by_name["broken"].error
    assert by_name["sgd"].ok and len(by_name["sgd"].records) == 2
    assert by_name["absent"].status == "unavailable" and by_name["absent"].error == "torch missing"
    assert [record.all.shape for record in by_name["sgd"].records] == [(3, len(stream.sessions))] * 2


def test_stand_in_learner_is_deterministic_under_seed():
    stream = _labelled_stream(per_class=10)
    methods = [
        (
            Method(rows=("sgd",), da_mode="No DA", family="baseline", build=lambda ctx: SGDClassifier(random_state=ctx.random_state)),
            ("sgd",),
        )
    ]
    first = run_methods(methods, stream, seeds=[3], progress=False)[0].records[0]
    second = run_methods(methods, stream, seeds=[3], progress=False)[0].records[0]
    np.testing.assert_array_equal(first.all, second.all)
    np.testing.assert_array_equal(first.matrix, second.matrix)


def test_parallel_runs_give_the_serial_results():
    stream = _labelled_stream(per_class=10)

    def sgd(ctx):
        return SGDClassifier(random_state=ctx.random_state)

    methods = [
        (Method(rows=("sgd",), da_mode="No DA", family="baseline", build=sgd), ("sgd",)),
        (Method(rows=("perfect",), da_mode="No DA", family="baseline", build=lambda ctx: RecordingClassifier()), ("perfect",)),
    ]
    serial = run_methods(methods, stream, seeds=[0, 1], progress=False, n_jobs=1)
    parallel = run_methods(methods, stream, seeds=[0, 1], progress=False, n_jobs=2)
    assert [r.row for r in parallel] == ["sgd", "perfect"]
    for a, b in zip(serial, parallel):
        assert b.ok and len(b.records) == 2
        for ra, rb in zip(a.records, b.records):
            np.testing.assert_array_equal(ra.all, rb.all)
            np.testing.assert_array_equal(ra.matrix, rb.matrix)
