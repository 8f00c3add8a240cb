"""The recursive least-squares state (Eq. 15-16): each form against the closed form and each other."""


import pickle

import numpy as np
import pytest

from sklearn_acil import _rls
from sklearn_acil._array_api import cholesky


def _rows(seed, n_rows, n_features=12, n_classes=5):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n_rows, n_features))
    Y = rng.random(size=(n_rows, n_classes))
    return X, Y


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def test_woodbury_update_is_equation_16():
    X, Y = _rls.weighted_rows(*_rows(0, 7), np.ones(7))
    state = _rls.initial_state(12, 5, reg=0.1, form="woodbury")
    state = _rls.woodbury_update(state, *_rows(1, 30), eta=1.0)
    eta = 0.96
    K = state.inverse
    # Eq. 16 written literally, with the explicit B x B inverse.
    literal = K - eta * K @ X.T @ np.linalg.inv(np.eye(7) + eta * X @ K @ X.T) @ X @ K
    updated = _rls.woodbury_update(state, X, Y, eta)
    assert _relative(updated.inverse, literal) < 1e-12
    # ... and it is the inverse of the updated precision.
    precision = np.linalg.inv(K) + eta * X.T @ X
    assert _relative(updated.inverse, np.linalg.inv(precision)) < 1e-10
    assert np.allclose(updated.cross, state.cross + X.T @ Y, rtol=0, atol=1e-12)


@pytest.mark.parametrize("form", ["cholesky", "woodbury"])
def test_stream_equals_closed_form_ridge(form):
    X, Y = _rows(2, 400)
    etas = [1.0, 0.96, 1.2, 1.0]
    chunks = np.array_split(np.arange(400), [1, 90, 250])
    state = _rls.initial_state(12, 5, reg=0.1, form=form)
    precision = 0.1 * np.eye(12)
    for chunk, eta in zip(chunks, etas):
        state = _rls.update_state(state, X[chunk], Y[chunk], eta, form)
        precision += eta * X[chunk].T @ X[chunk]
    closed_form = np.linalg.solve(precision, X.T @ Y)
    assert _relative(_rls.solve_weights(state), closed_form) < 1e-9


def test_forms_agree_and_convert():
    X, Y = _rows(3, 200)
    states = {
        form: _rls.initial_state(12, 5, reg=0.1, form="woodbury" if form == "woodbury" else "cholesky")
        for form in ("cholesky", "woodbury", "auto")
    }
    for chunk in np.array_split(np.arange(200), [1, 3, 40, 41]):
        for form in states:
            states[form] = _rls.update_state(states[form], X[chunk], Y[chunk], 1.1, form)
    weights = {form: _rls.solve_weights(s) for form, s in states.items()}
    assert _relative(weights["woodbury"], weights["cholesky"]) < 1e-9
    assert _relative(weights["auto"], weights["cholesky"]) < 1e-9
    assert _relative(_rls.inverse_of(states["cholesky"]), states["woodbury"].inverse) < 1e-9


def test_auto_prefers_woodbury_for_small_calls_and_cholesky_for_large():
    state = _rls.initial_state(384, 10, reg=0.1, form="cholesky")
    woodbury_state = _rls.initial_state(384, 10, reg=0.1, form="woodbury")
    assert _rls.choose_form(woodbury_state, 1, "auto") == "woodbury"
    assert _rls.choose_form(state, 2048, "auto") == "cholesky"
    assert _rls.choose_form(state, 1, "cholesky") == "cholesky"


def test_updates_do_not_modify_their_inputs():
    X, Y = _rows(4, 20)
    for form in ("cholesky", "woodbury"):
        state = _rls.initial_state(12, 5, reg=0.1, form=form)
        before = [None if a is None else a.copy() for a in (state.precision, state.inverse, state.cross)]
        _rls.update_state(state, X, Y, 1.0, form)
        after = (state.precision, state.inverse, state.cross)
        for old, new in zip(before, after):
            assert (old is None and new is None) or np.array_equal(old, new)


def test_merge_counts_the_regularizer_once():
    X, Y = _rows(5, 100)
    whole = _rls.update_state(_rls.initial_state(12, 5, 0.1, "cholesky"), X, Y, 1.0, "cholesky")
    first = _rls.update_state(_rls.initial_state(12, 5, 0.1, "cholesky"), X[:30], Y[:30], 1.0, "cholesky")
    second = _rls.update_state(_rls.initial_state(12, 5, 0.1, "woodbury"), X[30:], Y[30:], 1.0, "woodbury")
    merged = _rls.merge_states(first, second, reg=0.1, form="cholesky")
    assert _relative(merged.precision, whole.precision) < 1e-12
    assert _relative(_rls.solve_weights(merged), _rls.solve_weights(whole)) < 1e-10


def test_reindex_moves_columns():
    X, Y = _rows(6, 10, n_classes=2)
    state = _rls.gram_update(_rls.initial_state(12, 2, 0.1, "cholesky"), X, Y, 1.0)
    wider = _rls.reindex_classes(state, np.array([1, 3]), 4)
    assert np.array_equal(wider.cross[:, [1, 3]], state.cross)
    assert not wider.cross[:, [0, 2]].any()


def test_woodbury_state_stays_exactly_symmetric():
    X, Y = _rows(7, 600)
    state = _rls.initial_state(12, 5, reg=0.1, form="woodbury")
    for chunk in np.array_split(np.arange(600), 50):
        state = _rls.woodbury_update(state, X[chunk], Y[chunk], eta=0.96)
    assert np.array_equal(state.inverse, state.inverse.T)


def test_woodbury_stores_the_lower_triangle_and_mirrors_it_once():
    X, Y = _rows(11, 40)
    state = _rls.woodbury_update(_rls.initial_state(12, 5, reg=0.1, form="woodbury"), X[:20], Y[:20], 1.0)
    state = _rls.woodbury_update(state, X[20:], Y[20:], 0.96)
    lower = state.inverse_lower
    closed_form = np.linalg.inv(0.1 * np.eye(12) + X[:20].T @ X[:20] + 0.96 * X[20:].T @ X[20:])
    # Only the lower triangle is written: the upper one is stale (not symmetric).
    assert _relative(np.tril(lower), np.tril(closed_form)) < 1e-12
    assert not np.array_equal(lower, lower.T)
    assert state.has_inverse and "inverse" not in vars(state)
    full = state.inverse
    assert np.array_equal(full, full.T) and np.array_equal(np.tril(full), np.tril(lower))
    assert state.inverse is full  # mirrored on first use, then kept
    assert _relative(full, closed_form) < 1e-12


@pytest.mark.parametrize("compute_dtype", ["float64", "float32"])
def test_gram_update_stores_the_lower_triangle_of_r(compute_dtype):
    X, Y = _rows(13, 40)
    state = _rls.gram_update(_rls.initial_state(12, 5, reg=0.1, form="cholesky"), X[:25], Y[:25], 1.0, compute_dtype)
    state = _rls.gram_update(state, X[25:], Y[25:], 0.96, compute_dtype)
    closed_form = 0.1 * np.eye(12) + X[:25].T @ X[:25] + 0.96 * X[25:].T @ X[25:]
    tolerance = 1e-14 if compute_dtype == "float64" else 1e-6
    assert _relative(np.tril(state.precision_lower), np.tril(closed_form)) < tolerance
    assert state.has_precision and not state.has_inverse and "precision" not in vars(state)
    assert np.array_equal(state.precision, state.precision.T)
    assert _relative(state.precision, closed_form) < tolerance
    copy = pickle.loads(pickle.dumps(state))
    assert "precision" not in vars(copy) and np.array_equal(copy.precision_lower, state.precision_lower)
    # W is solved from the triangle alone.
    ridge = np.linalg.solve(closed_form, X.T @ Y)
    assert _relative(_rls.solve_weights(state), ridge) < (1e-12 if compute_dtype == "float64" else 1e-4)


@pytest.mark.parametrize("size", [1, 5, 31, 32, 33, 70])
def test_mirror_lower_copies_the_lower_triangle_over_the_upper(size):
    matrix = np.random.default_rng(size).normal(size=(size, size))
    expected = np.tril(matrix) + np.tril(matrix, -1).T
    assert np.array_equal(_rls._mirror_lower(matrix.copy()), expected)


def test_a_triangle_state_pickles_once_and_continues_identically():
    X, Y = _rows(12, 30)
    state = _rls.initial_state(12, 5, reg=0.1, form="woodbury").replaced(weights=np.zeros((12, 5)))
    state = _rls.woodbury_update(state, X[:10], Y[:10], 1.0)
    state.inverse  # the mirrored copy is a cache: not pickled
    copy = pickle.loads(pickle.dumps(state))
    assert "inverse" not in vars(copy) and np.array_equal(copy.inverse_lower, state.inverse_lower)
    assert len(pickle.dumps(state)) < len(pickle.dumps(state.inverse_lower)) + len(pickle.dumps(state.cross)) * 3
    after, after_copy = (_rls.woodbury_update(s, X[10:], Y[10:], 1.0) for s in (state, copy))
    for name in ("inverse_lower", "cross", "weights"):
        assert np.array_equal(getattr(after, name), getattr(after_copy, name))


def test_a_state_pickled_before_the_triangle_layout_loads():
    full = np.linalg.inv(0.1 * np.eye(3) + np.ones((3, 3)))
    old = _rls.RLSState.__new__(_rls.RLSState)
    old.__setstate__({"precision": None, "inverse": full, "cross": np.ones((3, 2)), "weights": None})
    assert old.has_inverse and old.inverse is full and old.inverse_lower is full
    assert not old.has_precision and old.precision is None


@pytest.mark.parametrize("eta", [1.0, 0.96])
def test_woodbury_carries_weights_equal_to_the_closed_form(eta):
    X, Y = _rows(8, 300)
    weights = np.sqrt(np.random.default_rng(8).random(300) * 2)
    Xw, Yw = _rls.weighted_rows(X, Y, weights)
    state = _rls.initial_state(12, 5, reg=0.1, form="woodbury").replaced(weights=np.zeros((12, 5)))
    precision = 0.1 * np.eye(12)
    for chunk in np.array_split(np.arange(300), [1, 2, 40, 200]):
        state = _rls.woodbury_update(state, Xw[chunk], Yw[chunk], eta)
        W = state.weights
        precision += eta * Xw[chunk].T @ Xw[chunk]
        assert _relative(W, np.linalg.solve(precision, state.cross)) < 1e-10
    assert _relative(W, np.linalg.solve(precision, Xw.T @ Yw)) < 1e-10


def test_woodbury_carries_weights_with_sparse_targets():
    X, _ = _rows(9, 40)
    labels = np.random.default_rng(9).integers(0, 5, size=40)
    from sklearn_acil._targets import onehot_targets

    sparse_targets = onehot_targets(labels, 5, as_sparse=True)
    state = _rls.initial_state(12, 5, reg=0.1, form="woodbury").replaced(weights=np.zeros((12, 5)))
    updated = _rls.woodbury_update(state, X, sparse_targets, 1.0)
    expected = np.linalg.solve(0.1 * np.eye(12) + X.T @ X, X.T @ np.eye(5)[labels])
    assert _relative(updated.weights, expected) < 1e-10


@pytest.mark.parametrize("solver", ["cholesky", "woodbury", "auto"])
def test_predict_ready_update_carries_its_weights(solver):
    X, Y = _rows(10, 90)
    state = _rls.initial_state(12, 5, reg=0.1, form="both")
    state = _rls.update_state(state, X[:30], Y[:30], 1.0, solver)
    assert state.weights is None  # nobody asked for W: it stays lazy
    state = state.replaced(weights=_rls.solve_weights(state))
    state = _rls.update_state(state, X[30:], Y[30:], 1.0, solver)
    assert state.weights is not None
    expected = np.linalg.solve(0.1 * np.eye(12) + X.T @ X, X.T @ Y)
    assert _relative(_rls.solve_weights(state), expected) < 1e-10


def test_auto_cost_model_counts_the_weights_of_a_predicting_stream():
    fresh = _rls.initial_state(384, 100, reg=0.1, form="both")
    # Training only: the Gram product alone is the cheapest, whatever B.
    assert _rls.choose_form(fresh, 32, "auto") == "cholesky"
    # Predicting after every call: a small call is cheaper in the Woodbury form
    # (no d^3/3 factor and d^2 C solve per call), a large one is not.
    assert _rls.choose_form(fresh, 32, "auto", predicting=True) == "woodbury"
    assert _rls.choose_form(fresh, 2048, "auto", predicting=True) == "cholesky"
    # A conversion (d^3) is amortized over the calls seen so far.
    cholesky = _rls.initial_state(384, 100, reg=0.1, form="cholesky")
    assert _rls.choose_form(cholesky, 32, "auto", predicting=True, horizon=1) == "cholesky"
    assert _rls.choose_form(cholesky, 32, "auto", predicting=True, horizon=10) == "woodbury"


def test_idle_core_follows_the_load_average(monkeypatch):
    monkeypatch.setattr(_rls, "_idle_reading", (-np.inf, False))
    monkeypatch.setattr(_rls.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(_rls.os, "getloadavg", lambda: (1.2, 0.0, 0.0))
    assert _rls.machine_has_idle_core()
    # Read once a second: a new load within the second is not seen...
    monkeypatch.setattr(_rls.os, "getloadavg", lambda: (3.5, 0.0, 0.0))
    assert _rls.machine_has_idle_core()
    monkeypatch.setattr(_rls, "_idle_reading", (-np.inf, True))
    assert not _rls.machine_has_idle_core()


def test_reindex_moves_carried_weights():
    X, Y = _rows(11, 10, n_classes=2)
    state = _rls.initial_state(12, 2, 0.1, "woodbury").replaced(weights=np.zeros((12, 2)))
    state = _rls.woodbury_update(state, X, Y, 1.0)
    wider = _rls.reindex_classes(state, np.array([0, 2]), 3)
    assert np.array_equal(wider.weights[:, [0, 2]], state.weights)
    assert _relative(wider.weights, wider.inverse @ wider.cross) < 1e-12


@pytest.mark.parametrize("idle", [False, True])
def test_small_work_runs_on_one_blas_thread(idle, monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    monkeypatch.setattr(_rls, "machine_has_idle_core", lambda: idle)

    def blas_threads():
        return {info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"}

    with threadpool_limits(limits=2, user_api="blas"):
        with _rls.blas_threads(1e6):
            assert blas_threads() == {1}
        with _rls.blas_threads(1e6, symmetric=True):
            assert blas_threads() == {1}
        assert blas_threads() == {2}
        with _rls.blas_threads(10 * _rls.SMALL_PRODUCT_FLOPS):
            assert blas_threads() == {2}
        # Symmetric work needs more flops to be split, unless a core is idle.
        symmetric_small = _rls.IDLE_SMALL_SYMMETRIC_FLOPS if idle else _rls.SMALL_SYMMETRIC_FLOPS
        with _rls.blas_threads(symmetric_small / 2, symmetric=True):
            assert blas_threads() == {1}
        with _rls.blas_threads(symmetric_small, symmetric=True):
            assert blas_threads() == {2}


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_numpy_cholesky_is_the_lower_factor_read_from_the_lower_triangle(dtype):
    # [[4, 2], [2, 5]] = L L^T with L = [[2, 0], [1, 2]]; the stale upper entry must not be read.
    matrix = np.array([[4.0, -99.0], [2.0, 5.0]], dtype=dtype)
    factor = cholesky(matrix.copy(), np, overwrite=True)
    assert factor.dtype == dtype and factor.flags.c_contiguous
    np.testing.assert_array_equal(factor, np.array([[2.0, 0.0], [1.0, 2.0]], dtype=dtype))
    kept = matrix.copy()
    cholesky(kept, np)
    np.testing.assert_array_equal(kept, matrix)  # not overwritten unless asked


def test_numpy_cholesky_of_an_indefinite_matrix_raises():
    with pytest.raises(np.linalg.LinAlgError, match="2-th leading minor"):
        cholesky(np.array([[1.0, 0.0], [2.0, 1.0]]), np)
