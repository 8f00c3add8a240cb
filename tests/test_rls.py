"""The recursive least-squares state (Eq. 15-16): each form against the closed form and each other.

Then W, the predictive variance and the reg path, at the state's reg or another.
"""

import pickle

import numpy as np
import pytest

from sklearn_acil import _rls
from sklearn_acil._array_api import cholesky
from sklearn_acil._targets import l2_rows


def _rows(seed, n_rows, n_features=12, n_classes=5):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n_rows, n_features))
    Y = rng.random(size=(n_rows, n_classes))
    return X, Y


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


REG = 0.1


def _unit_rows(seed, n_rows, n_features=12):
    return l2_rows(np.random.default_rng(seed).normal(size=(n_rows, n_features)))


def _ridge_precision(rows, eta=1.0, reg=REG):
    return reg * np.eye(rows.shape[1]) + eta * rows.T @ rows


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


@pytest.mark.parametrize("writeable", [True, False])
def test_the_full_matrix_of_a_triangle_is_a_new_array_frozen_as_the_triangle(writeable):
    lower = np.tril(_ridge_precision(_unit_rows(5, 12)))
    lower.setflags(write=writeable)
    state = _rls.RLSState(None, None, np.zeros((5, 2)), precision_lower=lower)
    full = state.precision
    assert np.array_equal(full, np.tril(lower) + np.tril(lower, -1).T)
    assert full.flags.writeable == writeable and not np.shares_memory(full, lower)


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


def test_reindex_moves_carried_weights():
    X, Y = _rows(11, 10, n_classes=2)
    state = _rls.initial_state(12, 2, 0.1, "woodbury").replaced(weights=np.zeros((12, 2)))
    state = _rls.woodbury_update(state, X, Y, 1.0)
    wider = _rls.reindex_classes(state, np.array([0, 2]), 3)
    assert np.array_equal(wider.weights[:, [0, 2]], state.weights)
    assert _relative(wider.weights, wider.inverse @ wider.cross) < 1e-12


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


def test_predictive_variance_from_factor_and_inverse():
    from scipy import linalg

    precision = _ridge_precision(_unit_rows(9, 60), 1.1)
    queries = _unit_rows(10, 7)
    closed_form = np.array([z @ np.linalg.solve(precision, z) for z in queries])
    factor = linalg.cholesky(precision, lower=False)
    assert _relative(_rls.predictive_variance(queries, factor=factor), closed_form) < 1e-12
    inverse = np.linalg.inv(precision)
    assert _relative(_rls.predictive_variance(queries, inverse=inverse), closed_form) < 1e-12


@pytest.mark.parametrize("reg_to", [1e-4, 0.1, 3.0, 100.0])
def test_shifted_prior_equals_streaming_with_it(reg_to):
    rows = _unit_rows(11, 40)
    precision = _ridge_precision(rows, reg=REG)
    expected = _ridge_precision(rows, reg=reg_to)
    assert _relative(_rls.shift_precision(precision, REG, reg_to), expected) < 1e-13
    shifted = _rls.shift_inverse(np.linalg.inv(precision), REG, reg_to)
    assert _relative(shifted, np.linalg.inv(expected)) < 1e-10


@pytest.mark.parametrize("stored", ["precision", "inverse"])
def test_one_eigendecomposition_gives_every_reg(stored):
    rows = _unit_rows(12, 30)
    cross = rows.T @ np.random.default_rng(2).random((30, 4))
    cross[:, 3] = 0.0  # a class never learned
    precision = _ridge_precision(rows, 0.96)
    given = {"precision": precision} if stored == "precision" else {"inverse": np.linalg.inv(precision)}
    eigenvalues, vectors = _rls.gram_spectrum(REG, **given)
    rotated_cross = vectors.T @ cross
    for reg in np.logspace(-4, 2, 7):
        closed_form = np.linalg.solve(precision + (reg - REG) * np.eye(12), cross)
        weights = vectors @ _rls.weights_at_reg(eigenvalues, rotated_cross, reg)
        assert _relative(weights, closed_form) < 1e-9
        assert np.all(weights[:, 3] == 0.0)


@pytest.mark.parametrize("stored", ["precision", "lower triangle", "inverse", "both"])
@pytest.mark.parametrize("reg_to", [REG, 2.0])
def test_one_solve_of_w_at_the_state_reg_or_another(stored, reg_to):
    rows = _unit_rows(14, 30)
    cross = rows.T @ np.random.default_rng(3).random((30, 4))
    precision = _ridge_precision(rows)
    # A precision kept as its lower triangle: the upper one holds stale numbers, never read.
    stale = np.tril(precision) + np.triu(np.full_like(precision, -7.0), 1)
    state = {
        "precision": _rls.RLSState(precision, None, cross),
        "lower triangle": _rls.RLSState(None, None, cross, precision_lower=stale),
        "inverse": _rls.RLSState(None, np.linalg.inv(precision), cross),
        "both": _rls.RLSState(precision, np.linalg.inv(precision), cross),
    }[stored]
    factor, inverse = solver = _rls.weights_solver(state, REG, reg_to)
    assert (factor is None) != (inverse is None)
    closed_form = np.linalg.solve(precision + (reg_to - REG) * np.eye(12), cross)
    assert _relative(_rls.solve_weights(state, REG, reg_to, solver), closed_form) < 1e-10
    assert np.array_equal(_rls.solve_weights(state, REG, reg_to), _rls.solve_weights(state, REG, reg_to, solver))
    variance = _rls.predictive_variance(rows[:5], factor, inverse)
    shifted = precision + (reg_to - REG) * np.eye(12)
    assert _relative(variance, np.einsum("ij,ji->i", rows[:5], np.linalg.solve(shifted, rows[:5].T))) < 1e-10


def test_cross_product_is_float64_by_default_and_for_sparse_targets():
    from scipy import sparse

    rng = np.random.default_rng(6)
    rows, targets = rng.normal(size=(40, 7)), rng.random((40, 3))
    assert np.array_equal(_rls.cross_product(rows, targets), rows.T @ targets)
    one_hot = sparse.csr_array((np.ones(40), (np.arange(40), rng.integers(0, 3, size=40))), shape=(40, 3))
    # Sparse one-hot targets sum rows: float64 whatever the compute dtype asked.
    exact = rows.T @ one_hot.toarray()
    for compute_dtype in ("float64", "float32"):
        product = np.asarray(_rls.cross_product(rows, one_hot, compute_dtype))
        assert product.dtype == np.float64
        np.testing.assert_allclose(product, exact, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("stored", ["precision", "inverse"])
def test_the_weights_solver_shifts_nothing_by_default(stored):
    rows = _unit_rows(16, 20)
    cross = rows.T @ np.random.default_rng(5).random((20, 3))
    precision = _ridge_precision(rows)
    state = (_rls.RLSState(precision, None, cross) if stored == "precision"
             else _rls.RLSState(None, np.linalg.inv(precision), cross))
    solver = _rls.weights_solver(state)
    assert _relative(_rls.solve_weights(state, 0.0, 0.0, solver), np.linalg.solve(precision, cross)) < 1e-10


def test_a_carried_w_is_the_solve_at_the_state_reg_only():
    rows = _unit_rows(15, 30)
    cross = rows.T @ np.random.default_rng(4).random((30, 3))
    precision = _ridge_precision(rows)
    carried = np.full((12, 3), 5.0)
    state = _rls.RLSState(precision, None, cross, weights=carried)
    assert _rls.solve_weights(state) is carried
    assert _rls.solve_weights(state, REG, REG) is carried
    closed_form = np.linalg.solve(precision + (2.0 - REG) * np.eye(12), cross)
    assert _relative(_rls.solve_weights(state, REG, 2.0), closed_form) < 1e-10
