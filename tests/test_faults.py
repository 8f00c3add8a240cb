"""Faults a sweep of bad-input, fault, persistence and concurrency probes found, one test each.

Parameters changed after fitting, a prediction racing ``set_params``, one-row
sessions, aligner overflow, an interrupted report write, and the memory of the
call records kept for ``unlearn``.
"""

import copy
import json
import pickle
import warnings

import numpy as np
import pytest
from sklearn.utils._param_validation import (
    InvalidParameterError,
    generate_invalid_param_val,
    make_constraint,
)

from benchmarks import report_files
from benchmarks.experiment import MethodResult
from benchmarks.protocol import RunRecord
from benchmarks.results_table import from_method_results
from sklearn_acil import (
    ACILClassifier,
    AnalyticClassifier,
    AnalyticDomainAdapter,
    MomentAligner,
    SessionAligner,
    SpatialQuantizer,
    TaskSpecialistTeacher,
    UACILClassifier,
    make_incremental_pipeline,
)


def _classes(n_classes=4, d=8, per_class=30, noise=0.3, seed=0):
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(n_classes), per_class)
    X = rng.normal(size=(n_classes, d))[y] + noise * rng.normal(size=(y.size, d))
    order = rng.permutation(y.size)
    return X[order], y[order]


def _invalid_values(estimator, name):
    """What check_param_validation tries: a value of no valid type, then one bad value per constraint."""
    values = [type("BadType", (), {})()]
    for constraint in estimator._parameter_constraints[name]:
        try:
            values.append(generate_invalid_param_val(make_constraint(constraint)))
        except NotImplementedError:
            pass
    return values


def _refused_and_unchanged(estimator, name, call):
    """Every invalid value of ``name`` makes ``call`` raise InvalidParameterError; nothing else changes."""
    valid = getattr(estimator, name)
    before = dict(vars(estimator))
    for bad in _invalid_values(estimator, name):
        estimator.set_params(**{name: bad})
        with pytest.raises(InvalidParameterError, match=f"'{name}' parameter"):
            call(estimator)
        estimator.set_params(**{name: valid})
        assert vars(estimator).keys() == before.keys()
        for attribute, value in before.items():
            assert vars(estimator)[attribute] is value, (name, bad, attribute)


# --- 1. parameters changed after fitting are validated where they act --------------

X, Y = _classes()


@pytest.mark.parametrize("name", AnalyticClassifier._CALL_PARAMS)
def test_post_fit_parameters_refused_by_partial_fit_and_unlearn(name):
    clf = AnalyticClassifier(targets="teacher", hinf_gamma=5.0).fit(X[:60], Y[:60])
    _refused_and_unchanged(clf, name, lambda est: est.partial_fit(X[60:], Y[60:]))
    _refused_and_unchanged(clf, name, lambda est: est.unlearn(X[:60], Y[:60]))


@pytest.mark.parametrize("name", AnalyticClassifier._PREDICT_PARAMS)
@pytest.mark.parametrize(
    "method", ["predict", "decision_function", "predict_proba", "predict_log_proba", "score"]
)
def test_post_fit_parameters_refused_by_predictions(name, method):
    clf = ACILClassifier().fit(X, Y)
    expected = clf.decision_function(X)
    args = (X, Y) if method == "score" else (X,)
    _refused_and_unchanged(clf, name, lambda est: getattr(est, method)(*args))
    np.testing.assert_array_equal(clf.decision_function(X), expected)


@pytest.mark.parametrize("name", ["kappa", "T_base", "delta"])
def test_post_fit_parameters_refused_by_select_reg(name):
    clf = ACILClassifier(reg=0.5).fit(X[::2], Y[::2])
    _refused_and_unchanged(clf, name, lambda est: est.select_reg(X[1::2], Y[1::2], regs=[1e-3, 1.0]))
    assert clf.reg == 0.5


def test_nan_reg_does_not_corrupt_the_state():
    """The sweep's case: reg=nan used to shift R by NaN for good."""
    clf = ACILClassifier().fit(X, Y)
    clf.set_params(reg=float("nan"))
    with pytest.raises(InvalidParameterError):
        clf.partial_fit(X[:5], Y[:5])
    clf.set_params(reg=0.1)
    assert np.isfinite(clf.decision_function(X)).all()
    assert clf.n_calls_ == 1
    for tiny in (0.0, -1.0, 1e-300):
        with pytest.raises(InvalidParameterError):
            ACILClassifier(reg=tiny).fit(X, Y)
        with pytest.raises(InvalidParameterError):
            clf.set_params(reg=tiny).predict(X)
    with pytest.raises(ValueError, match="at least"):
        clf.set_params(reg=0.1).select_reg(X, Y, regs=[1e-300, 1.0])


@pytest.mark.parametrize(
    "make, names, call",
    [
        (lambda: SessionAligner().fit(X), ["mode", "eps", "warm_up"], lambda est: est.transform(X)),
        (lambda: SessionAligner().fit(X), ["eps", "warm_up"], lambda est: est.new_session()),
        (lambda: MomentAligner().fit(X), ["eps", "inference"], lambda est: est.partial_fit(X + 1.0)),
        (lambda: MomentAligner().fit(X), ["inference"], lambda est: est.transform(X)),
        (
            lambda: MomentAligner(inference="batch").fit(X),
            ["eps"],
            lambda est: est.transform(X),
        ),
        (
            lambda: AnalyticDomainAdapter().fit(X, Y),
            ["alpha", "reg", "eps", "inference"],
            lambda est: est.partial_fit(X + 1.0, Y),
        ),
        (lambda: TaskSpecialistTeacher().fit(X, Y), ["kappa"], lambda est: est.predict(X)),
        (lambda: SpatialQuantizer(n_places=3).fit(X[:, :2]), ["method"], lambda est: est.transform(X[:, :2])),
    ],
)
def test_post_fit_parameters_refused_by_the_other_estimators(make, names, call):
    for name in names:
        _refused_and_unchanged(make(), name, call)


def test_session_aligner_negative_eps_gives_an_error_not_nan():
    aligner = SessionAligner().fit(X).set_params(eps=-1)
    with pytest.raises(InvalidParameterError, match="'eps' parameter of SessionAligner.transform"):
        aligner.transform(X)


# --- 2. a prediction reads the state and the parameters at one moment ------------


@pytest.mark.parametrize("method", ["decision_function", "predict_proba", "novelty_score"])
def test_prediction_during_partial_fit_and_set_params_reads_one_moment(monkeypatch, method):
    """Another thread's partial_fit and set_params(reg=5.0) land while a prediction is under way.

    Made deterministic by running them inside the prediction, just before its
    responsibilities come back: the prediction must be that of the estimator as it
    was when it started (old state, old reg), never the old state with reg 5.0.
    """
    clf = ACILClassifier(reg=0.1).fit(X[:60], Y[:60])
    before = copy.deepcopy(clf)
    mixed = copy.deepcopy(clf).set_params(reg=5.0)
    original = AnalyticClassifier._student_and_responsibilities
    interfered = []

    def interfering(self, *args, **kwargs):
        result = original(self, *args, **kwargs)
        if not interfered:
            interfered.append(True)
            self.partial_fit(X[60:], Y[60:])
            self.set_params(reg=5.0)
        return result

    monkeypatch.setattr(AnalyticClassifier, "_student_and_responsibilities", interfering)
    got = getattr(clf, method)(X)
    assert interfered and clf.n_calls_ == 2 and clf.reg == 5.0
    np.testing.assert_allclose(got, getattr(before, method)(X), rtol=1e-12, atol=1e-12)
    assert not np.allclose(got, getattr(mixed, method)(X))


# --- 3. one-row sessions in session mode ----------------------------------------


def test_one_row_sessions_keep_the_accuracy_of_causal_mode():
    X_train, y_train = _classes(n_classes=8, d=16, per_class=40, noise=0.4, seed=1)
    X_test, y_test = _classes(n_classes=8, d=16, per_class=25, noise=0.4, seed=1)
    X_test = X_test + 0.05  # a small domain shift
    accuracy, caught = {}, {}
    for mode in ("session", "causal"):
        pipe = make_incremental_pipeline(SessionAligner(mode=mode), ACILClassifier())
        pipe.partial_fit(X_train, y_train)
        with warnings.catch_warnings(record=True) as caught[mode]:
            warnings.simplefilter("always")
            predicted = np.concatenate([pipe.predict(X_test[i : i + 1]) for i in range(len(y_test))])
        accuracy[mode] = np.mean(predicted == y_test)
    assert accuracy["causal"] > 0.9
    assert abs(accuracy["session"] - accuracy["causal"]) <= 0.02
    assert len(caught["session"]) == len(y_test) and not caught["causal"]
    assert all("fewer than warm_up=10" in str(w.message) for w in caught["session"])


def test_sessions_from_warm_up_rows_on_are_aligned():
    aligner = SessionAligner(warm_up=3).fit(X)
    session = 2.0 * X[:3] + 5.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        aligned = aligner.transform(session)
    np.testing.assert_allclose(aligned.mean(axis=0), aligner.mean_)
    with pytest.warns(UserWarning, match="2 rows, fewer than warm_up=3"):
        np.testing.assert_array_equal(aligner.transform(session[:2]), session[:2])


# --- 4. moments that overflow float64 -------------------------------------------

OVERFLOW = "overflows float64"


@pytest.mark.parametrize(
    "aligner", [SessionAligner(), MomentAligner(), AnalyticDomainAdapter()], ids=type
)
def test_aligners_refuse_rows_whose_moments_overflow(aligner):
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match=OVERFLOW):
        aligner.fit(X * 1e200, Y)
    assert not hasattr(aligner, "n_features_in_")
    aligner.fit(X, Y)
    fitted = dict(vars(aligner))
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match=OVERFLOW):
        aligner.partial_fit(X * 1e200, Y)
    assert all(vars(aligner)[name] is value for name, value in fitted.items())


@pytest.mark.parametrize(
    "aligner",
    [SessionAligner(), SessionAligner(mode="causal"), MomentAligner(inference="batch")],
    ids=["session", "causal", "moment-batch"],
)
def test_transform_refuses_sessions_whose_moments_overflow(aligner):
    aligner.fit(X)
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match=OVERFLOW):
        aligner.transform(X * 1e200)
    assert np.isfinite(aligner.transform(X)).all()


def test_online_session_refuses_overflowing_frames_and_keeps_its_state():
    online = SessionAligner(mode="causal", warm_up=1).fit(X).new_session()
    online.transform(X[:5])
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match=OVERFLOW):
        online.transform(X[5:10] * 1e200)
    assert online.n_frames_seen_ == 5


# --- 5. report writing is all or nothing ------------------------------------------

SESSIONS = ["s1", "s2"]


def _results(level, n_seeds):
    """Stand-in results of one row, Seen accuracy ``level`` everywhere, over ``n_seeds`` seeds."""
    records = []
    for seed in range(n_seeds):
        seen = np.full((2, 2), level + 0.01 * seed)
        matrix = np.zeros((2, 2, 2))
        matrix[:, np.tril_indices(2)[0], np.tril_indices(2)[1]] = level
        records.append(RunRecord(seen, seen / 2, matrix, SESSIONS, 1.0, 0.5, 2**20))
    seeds = list(range(n_seeds))
    result = MethodResult("Vanilla", "Vanilla", "No DA", "variant", records=records, seeds=seeds)
    return from_method_results([result], 2, SESSIONS, seeds)


INFO = {
    "data": "stand-in",
    "dataset": "synthetic",
    "n_tasks": 2,
    "headers": ["T01 (00-01)", "T02 (02-03)"],
    "samples": [10, 10],
    "sessions": SESSIONS,
    "test_rows": {s: 5 for s in SESSIONS},
    "n_features": 4,
    "n_classes": 4,
}


def _folder(path):
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


def _quick_plot(*args):
    """A stand-in for the plots (matplotlib takes seconds): the path's file, written."""
    path = args[-1]
    path.write_bytes(repr(args[1:-1]).encode())
    return path


def test_interrupted_report_write_leaves_the_previous_run(tmp_path, monkeypatch):
    for name in ("plot_all_accuracy", "plot_da_modes", "plot_test_time", "plot_accuracy_matrix"):
        monkeypatch.setattr(report_files.plots, name, _quick_plot)
    out = tmp_path / "results"
    report_files.write_reports(_results(0.8, 2), {**INFO, "seeds": [0, 1]}, {"run": 1}, out)
    (out / "speed.md").write_text("another command's report")
    previous = _folder(out)
    assert "table1_spread.csv" in previous

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt  # a Ctrl-C after the tables, before results.json

    with monkeypatch.context() as patch:
        patch.setattr(report_files.results_json, "results_payload", interrupted)
        with pytest.raises(KeyboardInterrupt):
            report_files.write_reports(_results(0.3, 1), {**INFO, "seeds": [0]}, {"run": 2}, out)
    assert _folder(out) == previous
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]

    written = report_files.write_reports(_results(0.3, 1), {**INFO, "seeds": [0]}, {"run": 2}, out)
    now = _folder(out)
    assert json.loads(now["results.json"])["config"] == {"run": 2}
    assert now["table1.csv"] != previous["table1.csv"]
    # one seed: no spread table, and the previous run's does not stay behind
    assert "table1_spread.csv" not in now
    assert now["speed.md"] == b"another command's report"
    assert set(now) - {"speed.md"} == {path.name for path in written.values()} <= report_files.REPORT_FILES
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


# --- 6. the call records' memory -----------------------------------------------------


def _one_row_stream(clf, n_calls):
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(n_calls, 4))
    labels = np.arange(n_calls) % 2
    clf.partial_fit(rows[:2], labels[:2], classes=[0, 1])
    for i in range(2, n_calls):
        clf.partial_fit(rows[i : i + 1], labels[i : i + 1])
    return rows, labels


def test_capped_call_records_bound_the_pickled_size():
    uncapped = ACILClassifier()
    _one_row_stream(uncapped, 600)
    for cap in (0, 16):
        sizes = {}
        for n_calls in (60, 600):
            clf = ACILClassifier(max_call_records=cap)
            _one_row_stream(clf, n_calls)
            assert len(clf._snapshot.call_etas) == cap
            sizes[n_calls] = len(pickle.dumps(clf))
        assert sizes[600] - sizes[60] < 64
        # 48 bytes a call without a cap
        assert len(pickle.dumps(uncapped)) - sizes[600] > 40 * (600 - 1 - cap)


def test_capped_records_say_which_calls_can_still_be_unlearned():
    """Whole calls (teacher targets) are unlearned from their records: a dropped one is refused."""
    clf = UACILClassifier(max_call_records=2)
    X_a, y_a = _classes(seed=1)
    calls = [(X_a[i::3], y_a[i::3]) for i in range(3)]
    for X_call, y_call in calls:
        clf.partial_fit(X_call, y_call, classes=np.arange(4))
    snapshot = clf._snapshot
    with pytest.raises(ValueError, match="match none of the 2 calls"):
        clf.unlearn(*calls[0])
    assert clf._snapshot is snapshot
    clf.unlearn(*calls[2])
    assert len(clf._snapshot.call_etas) == 1
    # one-hot targets need no record: any learned rows are unlearned
    acil = ACILClassifier(max_call_records=0).fit(X_a, y_a)
    never = ACILClassifier().fit(X_a[y_a != 3], y_a[y_a != 3])
    acil.unlearn(X_a[y_a == 3], y_a[y_a == 3])
    np.testing.assert_allclose(acil.predict_proba(X_a)[:, :3], never.predict_proba(X_a), atol=1e-10)


def test_merge_keeps_the_cap():
    first, second = ACILClassifier(max_call_records=3), ACILClassifier(max_call_records=3)
    _one_row_stream(first, 10)
    _one_row_stream(second, 10)
    assert len(first.merge(second)._snapshot.call_etas) == 3
