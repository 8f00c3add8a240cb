"""Unlearning: downdates against never having learned the rows, and the fingerprints of calls."""

import numpy as np
import pytest

from sklearn_acil import _unlearning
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
    downdated = _unlearning.downdate_precision(both, removed.T @ removed, eta, REG)
    assert _relative(downdated, _precision(kept, eta)) < 1e-12


@pytest.mark.parametrize("n_removed", [1, 5, 30])
def test_downdate_inverse_is_equation_16_backwards(n_removed):
    kept, removed = _rows(2, 50), _rows(3, n_removed)
    eta = 1.2
    inverse = np.linalg.inv(_precision(kept, eta) + eta * removed.T @ removed)
    downdated = _unlearning.downdate_inverse(inverse, removed, eta, REG)
    assert _relative(downdated, np.linalg.inv(_precision(kept, eta))) < 1e-10
    assert np.array_equal(downdated, downdated.T)


def test_removing_rows_never_learned_is_refused():
    # Four rows span a 4-d subspace of 12-d: a row outside it was never learned.
    learned = _rows(4, 4)
    stranger = np.zeros((1, 12))
    stranger[0, -1] = 1.0
    learned[:, -1] = 0.0
    precision = _precision(learned)
    with pytest.raises(_unlearning.DowndateError, match="never learned"):
        _unlearning.downdate_precision(precision, stranger.T @ stranger, 1.0, REG)
    with pytest.raises(_unlearning.DowndateError, match="never learned"):
        _unlearning.downdate_inverse(np.linalg.inv(precision), stranger, 1.0, REG)


def test_removing_rows_twice_is_refused_when_detectable():
    # Fewer rows than features: the second removal takes weight from directions that
    # no remaining row spans (in general a repeated removal cannot be detected).
    rows = _rows(5, 8)
    removed = rows[:3]
    precision = _precision(rows)
    once = _unlearning.downdate_precision(precision, removed.T @ removed, 1.0, REG)
    with pytest.raises(_unlearning.DowndateError):
        _unlearning.downdate_precision(once, removed.T @ removed, 1.0, REG)
    once = _unlearning.downdate_inverse(np.linalg.inv(precision), removed, 1.0, REG)
    with pytest.raises(_unlearning.DowndateError):
        _unlearning.downdate_inverse(once, removed, 1.0, REG)


def test_removing_every_row_leaves_the_prior():
    rows = _rows(6, 25)
    precision = _precision(rows, 0.9)
    emptied = _unlearning.downdate_precision(precision, rows.T @ rows, 0.9, REG)
    assert np.abs(emptied - REG * np.eye(12)).max() < 1e-12
    emptied = _unlearning.downdate_inverse(np.linalg.inv(precision), rows, 0.9, REG)
    assert np.abs(emptied - np.eye(12) / REG).max() < 1e-9


def test_class_counts_clear_to_zero_and_refuse_negative():
    counts = np.array([0.1 + 0.2, 5.0, 2.0])
    remaining = _unlearning.downdate_class_counts(counts, np.array([0.3, 1.0, 0.0]))
    assert remaining.tolist() == [0.0, 4.0, 2.0]
    with pytest.raises(_unlearning.DowndateError, match="never learned"):
        _unlearning.downdate_class_counts(counts, np.array([0.0, 6.0, 0.0]))


def _fingerprint(rows, labels, weights):
    classes, indices = np.unique(labels, return_inverse=True)
    class_weights = np.bincount(indices, weights, minlength=len(classes))
    return _unlearning.call_fingerprint(weights @ rows, class_weights, _unlearning.label_codes(classes))


def test_fingerprint_ignores_row_order_and_tells_calls_apart():
    rows, weights = _rows(7, 20), np.random.default_rng(0).random(20)
    labels = np.repeat(["a", "b"], 10)
    fingerprint = _fingerprint(rows, labels, weights)
    order = np.random.default_rng(1).permutation(20)
    shuffled = _fingerprint(rows[order], labels[order], weights[order])
    relabelled = _fingerprint(rows, labels[::-1], weights)
    subset = _fingerprint(rows[:19], labels[:19], weights[:19])
    records = [relabelled, fingerprint, subset]
    assert _unlearning.matching_call(records, shuffled) == 1
    assert _unlearning.matching_call(records + [fingerprint], shuffled) == 3
    assert _unlearning.matching_call(records, _fingerprint(_rows(8, 20), labels, weights)) is None


def test_label_codes_are_stable_numbers():
    codes = _unlearning.label_codes([3, "3", np.int64(3), "place-7"])
    assert codes[0] == codes[1] == codes[2] != codes[3]
    assert np.all((codes >= 0) & (codes < 1))
