"""Mean and population variance of rows, merged across calls, and the Eq. 1-2 alignment.

Every aligner standardises rows with some moments and rescales them to a
reference's (Eq. 1-2); the moments of several calls, or of each prefix of a
session, are merged with one formula (Chan et al.), :func:`_chan_merge`. The
functions work on arrays of any array-API namespace (numpy itself for numpy
arrays, see :func:`sklearn_acil._array_api.namespace`).
"""

from .._array_api import device, namespace


def _population_variance(X, mean, xp):
    """Per-column ``mean((X - mean)**2)`` (ddof=0), given the column means.

    The two passes numpy's ``var`` makes, bit for bit, without its second
    computation of the mean; torch's ``var`` on the CPU reduces down the rows
    about 3.5 times slower than this.
    """
    return xp.mean((X - mean) ** 2, axis=0)


def check_finite_moments(xp, *moments):
    """Raise ValueError unless every entry of the ``moments`` arrays is finite.

    Validated rows are finite, so non-finite moments mean that float64
    overflowed: a squared deviation from entries of about 1e154 or more exceeds
    its largest number (1.8e308). The variance itself is then not a float64
    number, so no rescaling inside could store it; the error asks for rescaled
    features rather than let inf turn the outputs into inf, NaN or the reference
    mean.
    """
    for moment in moments:
        if not bool(xp.all(xp.isfinite(moment))):
            raise ValueError(
                "The mean or variance of these rows overflows float64 (entries of "
                "about 1e154 or more square past its largest number, 1.8e308). "
                "Rescale the features (divide them by a constant) before aligning them."
            )


def _source_moments(X, eps, xp=None):
    """Mean and stabilised population variance of the call's rows (Eq. 1).

    ``mu_src = mean(X)``, ``sigma2_src = mean((X - mu_src)**2) + eps`` (ddof=0);
    ``eps`` is added here, once, as Eq. 1 writes it. Raises ValueError if they
    overflow float64 (:func:`check_finite_moments`).
    """
    xp = namespace(X) if xp is None else xp
    mean = xp.mean(X, axis=0)
    var = _population_variance(X, mean, xp) + eps
    check_finite_moments(xp, mean, var)
    return mean, var


def _moment_align(X, source_mean, source_var, reference_mean, reference_var, eps, xp=None):
    """Standardise rows with the source moments and rescale to the reference (Eq. 2).

    ``x_vda = (x - mu_src) / sqrt(sigma2_src) * sqrt(sigma2_task1 + eps) + mu_task1``.
    ``source_var`` already holds its ``eps`` (Eq. 1); ``reference_var`` is the raw
    task-1 population variance and gets its ``eps`` here, as Eq. 2 writes it.
    """
    xp = namespace(X) if xp is None else xp
    scale = xp.sqrt(reference_var + eps) / xp.sqrt(source_var)
    return (X - source_mean) * scale + reference_mean


def _chan_merge(count_a, mean_a, m2_a, count_b, mean_b, m2_b):
    """Count, mean and sum of squared deviations of two sets of rows together (Chan et al.).

    With ``n = n_a + n_b`` and ``delta = mu_b - mu_a``: ``mu = mu_a + delta n_b / n``
    and ``M2 = M2_a + M2_b + delta**2 n_a n_b / n``, where ``M2`` is the sum of
    squared deviations from the mean (the population variance times the count).
    Exact for any split of the rows, without keeping any row. ``count_a == 0``
    means the first set is empty (its mean and ``M2`` are then not read). The
    second set may be several at once: ``count_b`` a column of counts and
    ``mean_b``, ``m2_b`` one row each, merged each with the first set.
    """
    if count_a == 0:
        return count_b, mean_b, m2_b
    total = count_a + count_b
    delta = mean_b - mean_a
    mean = mean_a + delta * (count_b / total)
    m2 = m2_a + m2_b + delta**2 * (count_a * count_b / total)
    return total, mean, m2


def _merge_moments(count, mean, var, X, xp=None):
    """Count, mean and population variance of the rows seen so far and those of ``X``.

    ``count == 0`` means nothing seen yet. The moments of ``X`` are two-pass
    (:func:`_population_variance`), merged by :func:`_chan_merge`.
    """
    xp = namespace(X) if xp is None else xp
    n_new = X.shape[0]
    new_mean = xp.mean(X, axis=0)
    new_m2 = _population_variance(X, new_mean, xp) * n_new
    m2 = None if count == 0 else var * count
    total, merged_mean, merged_m2 = _chan_merge(count, mean, m2, n_new, new_mean, new_m2)
    return total, merged_mean, merged_m2 / total


def _running_moments(X, count=0, mean=None, m2=None, xp=None):
    """Cumulative mean and population variance after each row of ``X``.

    Row ``i`` of the outputs holds the moments of the ``count`` rows seen before
    ``X`` (summarised by ``mean`` and ``m2``, the sum of squared deviations) and
    rows ``0..i`` of ``X``. Within ``X`` the prefix sums are taken about the
    chunk's mean (a shift that leaves the moments unchanged and keeps the
    subtraction ``S2 - S1**2 / k`` well conditioned); each prefix is then merged
    with the earlier rows by :func:`_chan_merge`, every row in one vectorised step.

    Returns ``means`` and ``variances`` (n_rows, n_features) and the state after
    the last row: ``(count, mean, m2)``.
    """
    xp = namespace(X) if xp is None else xp
    n_rows = X.shape[0]
    local_counts = xp.arange(1, n_rows + 1, dtype=X.dtype, device=device(X))[:, None]
    pivot = xp.mean(X, axis=0)
    shifted = X - pivot
    sums = xp.cumulative_sum(shifted, axis=0)
    local_means = pivot + sums / local_counts
    # A 0-d zero: the standard's maximum takes arrays (its clip would copy on numpy).
    zero = xp.zeros((), dtype=X.dtype, device=device(X))
    local_m2 = xp.maximum(xp.cumulative_sum(shifted**2, axis=0) - sums**2 / local_counts, zero)
    counts, means, m2s = _chan_merge(count, mean, m2, local_counts, local_means, local_m2)
    # Copies, so that the state does not hold the whole chunk's arrays alive.
    last_mean = xp.asarray(means[-1, :], copy=True)
    last_m2 = xp.asarray(m2s[-1, :], copy=True)
    return means, m2s / counts, (count + n_rows, last_mean, last_m2)
