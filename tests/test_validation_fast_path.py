"""fast_validate_data: the same outcome as scikit-learn's validate_data on every input,
bit-identical estimators, and its fast path really taken on a plain numpy call."""

import warnings

import joblib
import numpy as np
import pandas as pd
import pytest
import sklearn
from scipy import sparse
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils import validation as sklearn_validation
from sklearn.utils.validation import validate_data

from sklearn_acil import AnalyticClassifier, SLAMClassifier
from sklearn_acil import _validation
from sklearn_acil._validation import fast_validate_data

FLOATS = [np.float64, np.float32]
N, D = 12, 5


class _Dummy(ClassifierMixin, BaseEstimator):
    """A bare classifier: the same tags for validate_data as the analytic one."""


def _rows(seed=0, n=N, d=D):
    return np.random.default_rng(seed).normal(size=(n, d))


def _read_only(X):
    X = X.copy()
    X.flags.writeable = False
    return X


def _with(X, index, value):
    X = X.copy()
    X[index] = value
    return X


_X = _rows()
_LABELS = np.arange(N) % 3

# Inputs that the fast path takes, and every neighbour of them that it must leave
# to scikit-learn (converted, warned about, or refused there).
X_CASES = {
    "float64": _X,
    "float32": _X.astype(np.float32),
    "fortran": np.asfortranarray(_X),
    "strided": _rows(n=N, d=2 * D)[:, ::2],
    "read-only": _read_only(_X),
    "broadcast": np.broadcast_to(_X[:1], (N, D)),
    "one row": _X[:1],
    "one feature": _X[:, :1],
    "int64": np.arange(N * D).reshape(N, D),
    "bool": _X > 0,
    "float16": _X.astype(np.float16),
    "big-endian": _X.astype(">f8"),
    "complex": _X + 1j,
    "object": _X.astype(object),
    "nan": _with(_X, (3, 2), np.nan),
    "inf": _with(_X, (0, 0), np.inf),
    "-inf float32": _with(_X, (5, 4), -np.inf).astype(np.float32),
    "sum overflows": np.full((N, D), 1e308),
    "1-D": _X[0],
    "3-D": _X.reshape(N, D, 1),
    "scalar": np.float64(1.0),
    "no rows": _X[:0],
    "no features": _X[:, :0],
    "other feature count": _rows(d=D + 1),
    "list": _X.tolist(),
    "dataframe": pd.DataFrame(_X, columns=[f"f{i}" for i in range(D)]),
    "dataframe other names": pd.DataFrame(_X, columns=[f"g{i}" for i in range(D)]),
    "matrix": np.asmatrix(_X),
    "masked": np.ma.masked_array(_X),
    "sparse": sparse.csr_matrix(_X),
}

Y_CASES = {
    "int": _LABELS,
    "int32": _LABELS.astype(np.int32),
    "uint8": _LABELS.astype(np.uint8),
    "bool": _LABELS == 1,
    "str": _LABELS.astype(str),
    "bytes": _LABELS.astype(bytes),
    "strided": np.arange(2 * N)[::2] % 3,
    "read-only": _read_only(_LABELS),
    "float integers": _LABELS.astype(float),
    "float nan": _with(_LABELS.astype(float), 0, np.nan),
    "object": _LABELS.astype(object),
    "column": _LABELS.reshape(-1, 1),
    "two columns": np.stack([_LABELS, _LABELS], axis=1),
    "scalar": np.int64(1),
    "shorter": _LABELS[:-1],
    "longer": np.append(_LABELS, 0),
    "list": _LABELS.tolist(),
    "series": pd.Series(_LABELS),
    "masked": np.ma.masked_array(_LABELS),
    "none": None,
}

# Estimator states before the call: (reset, rows the estimator was fitted on).
STATES = {
    "first call": (True, None),
    "fitted on arrays": (False, _X),
    "fitted on a dataframe": (False, X_CASES["dataframe"]),
}


def _same_values(a, b):
    return np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")


def _outcome(validate, estimator, reset, *data):
    """What a validation does: its output or its error, its warnings, and the estimator after."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            output = validate(estimator, *data, reset=reset, dtype=FLOATS)
        except Exception as exc:  # the error itself is the outcome compared
            output = exc
    warned = [(w.category, str(w.message)) for w in caught]
    return output, warned, {k: v for k, v in vars(estimator).items() if k.endswith("_in_")}


def _assert_same_output(fast, full, data):
    if isinstance(full, Exception):
        assert type(fast) is type(full)
        assert str(fast) == str(full)
        return
    assert not isinstance(fast, Exception), fast
    fast, full = (fast, full) if isinstance(full, tuple) else ((fast,), (full,))
    for got, want, given in zip(fast, full, data, strict=True):
        assert type(got) is type(want)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert _same_values(got, want)
        # No copy where scikit-learn makes none, and the same object for X.
        assert np.shares_memory(got, given) == np.shares_memory(want, given)
    assert (fast[0] is data[0]) == (full[0] is data[0])


def _assert_same_outcome(fast, full, data):
    _assert_same_output(fast[0], full[0], data)
    assert fast[1] == full[1]
    assert fast[2].keys() == full[2].keys()
    for name, value in full[2].items():
        assert np.array_equal(fast[2][name], value)


def _estimator_in(state):
    reset, fitted_on = STATES[state]
    estimator = _Dummy()
    if fitted_on is not None:
        validate_data(estimator, fitted_on, reset=True)
    return estimator, reset


@pytest.mark.parametrize("dispatch", [False, True])
@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("x_case", X_CASES)
def test_rows_validate_as_scikit_learn_validates_them(x_case, state, dispatch):
    X = X_CASES[x_case]
    with sklearn.config_context(array_api_dispatch=dispatch):
        fast_estimator, reset = _estimator_in(state)
        full_estimator, _ = _estimator_in(state)
        fast = _outcome(fast_validate_data, fast_estimator, reset, X)
        full = _outcome(validate_data, full_estimator, reset, X)
    _assert_same_outcome(fast, full, (X,))


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("x_case", ["float64", "float32", "one row", "nan", "1-D", "no rows", "list", "dataframe"])
@pytest.mark.parametrize("y_case", Y_CASES)
def test_rows_and_labels_validate_as_scikit_learn_validates_them(y_case, x_case, state):
    X, y = X_CASES[x_case], Y_CASES[y_case]
    if x_case == "one row" and y is not None and np.ndim(y) == 1 and len(y) == N:
        y = y[:1]
    fast_estimator, reset = _estimator_in(state)
    full_estimator, _ = _estimator_in(state)
    fast = _outcome(fast_validate_data, fast_estimator, reset, X, y)
    full = _outcome(validate_data, full_estimator, reset, X, y)
    _assert_same_outcome(fast, full, (X, y))


@pytest.fixture
def full_validation_only(monkeypatch):
    """A switch that sends every input through scikit-learn's full validate_data."""

    def switch():
        monkeypatch.setattr(_validation, "_is_plain_float_matrix", lambda X, dtype: False)

    return switch


def _stream(seed=0, n=90, d=6, n_classes=6):
    rng = np.random.default_rng(seed)
    y = rng.integers(0, n_classes, size=n)
    X = rng.normal(size=(n_classes, d))[y] + 0.3 * rng.normal(size=(n, d))
    return X, y


def _fitted(make):
    X, y = _stream()
    return make().partial_fit(X[:40], y[:40], classes=np.arange(6)), X, y


def _a_call(call, make):
    """The estimator after ``call`` on a fitted one: its state, or the error, and warnings."""
    est, X, y = _fitted(make)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = call(est, X, y)
        except Exception as exc:  # the error itself is the outcome compared
            result = exc
        probe = _stream(1)[0]
        outputs = [est.decision_function(probe), est.predict_proba(probe), est.novelty_score(probe)]
    return result, [(w.category, str(w.message)) for w in caught], joblib.hash(est.__dict__), outputs


def _as_frame(X):
    return pd.DataFrame(X, columns=[f"f{i}" for i in range(X.shape[1])])


CALLS = {
    # accepted
    "float64": lambda est, X, y: est.partial_fit(X[40:72], y[40:72]),
    "float32": lambda est, X, y: est.partial_fit(X[40:72].astype(np.float32), y[40:72]),
    "fortran": lambda est, X, y: est.partial_fit(np.asfortranarray(X[40:72]), y[40:72]),
    "read-only": lambda est, X, y: est.partial_fit(_read_only(X[40:72]), _read_only(y[40:72])),
    "one row": lambda est, X, y: est.partial_fit(X[40:41], y[40:41]),
    "strided labels": lambda est, X, y: est.partial_fit(X[40:80:2], y[40:80:2]),
    "weights": lambda est, X, y: est.partial_fit(X[40:72], y[40:72], sample_weight=np.arange(32.0)),
    "int rows": lambda est, X, y: est.partial_fit(np.round(X[40:72] * 10).astype(int), y[40:72]),
    "float labels": lambda est, X, y: est.partial_fit(X[40:72], y[40:72].astype(float)),
    "list": lambda est, X, y: est.partial_fit(X[40:72].tolist(), y[40:72].tolist()),
    "fit": lambda est, X, y: est.fit(X[40:], y[40:]),
    "fit float32": lambda est, X, y: est.fit(X[40:].astype(np.float32), y[40:]),
    "fit strings": lambda est, X, y: est.fit(X, np.array(list("abcdef"))[y]),
    "fit bools": lambda est, X, y: est.fit(X, y > 2),
    "fit dataframe then arrays": lambda est, X, y: est.fit(_as_frame(X[:40]), y[:40]).partial_fit(X[40:], y[40:]),
    "unlearn": lambda est, X, y: est.unlearn(X[:40], y[:40]),
    "select_reg": lambda est, X, y: est.select_reg(X[40:], y[40:], regs=[0.01, 1.0]),
    # refused
    "nan": lambda est, X, y: est.partial_fit(_with(X[40:72], (0, 0), np.nan), y[40:72]),
    "inf": lambda est, X, y: est.partial_fit(_with(X[40:72], (3, 1), np.inf), y[40:72]),
    "1-D rows": lambda est, X, y: est.partial_fit(X[40], y[40:41]),
    "3-D rows": lambda est, X, y: est.partial_fit(X[40:72, :, None], y[40:72]),
    "no rows": lambda est, X, y: est.partial_fit(X[:0], y[:0]),
    "other feature count": lambda est, X, y: est.partial_fit(X[40:72, :5], y[40:72]),
    "float labels with fractions": lambda est, X, y: est.partial_fit(X[40:72], y[40:72] + 0.5),
    "string labels after numbers": lambda est, X, y: est.partial_fit(X[40:72], y[40:72].astype(str)),
    "column labels": lambda est, X, y: est.partial_fit(X[40:72], y[40:72, None]),
    "fewer labels": lambda est, X, y: est.partial_fit(X[40:72], y[40:71]),
    "more labels": lambda est, X, y: est.partial_fit(X[40:72], y[40:73]),
    "negative weights": lambda est, X, y: est.partial_fit(X[40:72], y[40:72], sample_weight=-np.ones(32)),
    "unlearn other feature count": lambda est, X, y: est.unlearn(X[:40, :5], y[:40]),
    # predictions
    "predict one row": lambda est, X, y: est.decision_function(X[40:41]),
    "predict float32": lambda est, X, y: est.predict_proba(X[40:].astype(np.float32)),
    "predict list": lambda est, X, y: est.predict(X[40:].tolist()),
    "predict dataframe": lambda est, X, y: est.predict_proba(_as_frame(X[40:])),
    "predict nan": lambda est, X, y: est.predict(_with(X[40:], (2, 2), np.nan)),
    "predict 1-D": lambda est, X, y: est.predict(X[40]),
    "predict no rows": lambda est, X, y: est.predict(X[:0]),
    "predict other feature count": lambda est, X, y: est.decision_function(X[40:, :5]),
    "novelty other feature count": lambda est, X, y: est.novelty_score(X[40:, 1:]),
}


def _bitwise_equal(a, b):
    return type(a) is type(b) and a.dtype == b.dtype and _same_values(a, b)


@pytest.mark.parametrize("make", [AnalyticClassifier, lambda: SLAMClassifier(random_state=0)], ids=["acil", "slam"])
@pytest.mark.parametrize("call", CALLS)
def test_estimator_is_bit_identical_to_the_full_validation(call, make, full_validation_only):
    fast = _a_call(CALLS[call], make)
    full_validation_only()
    full = _a_call(CALLS[call], make)
    if isinstance(full[0], Exception):
        assert type(fast[0]) is type(full[0]) and str(fast[0]) == str(full[0])
    elif isinstance(full[0], np.ndarray):
        assert _bitwise_equal(fast[0], full[0])
    assert fast[1] == full[1]  # the same warnings (feature names, column y)
    assert fast[2] == full[2]  # the same state, bit for bit
    assert all(_bitwise_equal(got, want) for got, want in zip(fast[3], full[3]))


def test_plain_streaming_call_skips_check_array(monkeypatch):
    X, y = _stream()
    est = AnalyticClassifier().partial_fit(X[:40], y[:40], classes=np.arange(6))

    def no_check_array(*args, **kwargs):
        raise AssertionError("check_array called")

    monkeypatch.setattr(sklearn_validation, "check_array", no_check_array)
    est.partial_fit(X[40:72], y[40:72])
    est.partial_fit(X[72:73].astype(np.float32), y[72:73])
    assert est.decision_function(X[73:74]).shape == (1, 6)
    assert est.n_calls_ == 3
    # Everything else still goes through scikit-learn's check_array.
    with pytest.raises(AssertionError, match="check_array called"):
        est.partial_fit(X[40:72].tolist(), y[40:72])
    with pytest.raises(AssertionError, match="check_array called"):
        est.decision_function(X[40:41].astype(int))
