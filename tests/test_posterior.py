"""The state as a posterior: downdates, predictive variance and the reg path against closed forms."""

import numpy as np
import pytest

from sklearn_acil import _posterior
from sklearn_acil._targets import l2_rows

REG = 0.1


def _rows(seed, n_rows, n_features=12):
    return l2_rows(np.random.default_rng(seed).normal(size=(n_rows, n_features)))


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _precision(rows, eta=1.0, reg=REG):
    return reg * np.eye(rows.shape[1]) + eta * rows.T @ rows


def test_downdate_precision_equals_never_learned():
    kept, removed = _rows(0, 40), _rows(1, 9)
    eta = 0.96
    both = _precision(kept, eta) + eta * removed.T @ removed
    downdated = _posterior.downdate_precision(both, removed.T @ removed, eta, REG)
    assert _relative(downdated, _precision(kept, eta)) < 1e-12


@pytest.mark.parametrize("n_removed", [1, 5, 30])
def test_downdate_inverse_is_equation_16_backwards(n_removed):
    kept, removed = _rows(2, 50), _rows(3, n_removed)
    eta = 1.2
    inverse = np.linalg.inv(_precision(kept, eta) + eta * removed.T @ removed)
    downdated = _posterior.downdate_inverse(inverse, removed, eta, REG)
    assert _relative(downdated, np.linalg.inv(_precision(kept, eta))) < 1e-10
    assert np.array_equal(downdated, downdated.T)


def test_removing_rows_never_learned_is_refused():
    # Four rows span a 4-d subspace of 12-d: a row outside it was never learned.
    learned = _rows(4, 4)
    stranger = np.zeros((1, 12))
    stranger[0, -1] = 1.0
    learned[:, -1] = 0.0
    precision = _precision(learned)
    with pytest.raises(_posterior.DowndateError, match="never learned"):
        _posterior.downdate_precision(precision, stranger.T @ stranger, 1.0, REG)
    with pytest.raises(_posterior.DowndateError, match="never learned"):
        _posterior.downdate_inverse(np.linalg.inv(precision), stranger, 1.0, REG)


def test_removing_rows_twice_is_refused_when_detectable():
    # Fewer rows than features: the second removal takes weight from directions that
    # no remaining row spans (in general a repeated removal cannot be detected).
    rows = _rows(5, 8)
    removed = rows[:3]
    precision = _precision(rows)
    once = _posterior.downdate_precision(precision, removed.T @ removed, 1.0, REG)
    with pytest.raises(_posterior.DowndateError):
        _posterior.downdate_precision(once, removed.T @ removed, 1.0, REG)
    once = _posterior.downdate_inverse(np.linalg.inv(precision), removed, 1.0, REG)
    with pytest.raises(_posterior.DowndateError):
        _posterior.downdate_inverse(once, removed, 1.0, REG)


def test_removing_every_row_leaves_the_prior():
    rows = _rows(6, 25)
    precision = _precision(rows, 0.9)
    emptied = _posterior.downdate_precision(precision, rows.T @ rows, 0.9, REG)
    assert np.abs(emptied - REG * np.eye(12)).max() < 1e-12
    emptied = _posterior.downdate_inverse(np.linalg.inv(precision), rows, 0.9, REG)
    assert np.abs(emptied - np.eye(12) / REG).max() < 1e-9


def test_class_counts_clear_to_zero_and_refuse_negative():
    counts = np.array([0.1 + 0.2, 5.0, 2.0])
    remaining = _posterior.downdate_class_counts(counts, np.array([0.3, 1.0, 0.0]))
    assert remaining.tolist() == [0.0, 4.0, 2.0]
    with pytest.raises(_posterior.DowndateError, match="never learned"):
        _posterior.downdate_class_counts(counts, np.array([0.0, 6.0, 0.0]))


def _fingerprint(rows, labels, weights):
    classes, indices = np.unique(labels, return_inverse=True)
    class_weights = np.bincount(indices, weights, minlength=len(classes))
    return _posterior.call_fingerprint(weights @ rows, class_weights, _posterior.label_codes(classes))


def test_fingerprint_ignores_row_order_and_tells_calls_apart():
    rows, weights = _rows(7, 20), np.random.default_rng(0).random(20)
    labels = np.repeat(["a", "b"], 10)
    fingerprint = _fingerprint(rows, labels, weights)
    order = np.random.default_rng(1).permutation(20)
    shuffled = _fingerprint(rows[order], labels[order], weights[order])
    relabelled = _fingerprint(rows, labels[::-1], weights)
    subset = _fingerprint(rows[:19], labels[:19], weights[:19])
    records = [relabelled, fingerprint, subset]
    assert _posterior.matching_call(records, shuffled) == 1
    assert _posterior.matching_call(records + [fingerprint], shuffled) == 3
    assert _posterior.matching_call(records, _fingerprint(_rows(8, 20), labels, weights)) is None


def test_label_codes_are_stable_numbers():
    codes = _posterior.label_codes([3, "3", np.int64(3), "place-7"])
    assert codes[0] == codes[1] == codes[2] != codes[3]
    assert np.all((codes >= 0) & (codes < 1))


def test_predictive_variance_from_factor_and_inverse():
    from scipy import linalg

    precision = _precision(_rows(9, 60), 1.1)
    queries = _rows(10, 7)
    closed_form = np.array([z @ np.linalg.solve(precision, z) for z in queries])
    factor = linalg.cholesky(precision, lower=False)
    assert _relative(_posterior.predictive_variance(queries, factor=factor), closed_form) < 1e-12
    inverse = np.linalg.inv(precision)
    assert _relative(_posterior.predictive_variance(queries, inverse=inverse), closed_form) < 1e-12


@pytest.mark.parametrize("reg_to", [1e-4, 0.1, 3.0, 100.0])
def test_shifted_prior_equals_streaming_with_it(reg_to):
    rows = _rows(11, 40)
    precision = _precision(rows, reg=REG)
    expected = _precision(rows, reg=reg_to)
    assert _relative(_posterior.shift_precision(precision, REG, reg_to), expected) < 1e-13
    shifted = _posterior.shift_inverse(np.linalg.inv(precision), REG, reg_to)
    assert _relative(shifted, np.linalg.inv(expected)) < 1e-10


@pytest.mark.parametrize("stored", ["precision", "inverse"])
def test_one_eigendecomposition_gives_every_reg(stored):
    rows = _rows(12, 30)
    cross = rows.T @ np.random.default_rng(2).random((30, 4))
    cross[:, 3] = 0.0  # a class never learned
    precision = _precision(rows, 0.96)
    given = {"precision": precision} if stored == "precision" else {"inverse": np.linalg.inv(precision)}
    eigenvalues, vectors = _posterior.gram_spectrum(REG, **given)
    rotated_cross = vectors.T @ cross
    for reg in np.logspace(-4, 2, 7):
        closed_form = np.linalg.solve(precision + (reg - REG) * np.eye(12), cross)
        weights = vectors @ _posterior.weights_at_reg(eigenvalues, rotated_cross, reg)
        assert _relative(weights, closed_form) < 1e-9
        assert np.all(weights[:, 3] == 0.0)


@pytest.mark.parametrize("stored", ["precision", "inverse", "both"])
@pytest.mark.parametrize("reg_to", [REG, 2.0])
def test_solving_at_another_reg(stored, reg_to):
    rows = _rows(14, 30)
    cross = rows.T @ np.random.default_rng(3).random((30, 4))
    precision = _precision(rows)
    given = {
        "precision": (precision, None),
        "inverse": (None, np.linalg.inv(precision)),
        "both": (precision, np.linalg.inv(precision)),
    }[stored]
    factor, inverse = _posterior.solver_at_reg(*given, REG, reg_to)
    assert (factor is None) != (inverse is None)
    closed_form = np.linalg.solve(precision + (reg_to - REG) * np.eye(12), cross)
    assert _relative(_posterior.solve_at_reg(factor, inverse, cross), closed_form) < 1e-10
