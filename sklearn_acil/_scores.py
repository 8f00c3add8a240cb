"""Open-set scores on arrays: how typical a row is of what the classifier learned.

Every score follows scikit-learn's outlier convention: higher is more typical (a
learned place), lower more novel. Two families, each a pure function here:

* **from the logits** over the learned classes: the largest softmax probability, the
  largest logit, and the energy ``log sum_c exp(logit_c)`` (Liu et al. 2020: a free
  energy, negated so that higher is more typical);
* **from the feature space** of the rows the classifier learns on, read from their
  exact streamed sufficient statistics: the Gram matrix ``G = sum w z z^T``, the
  class sums ``s_c = sum_{y = c} w z`` and the class weights ``n_c``. A tied
  covariance Mahalanobis distance to the nearest class mean (Lee et al. 2018),
  its relative form (Ren et al. 2021: minus the distance to the background of all
  learned rows), and the cosine similarity to the nearest class mean. The rows
  are L2-normalized before they enter the statistics, which is the normalization
  "Mahalanobis++" (Mueller and Hein, ICML 2025) puts before the same estimate.

The covariances are the within-class (or total) scatter plus ``reg * I``, divided by
the learned weight ``N``: the classifier's own ridge prior on the scatter, so that
they are positive definite when the learned rows span fewer than d directions (a
first task of ten places). A score is a distance or a similarity of each row
alone, so it is the same whatever rows are scored with it.
"""

from dataclasses import dataclass

import numpy as np

from ._array_api import add_to_diagonal, cholesky, device, namespace, solve_triangular

#: The score kinds read from the logits over the learned classes.
LOGIT_KINDS = ("max-softmax", "max-logit", "energy")
#: The kinds read from the feature-space sufficient statistics.
FEATURE_KINDS = ("mahalanobis", "relative-mahalanobis", "cosine")


def max_logit(logits):
    """The largest logit of each row (n_samples,); ``logits`` over learned classes only."""
    return namespace(logits).max(logits, axis=1)


def energy(logits):
    """``log sum_c exp(logit_c)`` of each row, computed stably (the negated free energy)."""
    xp = namespace(logits)
    top = xp.max(logits, axis=1)
    return top + xp.log(xp.sum(xp.exp(logits - top[:, None]), axis=1))


def max_softmax(logits):
    """The largest softmax probability of each row: ``exp(max logit - logsumexp)``."""
    xp = namespace(logits)
    return xp.exp(max_logit(logits) - energy(logits))


def class_means(class_sums, counts):
    """``mu_c = s_c / n_c`` as rows (n_classes, d) of the classes given."""
    return (class_sums / counts).T


def scatter_factor(gram, class_sums, counts, reg, within=True):
    """Lower Cholesky factor of the tied covariance ``(S + reg I) / N``.

    ``S`` is the within-class scatter ``G - sum_c s_c s_c^T / n_c`` (``within``),
    or the total scatter about the mean of all rows ``G - s s^T / N`` with
    ``s = sum_c s_c`` (the background of the relative Mahalanobis distance).
    ``gram`` (d x d), ``class_sums`` (d x C) and ``counts`` (C,) cover the same
    learned rows; ``N = sum_c n_c``.
    """
    xp = namespace(gram)
    total = xp.sum(counts)
    if within:
        scatter = gram - (class_sums / counts) @ class_sums.T
    else:
        row_sum = xp.sum(class_sums, axis=1)
        scatter = gram - xp.reshape(row_sum, (-1, 1)) * xp.reshape(row_sum, (1, -1)) / total
    # Symmetric to the last bit: a Cholesky factor must not see rounding asymmetry.
    scatter = (scatter + scatter.T) / 2
    return cholesky(add_to_diagonal(scatter, reg, xp) / total, xp)


def squared_mahalanobis(rows, means, factor):
    """``(z - mu_c)^T Sigma^{-1} (z - mu_c)`` for every row and mean (n_samples, n_means).

    ``factor`` is the lower Cholesky factor ``L`` of ``Sigma``: rows and means are
    whitened by ``L^{-1}`` once (n d^2 + C d^2 flops), then compared by squared
    Euclidean distance. Clipped at 0 (the expansion can round below it).
    """
    xp = namespace(rows)
    white_rows = solve_triangular(factor, rows.T, xp, lower=True)
    white_means = solve_triangular(factor, means.T, xp, lower=True)
    squared = (
        xp.reshape(xp.sum(white_rows * white_rows, axis=0), (-1, 1))
        - 2.0 * (white_rows.T @ white_means)
        + xp.reshape(xp.sum(white_means * white_means, axis=0), (1, -1))
    )
    return xp.clip(squared, min=0.0)


@dataclass(frozen=True)
class FeatureModel:
    """What the feature-space scores need, built once per state from its statistics.

    ``means`` (C, d) of the learned classes, the lower Cholesky factors of the
    within-class and of the total covariance (:func:`scatter_factor`), the mean of
    all learned rows (1, d), and the class sums (d, C) for the cosine score.
    """

    means: object
    within_factor: object
    background_mean: object
    background_factor: object
    class_sums: object

    @classmethod
    def from_statistics(cls, gram, class_sums, counts, reg):
        """From ``G``, the class sums and weights of the learned classes, at ``reg``."""
        xp = namespace(gram)
        background_mean = xp.reshape(xp.sum(class_sums, axis=1) / xp.sum(counts), (1, -1))
        return cls(
            class_means(class_sums, counts),
            scatter_factor(gram, class_sums, counts, reg),
            background_mean,
            scatter_factor(gram, class_sums, counts, reg, within=False),
            class_sums,
        )

    def score(self, kind, rows):
        """The feature-space score ``kind`` of :data:`FEATURE_KINDS` (n_samples,)."""
        xp = namespace(rows)
        if kind == "cosine":
            return cosine_score(rows, self.class_sums)
        nearest = xp.min(squared_mahalanobis(rows, self.means, self.within_factor), axis=1)
        if kind == "mahalanobis":
            return -nearest
        # Ren et al. 2021: the nearest class's distance less the background's.
        background = squared_mahalanobis(rows, self.background_mean, self.background_factor)
        return background[:, 0] - nearest


def cosine_score(rows, class_sums):
    """The largest cosine similarity of each row to a class mean (rows unit-norm or not).

    The mean's direction is its class sum's, so the counts do not enter.
    """
    xp = namespace(rows)
    norms = xp.sqrt(xp.sum(class_sums * class_sums, axis=0))
    row_norms = xp.sqrt(xp.sum(rows * rows, axis=1))
    row_norms = xp.where(row_norms == 0.0, 1.0, row_norms)
    similarity = (rows @ class_sums) / (xp.reshape(row_norms, (-1, 1)) * xp.reshape(norms, (1, -1)))
    return xp.max(similarity, axis=1)


def logit_score(kind, logits):
    """The logit score ``kind`` of :data:`LOGIT_KINDS` (n_samples,)."""
    return {"max-softmax": max_softmax, "max-logit": max_logit, "energy": energy}[kind](logits)


def learned_columns(array, learned_mask):
    """The columns of ``array`` of the learned classes (a host boolean mask)."""
    xp = namespace(array)
    if xp is np:
        return array[:, learned_mask]
    return xp.take(array, xp.asarray(np.flatnonzero(learned_mask), device=device(array)), axis=1)
