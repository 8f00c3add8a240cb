"""``compute_dtype="float32"``: float32 products, float64 state, against the float64 closed form.

The float32 option changes the rounding of each call's products only: W and the
logits after a multi-call stream stay within ``FLOAT32_RTOL`` of the float64 joint
ridge solve (measured about 1e-7 to 1e-6 here), the state stays float64 and exactly
symmetric, and the default stays the float64 computation (1e-9 of the closed form).
Each float32 test also checks that the error is above float64 rounding, so that an
option silently ignored would fail.
"""

import numpy as np
import pytest
import sklearn
from _oracle import Params, component_statistics, l2_columns, l2_rows
from sklearn.utils._param_validation import InvalidParameterError

from sklearn_acil import AnalyticClassifier, SLAMClassifier, _rls
from sklearn_acil._array_api import to_numpy

N_FEATURES, N_CLASSES = 24, 10
FLOAT32_RTOL = 2e-5
# Above float64 rounding: the float32 products did run.
FLOAT64_ROUNDING = 1e-11


def _calls(seed=0, n_calls=40):
    """A class-incremental stream of uneven calls (1 to 64 rows), clustered rows."""
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(N_CLASSES, N_FEATURES))
    calls = []
    for call in range(n_calls):
        known = 2 + (N_CLASSES - 2) * call // n_calls
        n_rows = [1, 5, 17, 64][call % 4]
        y = rng.integers(0, known, size=n_rows)
        if call == 0:
            y = np.arange(N_CLASSES).repeat(3)  # the first call covers the partition
        calls.append((centers[y] + 0.7 * rng.normal(size=(len(y), N_FEATURES)), y))
    return calls


def _stream(est, calls, convert=np.asarray):
    """Learn the calls, predicting after every call (the predict-ready path)."""
    for X, y in calls:
        est.partial_fit(convert(X), convert(y), classes=np.arange(N_CLASSES))
        est.decision_function(convert(X[:1]))
    return est


def _closed_form(calls):
    """W of the joint float64 ridge solve, and the logits of Eq. 17 on probe rows."""
    X = np.concatenate([X for X, _ in calls])
    y = np.concatenate([y for _, y in calls])
    Z = l2_rows(X)
    W = np.linalg.solve(0.1 * np.eye(N_FEATURES) + Z.T @ Z, Z.T @ np.eye(N_CLASSES)[y])
    probe = np.random.default_rng(99).normal(size=(50, N_FEATURES))
    return W, probe, 16.0 * l2_rows(probe) @ l2_columns(W)


def _relative(a, b):
    return float(np.abs(to_numpy(a) - b).max() / np.abs(b).max())


@pytest.mark.parametrize("solver", ["cholesky", "woodbury", "auto"])
def test_float32_compute_agrees_with_the_float64_closed_form(solver):
    calls = _calls()
    W, probe, logits = _closed_form(calls)
    est = _stream(AnalyticClassifier(solver=solver, compute_dtype="float32"), calls)
    (weights,) = est._snapshot.weights()
    assert FLOAT64_ROUNDING < _relative(weights, W) < FLOAT32_RTOL
    assert FLOAT64_ROUNDING < _relative(est.decision_function(probe), logits) < FLOAT32_RTOL


@pytest.mark.parametrize("solver", ["cholesky", "woodbury", "auto"])
def test_default_is_the_float64_computation(solver):
    calls = _calls()
    W, probe, logits = _closed_form(calls)
    est = _stream(AnalyticClassifier(solver=solver), calls)
    explicit = _stream(AnalyticClassifier(solver=solver, compute_dtype="float64"), calls)
    (weights,) = est._snapshot.weights()
    assert _relative(weights, W) < 1e-9
    assert _relative(est.decision_function(probe), logits) < 1e-9
    assert np.array_equal(explicit.decision_function(probe), est.decision_function(probe))


@pytest.mark.parametrize("solver", ["cholesky", "woodbury"])
def test_float32_mixture_agrees_with_the_float64_closed_form(solver):
    """SLAM (teacher's dense targets, 8 experts, eta_gmm and H-infinity): each expert's W."""
    calls = _calls(seed=1, n_calls=24)
    est = _stream(SLAMClassifier(solver=solver, compute_dtype="float32", random_state=0), calls)
    reference = _stream(SLAMClassifier(solver=solver, random_state=0), calls)
    X = np.concatenate([X for X, _ in calls])
    y = np.concatenate([y for _, y in calls])
    starts = np.cumsum([0] + [len(y) for _, y in calls])
    rows = [np.arange(a, b) for a, b in zip(starts[:-1], starts[1:])]
    precision, cross, _ = component_statistics(
        X, X, y, rows, Params.of(est), np.arange(N_CLASSES), est.partition_centers_
    )
    errors = [
        _relative(got, np.linalg.solve(R, Q))
        for got, R, Q in zip(est._snapshot.weights(), precision, cross)
    ]
    assert len(errors) == 8
    assert FLOAT64_ROUNDING < max(errors) < FLOAT32_RTOL
    probe = np.random.default_rng(5).normal(size=(50, N_FEATURES))
    error = _relative(est.decision_function(probe), reference.decision_function(probe))
    assert FLOAT64_ROUNDING < error < FLOAT32_RTOL


@pytest.mark.parametrize("solver", ["cholesky", "woodbury"])
@pytest.mark.parametrize("estimator", [AnalyticClassifier, SLAMClassifier])
def test_float32_compute_keeps_a_float64_exactly_symmetric_state(estimator, solver):
    est = _stream(estimator(solver=solver, compute_dtype="float32", random_state=0), _calls(seed=2))
    components = est._snapshot.components
    kept = [m for s in components for m in (s.precision, s.inverse) if m is not None]
    assert kept
    for matrix in kept:
        assert matrix.dtype == np.float64
        assert np.array_equal(matrix, matrix.T)
    for state in components:
        assert state.cross.dtype == np.float64 and state.weights.dtype == np.float64


@pytest.mark.parametrize("solver", ["cholesky", "woodbury"])
def test_float32_compute_sums_one_hot_targets_in_float64(solver):
    """Small calls' one-hot targets are dense; their ``Z^T Y`` is still float64 (exact sums)."""
    calls = _calls(seed=4, n_calls=12)
    est = _stream(AnalyticClassifier(solver=solver, compute_dtype="float32"), calls)
    X = np.concatenate([X for X, _ in calls])
    y = np.concatenate([y for _, y in calls])
    (state,) = est._snapshot.components
    assert _relative(state.cross, l2_rows(X).T @ np.eye(N_CLASSES)[y]) < 1e-13


def test_float32_sums_are_float64_and_symmetric():
    """The sums path of ``dask_partial_fit`` (``ComponentRows.sums``): Gram and cross products."""
    rng = np.random.default_rng(3)
    X, Y = rng.normal(size=(300, 40)), rng.normal(size=(300, 7))
    gram = _rls.gram(X, "float32")
    cross = _rls.cross_product(X, Y, "float32")
    assert gram.dtype == cross.dtype == np.float64
    assert np.array_equal(gram, gram.T)
    assert FLOAT64_ROUNDING < _relative(gram, X.T @ X) < 1e-6
    assert FLOAT64_ROUNDING < _relative(cross, X.T @ Y) < 1e-6
    assert np.array_equal(_rls.gram(X), X.T @ X)


def test_float32_dask_call_agrees_with_the_closed_form():
    pytest.importorskip("dask")
    import dask.array as da

    from sklearn_acil.distributed import dask_partial_fit

    calls = _calls(seed=4, n_calls=6)
    W, probe, logits = _closed_form(calls)
    est = AnalyticClassifier(compute_dtype="float32")
    for X, y in calls:
        dask_partial_fit(est, da.from_array(X, chunks=8), da.from_array(y, chunks=8), classes=np.arange(N_CLASSES))
    assert FLOAT64_ROUNDING < _relative(est.decision_function(probe), logits) < FLOAT32_RTOL


@pytest.mark.parametrize("value", ["float16", "f32", np.float32, None])
def test_bad_compute_dtype_is_refused_and_changes_nothing(value):
    X, y = _calls()[0]
    est = AnalyticClassifier(compute_dtype=value)
    with pytest.raises(InvalidParameterError, match="compute_dtype"):
        est.partial_fit(X, y)
    assert not hasattr(est, "classes_")


@pytest.mark.parametrize("solver", ["cholesky", "woodbury"])
@pytest.mark.parametrize("namespace", ["torch", "array_api_strict"])
def test_float32_compute_on_the_array_api(namespace, solver):
    """On torch and array_api_strict the products run in float32 there; the state is float64 there."""
    module = pytest.importorskip(namespace)
    convert = lambda a: module.asarray(np.array(a))  # noqa: E731
    calls = _calls(n_calls=12)
    W, probe, logits = _closed_form(calls)
    with sklearn.config_context(array_api_dispatch=True):
        est = _stream(AnalyticClassifier(solver=solver, compute_dtype="float32"), calls, convert)
        scores = est.decision_function(convert(probe))
        (weights,) = est._snapshot.weights()
        state = est._snapshot.components[0]
        matrix = state.precision if state.precision is not None else state.inverse
        assert matrix.dtype == module.float64 and weights.dtype == module.float64
    assert FLOAT64_ROUNDING < _relative(weights, W) < FLOAT32_RTOL
    assert FLOAT64_ROUNDING < _relative(scores, logits) < FLOAT32_RTOL
