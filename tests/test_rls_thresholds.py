"""Both sides of every size threshold of the RLS core give the same numbers.

The test streams are small, so on their own they only reach one side of each
threshold: one BLAS thread and the single-threaded Gram path (``SMALL_*_FLOPS``),
the explicit inverse of the capacitance factor (``EXPLICIT_FACTOR_INVERSE_ROWS``)
and dense one-hot targets (``DENSE_ONEHOT_FLOPS``). Setting the thresholds to 0
sends the same small stream through the other side (several BLAS threads allowed,
numpy's full Gram product, triangular solves, sparse one-hot targets), and setting
them to infinity keeps it on the small side; both must meet the closed form.

The second half pins properties of the core that the equivalence tests alone do
not: the dtype of Q, W off numpy, the error of an indefinite R, old pickles, the
repr, and the cost model of ``solver="auto"`` at its switching point.
"""

import math
import pickle

import numpy as np
import pytest
from _oracle import Params, component_statistics, single_component_logits
from scipy import linalg, sparse

from sklearn_acil import AnalyticClassifier, _blas_threads, _call_statistics, _rls

N_CLASSES = 6
SIDES = {
    # Every threshold at 0: the branches for large work.
    "large": dict(flops=0.0, explicit_rows=0, dense_onehot=0.0),
    # Every threshold at infinity: the branches for small work.
    "small": dict(flops=math.inf, explicit_rows=10**9, dense_onehot=math.inf),
}


@pytest.fixture(params=sorted(SIDES))
def side(request, monkeypatch):
    """Every size threshold of the core set so that the work falls on one side."""
    values = SIDES[request.param]
    for name in ("SMALL_PRODUCT_FLOPS", "SMALL_SYMMETRIC_FLOPS", "IDLE_SMALL_SYMMETRIC_FLOPS"):
        monkeypatch.setattr(_blas_threads, name, values["flops"])
    monkeypatch.setattr(_rls, "EXPLICIT_FACTOR_INVERSE_ROWS", values["explicit_rows"])
    monkeypatch.setattr(_call_statistics, "DENSE_ONEHOT_FLOPS", values["dense_onehot"])
    return request.param


def _rows(seed, n_rows, n_features=9, n_classes=4):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n_rows, n_features)), rng.random(size=(n_rows, n_classes))


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _state(form, n_features=9, n_classes=4, reg=0.3, seed=7):
    """A state after one call of 20 rows (R != reg I, Q != 0), stored in ``form``."""
    X, Y = _rows(seed, 20, n_features, n_classes)
    precision = reg * np.eye(n_features) + 1.3 * X.T @ X
    cross = X.T @ Y
    if form == "cholesky":
        return _rls.RLSState(precision=precision, inverse=None, cross=cross), precision
    return _rls.RLSState(precision=None, inverse=np.linalg.inv(precision), cross=cross), precision


# --- both sides of each threshold -------------------------------------------------


@pytest.mark.parametrize("explicit_rows", [0, _rls.EXPLICIT_FACTOR_INVERSE_ROWS])
@pytest.mark.parametrize("compute_dtype", ["float64", "float32"])
def test_lower_solver_is_the_inverse_of_the_lower_factor_on_both_sides(explicit_rows, compute_dtype, monkeypatch):
    monkeypatch.setattr(_rls, "EXPLICIT_FACTOR_INVERSE_ROWS", explicit_rows)
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    factor = np.linalg.cholesky(np.eye(6) + a @ a.T)
    rhs = rng.normal(size=(6, 4))
    result = _rls._lower_solver(factor, np, compute_dtype)(rhs.astype(compute_dtype))
    expected = linalg.solve_triangular(factor, rhs, lower=True)
    assert result.dtype == np.dtype(compute_dtype)
    tolerance = 1e-12 if compute_dtype == "float64" else 1e-5
    np.testing.assert_allclose(result, expected, rtol=tolerance, atol=tolerance)


def test_lower_solver_applies_the_factor_in_float64_by_default():
    factor = np.linalg.cholesky(np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.25], [0.5, 0.25, 2.0]]))
    rhs = np.random.default_rng(12).normal(size=(3, 2))
    expected = linalg.solve_triangular(factor, rhs, lower=True)
    np.testing.assert_allclose(_rls._lower_solver(factor)(rhs), expected, rtol=1e-13, atol=1e-15)


def test_lower_solver_never_inverts_a_singular_factor():
    # A Cholesky factor is never singular; if one were, the explicit inverse would be
    # garbage, so the solver falls back to the triangular solve, which says so.
    for singular in (np.array([[0.0, 0.0], [2.0, 1.0]]), np.array([[1.0, 0.0], [2.0, 0.0]])):
        solve = _rls._lower_solver(singular)
        with pytest.raises(np.linalg.LinAlgError, match="singular"):
            solve(np.ones((2, 1)))


@pytest.mark.parametrize("form", ["cholesky", "woodbury"])
# eta = 2: a round number, so that a shortcut for eta = 1 taken for 2 would show.
@pytest.mark.parametrize("eta", [1.0, 0.85, 2.0])
@pytest.mark.parametrize("compute_dtype", ["float64", "float32"])
def test_gram_update_adds_eta_times_the_gram_on_both_sides(side, form, eta, compute_dtype):
    state, precision = _state(form)
    X, Y = _rows(1, 13)
    updated = _rls.gram_update(state, X, Y, eta, compute_dtype)
    expected = precision + eta * X.T @ X
    tolerance = 1e-12 if compute_dtype == "float64" else 1e-6
    # The lower triangle is what the state keeps up to date (the upper may be stale).
    assert _relative(np.tril(updated.precision_lower), np.tril(expected)) < tolerance
    assert _relative(updated.precision, expected) < tolerance
    assert _relative(updated.cross, state.cross + X.T @ Y) < tolerance
    assert not updated.has_inverse and updated.weights is None


@pytest.mark.parametrize("n_rows", [1, 5, 40])
@pytest.mark.parametrize("predicting", [False, True])
def test_woodbury_update_is_the_closed_form_on_both_sides(side, n_rows, predicting):
    state, precision = _state("woodbury")
    if predicting:
        state = state.replaced(weights=np.linalg.solve(precision, state.cross))
    X, Y = _rows(2, n_rows)
    # eta = 2: a round number, so that a shortcut for eta = 1 taken for 2 would show.
    eta = 0.7 if n_rows > 1 else 2.0
    updated = _rls.woodbury_update(state, X, Y, eta)
    new_precision = precision + eta * X.T @ X
    new_cross = state.cross + X.T @ Y
    assert _relative(updated.inverse, np.linalg.inv(new_precision)) < 1e-10
    assert _relative(updated.cross, new_cross) < 1e-12
    if predicting:
        assert _relative(updated.weights, np.linalg.solve(new_precision, new_cross)) < 1e-10
    else:
        assert updated.weights is None


@pytest.mark.parametrize("as_sparse", [False, True])
def test_weighted_rows_multiply_rows_and_targets_by_the_root_weights(as_sparse):
    X, Y = _rows(3, 8)
    Y = (Y > 0.5).astype(float)
    weights = np.linspace(0.25, 4.0, 8)
    root = np.sqrt(weights)[:, None]
    rows, targets = _rls.weighted_rows(X, sparse.csr_array(Y) if as_sparse else Y, weights)
    assert sparse.issparse(targets) == as_sparse
    np.testing.assert_allclose(rows, root * X, rtol=1e-15)
    np.testing.assert_allclose(targets.toarray() if as_sparse else targets, root * Y, rtol=1e-15)


def _weights(n_rows, seed):
    rng = np.random.default_rng(seed)
    return np.where(rng.random(n_rows) < 0.1, 0.0, rng.uniform(0.2, 2.5, size=n_rows))


def _stream(seed, n_rows=150, n_features=8):
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(N_CLASSES, n_features))
    y = rng.integers(0, N_CLASSES, size=n_rows)
    return centers[y] + 0.7 * rng.normal(size=(n_rows, n_features)), y


@pytest.mark.parametrize("solver", ["cholesky", "woodbury", "auto"])
@pytest.mark.parametrize("predicting", [False, True])
@pytest.mark.parametrize("params", [dict(targets="onehot", hinf_gamma=3.0), dict(targets="teacher", unscented=True)])
def test_weighted_stream_meets_the_closed_form_on_both_sides(side, solver, predicting, params):
    # Calls of 1 to 60 rows (auto switches form), non-unit weights, eta != 1; a
    # predict-ready stream predicts after every call and carries W along.
    X, y = _stream(4)
    weights = _weights(len(y), seed=5)
    calls = np.split(np.arange(len(y)), [1, 4, 30, 90])
    est = AnalyticClassifier(solver=solver, **params)
    for rows in calls:
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES), sample_weight=weights[rows])
        if predicting:
            est.decision_function(X[:3])
    precision, cross, learned = component_statistics(
        X, X, y, calls, Params.of(est), np.arange(N_CLASSES), est.partition_centers_, weights
    )
    expected = single_component_logits(X, precision[0], cross[0], learned, est.kappa)
    assert _relative(est.decision_function(X), expected) < 1e-9


# --- properties the equivalence tests do not pin ------------------------------------


def test_predict_ready_woodbury_call_with_sparse_targets_keeps_q_in_float64():
    # float32 products, sparse one-hot targets, W carried: Y is made dense for the
    # residual, and X^T Y must still be the float64 product a sparse Y would give.
    state, precision = _state("woodbury")
    state = state.replaced(weights=np.linalg.solve(precision, state.cross))
    X, _ = _rows(6, 12)
    labels = np.arange(12) % 4
    Y = sparse.csr_array((np.ones(12), labels, np.arange(13)), shape=(12, 4))
    updated = _rls.woodbury_update(state, X, Y, 1.0, compute_dtype="float32")
    expected = state.cross + X.T @ Y.toarray()
    assert updated.cross.dtype == np.float64
    assert _relative(updated.cross, expected) < 1e-14
    assert _relative(updated.weights, np.linalg.solve(precision + X.T @ X, expected)) < 1e-5


@pytest.mark.parametrize("solver", ["cholesky", "woodbury"])
def test_a_predict_ready_state_off_numpy_keeps_its_weights(solver):
    torch = pytest.importorskip("torch")
    import sklearn

    state, precision = _state("woodbury" if solver == "woodbury" else "cholesky")
    X, Y = _rows(8, 5)
    weights = np.linalg.solve(precision, state.cross)
    with sklearn.config_context(array_api_dispatch=True):
        on_torch = _rls.RLSState(
            precision=None if state.precision is None else torch.asarray(state.precision),
            inverse=None if state.inverse is None else torch.asarray(state.inverse),
            cross=torch.asarray(state.cross),
            weights=torch.asarray(weights),
        )
        updated = _rls.update_state(on_torch, torch.asarray(X), torch.asarray(Y), 1.0, solver)
    new_precision = precision + X.T @ X
    assert updated.weights is not None
    expected = np.linalg.solve(new_precision, state.cross + X.T @ Y)
    assert _relative(updated.weights.numpy(), expected) < 1e-10


@pytest.mark.parametrize("matrix", [[[-1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, -1.0]]])
def test_an_indefinite_precision_raises_instead_of_solving(matrix):
    # The first (or the second) leading minor is not positive: no W from a non-SPD R.
    state = _rls.RLSState(precision=np.array(matrix), inverse=None, cross=np.ones((2, 1)))
    with pytest.raises(np.linalg.LinAlgError, match="leading minor"):
        _rls.solve_weights(state)


def test_a_cholesky_state_pickled_before_the_triangle_layout_loads_with_its_r():
    full = 0.1 * np.eye(3) + np.ones((3, 3))
    cross = np.arange(6.0).reshape(3, 2)
    old = _rls.RLSState.__new__(_rls.RLSState)
    old.__setstate__({"precision": full, "inverse": None, "cross": cross, "weights": None})
    assert old.has_precision and old.precision is full and old.precision_lower is full
    assert not old.has_inverse and old.inverse is None
    np.testing.assert_allclose(_rls.solve_weights(old), np.linalg.solve(full, cross), rtol=1e-12)


@pytest.mark.parametrize("form", ["cholesky", "woodbury"])
def test_a_state_of_full_matrices_pickles_them_as_full(form):
    state, _ = _state(form)
    copy = pickle.loads(pickle.dumps(state))
    name = "precision" if form == "cholesky" else "inverse"
    # Full on the way in, full on the way out: no mirroring of a stale triangle.
    assert name in vars(copy) and getattr(copy, name) is getattr(copy, f"{name}_lower")
    np.testing.assert_array_equal(getattr(copy, name), getattr(state, name))
    assert copy.has_precision == (form == "cholesky") and copy.has_inverse == (form == "woodbury")


def test_a_triangle_cholesky_state_pickles_its_triangle_and_mirrors_it_after_loading():
    state, precision = _state("cholesky")
    X, Y = _rows(9, 6)
    updated = _rls.gram_update(state, X, Y, 1.0)
    copy = pickle.loads(pickle.dumps(updated))
    assert "precision" not in vars(copy) and copy.has_precision and not copy.has_inverse
    assert _relative(copy.precision, precision + X.T @ X) < 1e-12


def test_repr_names_the_sizes_and_the_stored_arrays():
    state = _rls.initial_state(3, 2, reg=0.1, form="both").replaced(weights=np.zeros((3, 2)))
    assert repr(state) == "RLSState(n_features=3, n_classes=2, stored=['precision_lower', 'inverse_lower', 'weights'])"
    assert repr(_rls.initial_state(4, 5, reg=0.1, form="woodbury")) == (
        "RLSState(n_features=4, n_classes=5, stored=['inverse_lower'])"
    )


def test_update_costs_are_the_documented_flop_counts():
    # d = 5, B = 3, C = 2 by hand: Gram B d^2 = 75; Woodbury 3 B d^2 + 3 B^2 d + B^3 / 3
    # = 225 + 135 + 9 = 369; W after the call: d^3 / 3 + 2 d^2 C = 125 / 3 + 100 for the
    # Cholesky form, 4 d B C + B^2 C = 120 + 18 for the Woodbury form.
    state = _rls.initial_state(5, 2, reg=0.1, form="both")
    assert _rls.update_costs(state, 3) == {"cholesky": 75.0, "woodbury": 369.0}
    predicting = _rls.update_costs(state, 3, predicting=True)
    assert predicting == {"cholesky": pytest.approx(75 + 125 / 3 + 100, rel=1e-15), "woodbury": 507.0}
    assert _rls.conversion_cost(state, "woodbury") == _rls.conversion_cost(state, "cholesky") == 0.0
    cholesky_only = _rls.initial_state(5, 2, reg=0.1, form="cholesky")
    assert _rls.conversion_cost(cholesky_only, "woodbury") == 125.0
    assert _rls.conversion_cost(cholesky_only, "cholesky") == 0.0


def test_auto_switches_form_at_the_cost_models_switching_point():
    # d = 30, C = 3, predicting, both forms stored: Cholesky 900 B + 14400, Woodbury
    # B^3 / 3 + 93 B^2 + 3060 B: 17666.7 < 18900 at B = 5, 21780 > 19800 at B = 6.
    both = _rls.initial_state(30, 3, reg=0.1, form="both")
    assert _rls.choose_form(both, 5, "auto", predicting=True) == "woodbury"
    assert _rls.choose_form(both, 6, "auto", predicting=True) == "cholesky"
    # Without predictions the Gram product (B d^2) always beats Woodbury (3 B d^2 + ...).
    assert _rls.choose_form(both, 1, "auto") == "cholesky"
    # d = 12, C = 5, B = 1, predicting, only R stored: Cholesky 2160, Woodbury 713.3 plus
    # the conversion d^3 = 1728 over the horizon: 2441.3 at 1 call (and 0), 1577.3 at 2.
    cholesky_only = _rls.initial_state(12, 5, reg=0.1, form="cholesky")
    for horizon, form in [(0, "cholesky"), (1, "cholesky"), (2, "woodbury")]:
        assert _rls.choose_form(cholesky_only, 1, "auto", predicting=True, horizon=horizon) == form
    # The default horizon is one call, in choose_form and in update_state.
    assert _rls.choose_form(cholesky_only, 1, "auto", predicting=True) == "cholesky"
    ready = cholesky_only.replaced(weights=np.zeros((12, 5)))
    updated = _rls.update_state(ready, np.ones((1, 12)), np.ones((1, 5)), 1.0, "auto")
    assert updated.has_precision and not updated.has_inverse
    # d = 30, B = 1, only K stored: Woodbury 2790.3 against Cholesky 900 + 27000 / horizon.
    woodbury_only = _rls.initial_state(30, 3, reg=0.1, form="woodbury")
    assert _rls.choose_form(woodbury_only, 1, "auto", horizon=14) == "woodbury"
    assert _rls.choose_form(woodbury_only, 1, "auto", horizon=15) == "cholesky"
    # A fixed solver is used as it is.
    assert _rls.choose_form(woodbury_only, 10**6, "woodbury") == "woodbury"
    assert _rls.choose_form(both, 1, "cholesky", predicting=True) == "cholesky"


def test_the_core_keeps_its_arrays_on_their_device():
    # torch's "meta" device (shapes only, no numbers) is a second device on a CPU-only
    # machine: an array created without the input's device would land on the CPU.
    torch = pytest.importorskip("torch")
    import sklearn

    meta = dict(dtype=torch.float64, device="meta")
    with sklearn.config_context(array_api_dispatch=True):
        both = _rls.initial_state(3, 2, 0.1, "both", torch, "meta")
        cholesky = _rls.initial_state(3, 2, 0.1, "cholesky", torch, "meta")
        woodbury = _rls.initial_state(3, 2, 0.1, "woodbury", torch, "meta")
        X, Y = torch.ones((4, 3), **meta), torch.ones((4, 2), **meta)
        produced = [both.precision, both.inverse, both.cross, _rls.inverse_of(cholesky), _rls.precision_of(woodbury)]
        for state in (cholesky, woodbury):
            for solver in ("cholesky", "woodbury"):
                updated = _rls.update_state(state.replaced(weights=torch.zeros((3, 2), **meta)), X, Y, 0.9, solver)
                produced += [updated.weights, updated.cross, updated.precision if updated.has_precision else updated.inverse]
                produced.append(_rls.solve_weights(_rls.update_state(state, X, Y, 0.9, solver)))
        produced.append(_rls.merge_states(cholesky, woodbury, 0.1, "woodbury").inverse)
        produced.append(_rls.add_statistics(cholesky, torch.ones((3, 3), **meta), torch.ones((3, 2), **meta), 0.5).precision)
    assert all(array.device.type == "meta" for array in produced)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_rows_times_symmetric_reads_the_lower_triangle_in_the_rows_dtype(dtype):
    rng = np.random.default_rng(10)
    a = rng.normal(size=(5, 5))
    symmetric = (a + a.T).astype(dtype)
    stale = np.tril(symmetric) + np.triu(np.full((5, 5), 99.0, dtype=dtype), 1)
    rows = rng.normal(size=(3, 5)).astype(dtype)
    product = _rls._rows_times_symmetric(rows, stale)
    assert product.dtype == dtype
    np.testing.assert_allclose(product, rows @ symmetric, rtol=1e-12 if dtype == np.float64 else 1e-5)


@pytest.mark.parametrize("update", [_rls.woodbury_update, _rls.gram_update])
@pytest.mark.parametrize("cross_dtype", [None, "float64"])
def test_a_calls_cross_product_runs_in_its_cross_dtype(update, cross_dtype):
    # X^T Y runs in cross_dtype, which defaults to the compute dtype (float32 here).
    state, _ = _state("woodbury")
    X, Y = _rows(11, 7)
    updated = update(state, X, Y, 1.0, compute_dtype="float32", cross_dtype=cross_dtype)
    exact = X.T @ Y
    single = (X.astype(np.float32).T @ Y.astype(np.float32)).astype(np.float64)
    expected = exact if cross_dtype == "float64" else single
    np.testing.assert_allclose(updated.cross - state.cross, expected, rtol=1e-12, atol=1e-13)
    assert np.abs(single - exact).max() > 1e-9  # the two dtypes are told apart here


def test_replaced_keeps_what_it_is_not_given():
    state, precision = _state("cholesky")
    weights = np.linalg.solve(precision, state.cross)
    ready = state.replaced(weights=weights)
    moved = ready.replaced(cross=2 * state.cross)
    assert moved.weights is weights and moved.precision is ready.precision
    assert ready.replaced(weights=None).weights is weights
