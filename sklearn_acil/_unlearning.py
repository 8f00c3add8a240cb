"""Unlearning: removing a learned call's rows from the analytic state, and recognizing that call.

The paper reads the recursion of Eq. 16 as Kalman covariance propagation: ``R`` is
the posterior precision of the weights under the prior precision ``reg * I``, and
``K = R^{-1}`` their posterior covariance. Removing rows is that recursion run
backwards, and it is exact: ``R - eta Z^T Z`` and ``Q - Z^T Y``, in the Cholesky
form directly and in the Woodbury form with the matrix inversion lemma run backwards
(the sign of Eq. 16 flipped). The Gram part ``R - reg I`` of an honest state is a
sum of Gram matrices, positive semi-definite; a downdate that breaks that removed
rows that were never learned (or removed them twice) and is refused.

To remove a call, the state keeps per learned call a fingerprint: a few
order-independent sums of its rows and labels (:func:`call_fingerprint`), so that
the rows passed to remove it are matched to the call they came from, without
keeping any row.

Nothing here modifies its inputs, so a caller whose operation fails keeps its state.
"""

import functools
import zlib

import numpy as np
from scipy import linalg

# The Gram part R - reg I may come out of a downdate slightly indefinite by
# rounding: tolerate eigenvalues down to -(this * reg + its share of the removed trace).
_GRAM_RTOL = 1e-6
_TRACE_RTOL = 1e-12
# Fingerprints project rows on a few fixed directions; the seed fixes them forever
# so that a fingerprint computed at learning time can be matched much later.
_FINGERPRINT_SEED = 20120331
_FINGERPRINT_DIRECTIONS = 2
#: Length of :func:`call_fingerprint`'s vector.
FINGERPRINT_SIZE = 3 + _FINGERPRINT_DIRECTIONS


class DowndateError(ValueError):
    """A downdate would leave a Gram matrix that no set of learned rows can have."""


# --- removing rows ------------------------------------------------------------------


def _gram_tolerance(reg, removed_trace):
    return _GRAM_RTOL * reg + _TRACE_RTOL * removed_trace


def _cholesky_succeeds(matrix):
    try:
        linalg.cho_factor(matrix, check_finite=False)
    except linalg.LinAlgError:
        return False
    return True


def _refuse_downdate():
    raise DowndateError(
        "Removing these rows leaves a precision whose Gram part R - reg*I is not "
        "positive semi-definite: they (or some of them) were never learned, or were "
        "already removed. The state is unchanged."
    )


def check_remaining_precision(precision, reg, removed_trace=0.0):
    """Raise :class:`DowndateError` unless ``precision - reg * I`` is (nearly) PSD.

    ``removed_trace`` is the trace of the Gram term just removed (``eta`` times the
    sum of the rows' squared norms); rounding in the subtraction scales with it.
    """
    shifted = precision.copy()
    shifted.flat[:: shifted.shape[0] + 1] -= reg - _gram_tolerance(reg, removed_trace)
    if not _cholesky_succeeds(shifted):
        _refuse_downdate()


def check_remaining_inverse(inverse, reg, removed_trace=0.0):
    """:func:`check_remaining_precision` for ``K = R^{-1}``: ``R >= s I`` iff ``I - s K >= 0``."""
    floor = reg - _gram_tolerance(reg, removed_trace)
    if floor <= 0:
        return
    shifted = -floor * inverse
    shifted.flat[:: shifted.shape[0] + 1] += 1.0
    if not _cholesky_succeeds(shifted):
        _refuse_downdate()


def downdate_precision(precision, gram, eta, reg):
    """``R - eta * gram``, the Cholesky form of removing rows (Eq. 15 backwards).

    Parameters
    ----------
    precision : ndarray of shape (d, d)
        R, including ``reg * I``.
    gram : ndarray of shape (d, d)
        ``Z^T diag(w) Z`` of the rows to remove.
    eta : float
        The Gram factor those rows were learned with (Eq. 14).
    reg : float
        The ``reg`` that ``precision`` contains.

    Returns
    -------
    precision : ndarray of shape (d, d)
        The precision without the rows.

    Raises
    ------
    DowndateError
        If ``R - eta gram - reg I`` is not positive semi-definite (to rounding).
    """
    downdated = precision - eta * gram
    check_remaining_precision(downdated, reg, eta * np.trace(gram))
    return downdated


def downdate_inverse(inverse, rows, eta, reg):
    """``(R - eta Z^T Z)^{-1}`` from ``K = R^{-1}``: Eq. 16 with the sign flipped.

    ``K' = K + eta K Z^T (I_B - eta Z K Z^T)^{-1} Z K``. The B x B capacitance
    ``I - eta Z K Z^T`` is positive definite exactly when ``R - eta Z^T Z`` is
    (Sylvester's determinant identity); it is solved through its Cholesky factor.

    Parameters
    ----------
    inverse : ndarray of shape (d, d)
        K, the inverse of a precision that includes ``reg * I``.
    rows : ndarray of shape (B, d)
        ``sqrt(w) * Z`` of the rows to remove.
    eta : float
        The Gram factor those rows were learned with.
    reg : float
        The ``reg`` the precision contains.

    Returns
    -------
    inverse : ndarray of shape (d, d)
        K without the rows (symmetrized).

    Raises
    ------
    DowndateError
        As :func:`downdate_precision`.
    """
    k_zt = inverse @ rows.T
    capacitance = -eta * (rows @ k_zt)
    capacitance.flat[:: capacitance.shape[0] + 1] += 1.0
    try:
        factor = linalg.cho_factor(capacitance, check_finite=False)
    except linalg.LinAlgError:
        _refuse_downdate()
    gain = linalg.cho_solve(factor, k_zt.T, check_finite=False)
    downdated = inverse + eta * (k_zt @ gain)
    downdated = (downdated + downdated.T) / 2
    check_remaining_inverse(downdated, reg, eta * np.einsum("ij,ij->", rows, rows))
    return downdated


def downdate_class_counts(counts, removed, rtol=1e-9):
    """Per-class learned weight after removing ``removed``; classes emptied become 0.

    Rounding in sums of fractional weights is cleared to exactly 0 (within ``rtol``
    of what the class held), so that "no row of this class is left" is decidable.

    Raises
    ------
    DowndateError
        If a class would hold negative weight: more of its rows are removed than
        were learned.
    """
    remaining = counts - removed
    cleared = np.abs(remaining) <= rtol * np.maximum(counts, removed)
    if np.any(remaining[~cleared] < 0):
        raise DowndateError(
            "More weight is removed from some class than it learned: these rows were "
            "never learned, or were already removed. The state is unchanged."
        )
    remaining[cleared] = 0.0
    return remaining


# --- identifying a learned call -----------------------------------------------------


def label_codes(labels):
    """A number in [0, 1) per label, stable across processes, from its string form."""
    return np.array([_label_code(label) for label in labels], dtype=np.float64)


@functools.lru_cache(maxsize=2**16)
def _label_code(label):
    # A stream codes the same labels call after call: remembered, not re-hashed.
    return zlib.crc32(str(label).encode()) / 2.0**32


def call_fingerprint(row_sum, class_weights, class_codes):
    """A few order-independent sums that identify one call's rows and labels.

    ``[sum w, (sum w z) . u_j for fixed random u_j, sum w c, sum w c^2]`` with ``z``
    the student rows and ``c`` the rows' label codes (:func:`label_codes`), from the
    call's weighted row sum ``row_sum`` (d,) and its weight per class
    ``class_weights`` over the classes whose codes are ``class_codes``. Built from
    sums over rows, so the rows can be passed again in any order, or reduced over
    chunks; a few floats per call, no rows.
    """
    directions = _fingerprint_directions(row_sum.shape[0])
    fingerprint = np.empty(FINGERPRINT_SIZE)
    fingerprint[0] = class_weights.sum()
    fingerprint[1:-2] = directions @ row_sum
    weighted_codes = class_weights * class_codes
    fingerprint[-2] = weighted_codes.sum()
    fingerprint[-1] = weighted_codes @ class_codes
    return fingerprint


@functools.lru_cache(maxsize=8)
def _fingerprint_directions(n_features):
    # The same fixed directions for every call of a width (drawn once, read-only).
    directions = np.random.default_rng(_FINGERPRINT_SEED).standard_normal(
        (_FINGERPRINT_DIRECTIONS, n_features)
    )
    directions.setflags(write=False)
    return directions


def matching_call(fingerprints, fingerprint, rtol=1e-8):
    """Index of the last recorded fingerprint equal to ``fingerprint`` (to ``rtol``), or None."""
    for index in range(len(fingerprints) - 1, -1, -1):
        recorded = fingerprints[index]
        scale = np.maximum(np.abs(recorded), np.abs(fingerprint)).max()
        if np.all(np.abs(recorded - fingerprint) <= rtol * scale):
            return index
    return None
