"""Regression targets of the analytic classifier and the cosine logits (Eq. 9-11, 17).

Pure functions on arrays. ``positions`` are the columns, in the classifier's sorted
label set, of the classes a call's teacher was fitted on.
"""

import numpy as np
from scipy import sparse
from scipy.special import softmax
from sklearn.preprocessing import normalize

from ._array_api import device, namespace
from ._array_api import place_columns as _place_columns


# Sums of squares in [_SAFE_SQUARES, inf) were computed without overflow and without
# losing precision to underflow (the smallest normal double is about 2.2e-308).
_SAFE_SQUARES = 1e-290


def l2_rows(X):
    """Rows scaled to unit Euclidean norm (zero rows stay zero), whatever their scale.

    What ``sklearn.preprocessing.normalize`` computes, without its input validation
    (this runs on every call's rows, which the estimator has already validated) and
    without its overflow: squaring values beyond about 1e154 overflows and values
    below about 1e-154 underflow, so such a row would come out as zeros or nans.
    The rows whose sum of squares is not safely finite and normal (zero rows
    among them) are divided by their largest absolute value first, as LAPACK's
    ``nrm2`` guards the same sum; the others, almost always all of them, take the
    plain sum of squares, which keeps the hot path at one pass over the rows.
    """
    xp = namespace(X)
    if xp is not np:
        return _l2_rows_xp(X, xp)
    squares = np.einsum("ij,ij->i", X, X)
    norms = np.sqrt(squares)
    # Two reductions decide for all rows at once (NaN sums fail both, as they should).
    if squares.size and squares.min() >= _SAFE_SQUARES and squares.max() < np.inf:
        return X / norms[:, np.newaxis]
    unsafe = ~((squares >= _SAFE_SQUARES) & (squares < np.inf))
    norms[unsafe] = _guarded_norms(X[unsafe])
    norms[norms == 0.0] = 1.0
    return X / norms[:, np.newaxis]


def _l2_rows_xp(X, xp):
    """:func:`l2_rows` in an array API namespace (no ``einsum``, no masked writes)."""
    squares = xp.sum(X * X, axis=1)
    unsafe = ~((squares >= _SAFE_SQUARES) & (squares < xp.inf))
    norms = xp.sqrt(squares)
    if xp.any(unsafe):
        largest = xp.max(xp.abs(X), axis=1)
        scale = xp.where(largest == 0.0, 1.0, largest)
        scaled = X / scale[:, None]
        norms = xp.where(unsafe, largest * xp.sqrt(xp.sum(scaled * scaled, axis=1)), norms)
    norms = xp.where(norms == 0.0, 1.0, norms)
    return X / norms[:, None]


def _guarded_norms(X):
    """Euclidean row norms computed on rows scaled by their largest absolute value."""
    largest = np.max(np.abs(X), axis=1, initial=0.0)
    scale = np.where(largest == 0.0, 1.0, largest)
    scaled = X / scale[:, np.newaxis]
    return largest * np.sqrt(np.einsum("ij,ij->i", scaled, scaled))


def cosine_logits(X_normalized, weights, kappa):
    """``kappa * X @ l2cols(W)`` (Eq. 9 and Eq. 17).

    ``X_normalized`` has unit rows. A column of ``weights`` that is exactly zero
    (a class never learned) stays zero, so its logit is 0.
    """
    return kappa * (X_normalized @ normalize(weights, norm="l2", axis=0))


def onehot_targets(y_indices, n_classes, as_sparse=False, like=None):
    """The one-hot matrix of plain ACIL: row i has a 1 in column ``y_indices[i]``.

    With ``as_sparse``, a CSR array: then ``X^T Y`` costs B d instead of 2 B d C
    flops, a third of a call's cost at d = 384, C = 100. It is built from its CSR
    arrays directly (one entry per row), without a coordinate-format conversion.

    ``y_indices`` is a host (numpy) array. With ``like``, an array of another
    namespace than numpy, the matrix is a dense float64 array of that namespace
    on its device (the array API has no sparse arrays), built there from the
    indices.
    """
    n_rows = y_indices.shape[0]
    xp = np if like is None else namespace(like)
    if xp is not np:
        indices = xp.asarray(y_indices, device=device(like))
        columns = xp.arange(n_classes, device=device(like))
        return xp.astype(indices[:, None] == columns[None, :], xp.float64)
    if as_sparse:
        return sparse.csr_array(
            (np.ones(n_rows), np.asarray(y_indices), np.arange(n_rows + 1)),
            shape=(n_rows, n_classes),
        )
    targets = np.zeros((n_rows, n_classes))
    targets[np.arange(y_indices.shape[0]), y_indices] = 1.0
    return targets


def mix_targets(scaled_logits, spread=None):
    """``softmax(S)``, or with a spread the unscented mix of Eq. 11.

    ``Y = l1norm(0.6 softmax(S) + 0.2 softmax(S + spread) + 0.2 softmax(S - spread))``.
    """
    if spread is None:
        return softmax(scaled_logits, axis=1)
    mixed = (
        0.6 * softmax(scaled_logits, axis=1)
        + 0.2 * softmax(scaled_logits + spread, axis=1)
        + 0.2 * softmax(scaled_logits - spread, axis=1)
    )
    return normalize(mixed, norm="l1", axis=1)


def local_positions(positions, y_indices):
    """Each row's index among the classes of a call's teacher.

    ``positions`` are the teacher's classes (columns of the full label set, sorted):
    those with rows of positive weight. A zero-weight row of another class gets an
    arbitrary valid index, which its zero weight then cancels everywhere.
    """
    local = np.searchsorted(positions, y_indices)
    return np.clip(local, 0, len(positions) - 1)


def place_columns(local_targets, positions, n_classes):
    """Targets over a call's classes placed in their columns of the full label set."""
    return _place_columns(local_targets, positions, n_classes, namespace(local_targets))


def eta_gmm(n_known, n_total):
    """Eq. 12: ``1 + 0.25 / (1 + 0.5 * C_known / C_total)``."""
    return 1.0 + 0.25 / (1.0 + 0.5 * n_known / n_total)


def eta_hinf(gamma):
    """Eq. 13: ``1 - gamma^-2``, the H-infinity attenuation of the Gram term."""
    return 1.0 - gamma**-2.0
