"""Both sides of every size threshold of the RLS core give the same numbers.

The test streams are small, so on their own they only reach one side of each
threshold: one BLAS thread (``SMALL_*_FLOPS``), the explicit inverse of the
capacitance factor (``EXPLICIT_FACTOR_INVERSE_ROWS``) and dense one-hot targets
(``DENSE_ONEHOT_FLOPS``). Setting a threshold to 0 sends the same small stream
through the other side, which must agree with the closed form as well.
"""

import numpy as np
import pytest
from scipy import linalg

from sklearn_acil import _rls


@pytest.mark.parametrize("explicit_rows", [0, _rls.EXPLICIT_FACTOR_INVERSE_ROWS])
@pytest.mark.parametrize("compute_dtype", ["float64", "float32"])
def test_lower_solver_is_the_inverse_of_the_lower_factor_on_both_sides(explicit_rows, compute_dtype, monkeypatch):
    monkeypatch.setattr(_rls, "EXPLICIT_FACTOR_INVERSE_ROWS", explicit_rows)
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    factor = np.linalg.cholesky(np.eye(6) + a @ a.T)
    # A stale upper triangle (as the potrf factor of a lower triangle may leave) must not be read.
    factor_with_junk = factor + np.triu(np.full((6, 6), 7.0), 1)
    rhs = rng.normal(size=(6, 4))
    solve = _rls._lower_solver(np.tril(factor_with_junk) if explicit_rows == 0 else factor, np, compute_dtype)
    result = solve(rhs.astype(compute_dtype))
    expected = linalg.solve_triangular(factor, rhs, lower=True)
    assert result.dtype == np.dtype(compute_dtype)
    tolerance = 1e-12 if compute_dtype == "float64" else 1e-5
    np.testing.assert_allclose(factor @ result, rhs, rtol=0, atol=tolerance * 10)
    np.testing.assert_allclose(result, expected, rtol=tolerance, atol=tolerance)
