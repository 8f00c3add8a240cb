"""The reg-after-the-stream maths of ``_rls`` off numpy: each equals its numpy closed form.

``select_reg``, ``set_params(reg=...)`` and the variance score run these functions on
the state's own namespace (torch, array_api_strict), through branches the numpy tests
never enter.
"""

import numpy as np
import pytest
import sklearn
from scipy import linalg

from sklearn_acil import _rls
from sklearn_acil._array_api import namespace
from sklearn_acil._array_api import to_numpy as _to_numpy

REG = 0.1
array_api_strict = pytest.importorskip("array_api_strict")


def _torch_array():
    torch = pytest.importorskip("torch")
    return lambda a: torch.asarray(np.array(a), dtype=torch.float64, device="cpu")


NAMESPACES = {
    "array_api_strict": lambda: lambda a: array_api_strict.asarray(np.array(a)),
    "torch": _torch_array,
}


@pytest.fixture(params=sorted(NAMESPACES))
def convert(request):
    """``(to the namespace, back to numpy)``, with sklearn's array API dispatch on."""
    with sklearn.config_context(array_api_dispatch=True):
        yield NAMESPACES[request.param](), _to_numpy


def _problem(seed=0, n_rows=40, n_features=9, n_classes=4):
    """R = X^T X + REG I, K = R^{-1}, Q = X^T Y and a few query rows, in numpy."""
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n_rows, n_features))
    precision = rows.T @ rows + REG * np.eye(n_features)
    cross = rows.T @ rng.random((n_rows, n_classes))
    return precision, np.linalg.inv(precision), cross, rng.normal(size=(6, n_features))


@pytest.mark.parametrize("stored", ["precision", "inverse"])
def test_gram_spectrum_rebuilds_the_gram_part(convert, stored):
    to_xp, to_numpy = convert
    precision, inverse, _, _ = _problem()
    given = {"precision": precision} if stored == "precision" else {"inverse": inverse}
    values, vectors = _rls.gram_spectrum(REG, **{k: to_xp(v) for k, v in given.items()})
    assert namespace(values) is namespace(vectors) is namespace(to_xp(precision))
    values, vectors = to_numpy(values), to_numpy(vectors)
    gram = precision - REG * np.eye(9)
    np.testing.assert_allclose(vectors @ np.diag(values) @ vectors.T, gram, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.sort(values), np.linalg.eigvalsh(gram), rtol=1e-8, atol=1e-9)


def test_gram_spectrum_clips_the_rounding_below_zero(convert):
    to_xp, to_numpy = convert
    rows = np.random.default_rng(1).normal(size=(3, 9))  # rank 3: six eigenvalues are 0
    precision = rows.T @ rows + REG * np.eye(9)
    values, _ = _rls.gram_spectrum(REG, precision=to_xp(precision))
    values = to_numpy(values)
    assert values.min() >= 0.0
    assert np.sum(values > 1e-8) == 3


def test_weights_at_every_reg_from_one_spectrum(convert):
    to_xp, to_numpy = convert
    precision, _, cross, _ = _problem(2)
    values, vectors = _rls.gram_spectrum(REG, precision=to_xp(precision))
    rotated = vectors.T @ to_xp(cross)
    for reg in (1e-3, 1.0, 30.0):
        weights = to_numpy(vectors @ _rls.weights_at_reg(values, rotated, reg))
        closed_form = np.linalg.solve(precision + (reg - REG) * np.eye(9), cross)
        np.testing.assert_allclose(weights, closed_form, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("reg_to", [1e-3, 5.0])
def test_shifted_priors_equal_the_closed_form(convert, reg_to):
    to_xp, to_numpy = convert
    precision, inverse, _, _ = _problem(3)
    expected = precision + (reg_to - REG) * np.eye(9)
    given_precision, given_inverse = to_xp(precision), to_xp(inverse)
    shifted = _rls.shift_precision(given_precision, REG, reg_to)
    assert namespace(shifted) is namespace(given_precision)
    np.testing.assert_allclose(to_numpy(shifted), expected, rtol=1e-14)
    np.testing.assert_array_equal(to_numpy(given_precision), precision)  # a new array
    shifted_inverse = to_numpy(_rls.shift_inverse(given_inverse, REG, reg_to))
    np.testing.assert_allclose(shifted_inverse, np.linalg.inv(expected), rtol=1e-9, atol=1e-13)
    np.testing.assert_array_equal(shifted_inverse, shifted_inverse.T)


def test_predictive_variance_from_factor_and_inverse(convert):
    to_xp, to_numpy = convert
    precision, inverse, _, queries = _problem(4)
    closed_form = np.einsum("ij,ji->i", queries, np.linalg.solve(precision, queries.T))
    factor = linalg.cholesky(precision, lower=False)
    from_factor = _rls.predictive_variance(to_xp(queries), factor=to_xp(factor))
    from_inverse = _rls.predictive_variance(to_xp(queries), inverse=to_xp(inverse))
    assert namespace(from_factor) is namespace(from_inverse) is namespace(to_xp(queries))
    np.testing.assert_allclose(to_numpy(from_factor), closed_form, rtol=1e-10)
    np.testing.assert_allclose(to_numpy(from_inverse), closed_form, rtol=1e-10)


@pytest.mark.parametrize("stored", ["precision", "inverse"])
@pytest.mark.parametrize("reg_to", [REG, 2.0])
def test_one_solve_of_w_off_numpy(convert, stored, reg_to):
    to_xp, to_numpy = convert
    precision, inverse, cross, queries = _problem(5)
    state = _rls.RLSState(
        to_xp(precision) if stored == "precision" else None,
        to_xp(inverse) if stored == "inverse" else None,
        to_xp(cross),
    )
    solver = _rls.weights_solver(state, REG, reg_to)
    shifted = precision + (reg_to - REG) * np.eye(9)
    weights = _rls.solve_weights(state, REG, reg_to, solver)
    assert namespace(weights) is namespace(state.cross)
    weights = to_numpy(weights)
    np.testing.assert_allclose(weights, np.linalg.solve(shifted, cross), rtol=1e-9, atol=1e-12)
    variance = to_numpy(_rls.predictive_variance(to_xp(queries), *solver))
    closed_form = np.einsum("ij,ji->i", queries, np.linalg.solve(shifted, queries.T))
    np.testing.assert_allclose(variance, closed_form, rtol=1e-9)


@pytest.mark.parametrize("eta", [1.0, 2.0])
def test_gram_update_off_numpy_adds_eta_times_the_gram(convert, eta):
    to_xp, to_numpy = convert
    precision, _, cross, _ = _problem(6)
    rows = np.random.default_rng(7).normal(size=(5, 9))
    targets = np.random.default_rng(8).random((5, 4))
    state = _rls.RLSState(to_xp(precision), None, to_xp(cross))
    updated = _rls.gram_update(state, to_xp(rows), to_xp(targets), eta)
    assert namespace(updated.precision) is namespace(state.cross)
    np.testing.assert_allclose(to_numpy(updated.precision), precision + eta * rows.T @ rows, rtol=1e-12)
    np.testing.assert_allclose(to_numpy(updated.cross), cross + rows.T @ targets, rtol=1e-12)


def test_cross_product_off_numpy_in_float32_is_float64_in_the_namespace(convert):
    to_xp, to_numpy = convert
    rows = np.random.default_rng(9).normal(size=(6, 5))
    targets = np.random.default_rng(10).random((6, 3))
    product = _rls.cross_product(to_xp(rows), to_xp(targets), "float32")
    xp = namespace(product)
    assert xp is namespace(to_xp(rows)) and product.dtype == xp.float64
    float32 = rows.astype(np.float32).T @ targets.astype(np.float32)
    np.testing.assert_allclose(to_numpy(product), float32, rtol=1e-6)


def test_the_initial_state_is_float64_in_the_namespace(convert):
    to_xp, _ = convert
    xp = namespace(to_xp(np.zeros(1)))
    for form in ("cholesky", "woodbury", "both"):
        state = _rls.initial_state(4, 3, 0.5, form, xp)
        assert all(array.dtype == xp.float64 for array in state.arrays()), form
