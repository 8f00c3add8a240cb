"""Streaming linear discriminant analysis (Hayes & Kanan, 2020): class means, one covariance."""

from numbers import Real

import numpy as np
from scipy.linalg import cho_factor, cho_solve, pinvh
from scipy.special import softmax
from sklearn.utils._param_validation import Interval

from ._streaming import StreamingClassifier, merge_class_means


def _merge_within_scatter(scatter, counts, X, codes, batch_means, batch_counts, delta):
    """Within-class scatter after a call, by Chan, Golub and LeVeque's pairwise merge.

    ``scatter = sum_k sum_{i in k} (x_i - mu_k)(x_i - mu_k)^T`` over every row seen.
    The call adds its own within-class scatter (rows about the call's class means) and,
    for each class, ``n_k m_k / (n_k + m_k) * delta_k delta_k^T`` with ``delta_k`` the
    call's class mean minus the running one: exactly the scatter of the joint rows.
    """
    centered = X - batch_means[codes]
    weight = np.divide(
        counts * batch_counts,
        counts + batch_counts,
        out=np.zeros(counts.size),
        where=batch_counts > 0,
    )
    return scatter + centered.T @ centered + (delta.T * weight) @ delta


class StreamingLDA(StreamingClassifier):
    """Streaming linear discriminant analysis (SLDA, Hayes & Kanan 2020).

    A Gaussian model of each class with its own mean and one covariance shared by all
    classes, learned from a stream: each ``partial_fit`` call updates the class means
    and the shared covariance exactly (Chan et al.'s merge of the running statistics
    with the call's), so the model equals the batch closed form on all rows seen,
    however the stream is split. A query gets the class of the largest linear
    discriminant ``x^T Lambda mu_k - mu_k^T Lambda mu_k / 2`` (``decision_function``);
    ``predict_proba`` is their softmax.

    The conventions are those of the authors' public code (``Deep_SLDA``): the shared
    covariance is the pooled within-class scatter divided by the number of rows
    (``Sigma = sum_k sum_{i in k} (x_i - mu_k)(x_i - mu_k)^T / n``), it is shrunk toward
    the identity as ``(1 - shrinkage) Sigma + shrinkage I`` and inverted with a
    pseudo-inverse (``Lambda``; a Cholesky solve when ``shrinkage > 0`` makes the matrix
    positive definite, where the two agree), and class priors are equal (no log-prior term). Their
    code updates ``Sigma`` one row at a time with an approximate rule; the update here
    is the exact one, which is what that rule approximates.

    Parameters
    ----------
    shrinkage : float in [0, 1], default=1e-4
        Weight of the identity in the shrunk covariance, the paper's epsilon.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted labels, declared or met.
    class_count_ : ndarray of shape (n_classes,)
        Training rows of each class (0 for a declared label not met yet).
    means_ : ndarray of shape (n_classes, n_features)
        Mean of each class's training rows; zero for a class not met yet.
    covariance_ : ndarray of shape (n_features, n_features)
        The shared covariance ``Sigma`` (before shrinkage).
    coef_ : ndarray of shape (n_classes, n_features)
        ``Lambda mu_k`` for each class, recomputed at the end of each call.
    intercept_ : ndarray of shape (n_classes,)
        ``-mu_k^T Lambda mu_k / 2``.
    n_features_in_ : int
        Number of features.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Column names, when ``X`` was a DataFrame with string column names.

    See Also
    --------
    sklearn.discriminant_analysis.LinearDiscriminantAnalysis : The batch LDA.
    NearestClassMean : Class means with the identity as covariance.

    References
    ----------
    Hayes and Kanan (2020), "Lifelong machine learning with deep streaming linear
    discriminant analysis", CVPR Workshops.

    Examples
    --------
    >>> from baselines import StreamingLDA
    >>> slda = StreamingLDA().partial_fit([[0, 0], [1, 1], [0, 1]], [0, 0, 0])
    >>> slda = slda.partial_fit([[4, 0], [5, 1], [4, 1]], [1, 1, 1])
    >>> slda.predict([[0.5, 0.5], [4.5, 0.0]])
    array([0, 1])
    >>> slda.covariance_
    array([[0.2222..., 0.1111...],
           [0.1111..., 0.2222...]])
    """

    _parameter_constraints: dict = {"shrinkage": [Interval(Real, 0, 1, closed="both")]}

    def __init__(self, shrinkage=1e-4):
        self.shrinkage = shrinkage

    def _update(self, X, codes, position, n_classes):
        n_features = X.shape[1]
        means = self._previous("means_", position, n_classes, n_features)
        counts = self._previous_counts(position, n_classes)
        n_before = counts.sum()
        scatter = (
            self.covariance_ * n_before
            if hasattr(self, "covariance_")
            else np.zeros((n_features, n_features))
        )
        means, batch_means, batch_counts, delta = merge_class_means(means, counts, X, codes)
        scatter = _merge_within_scatter(
            scatter, counts, X, codes, batch_means, batch_counts, delta
        )
        covariance = scatter / (n_before + codes.size)
        shrunk = (1.0 - self.shrinkage) * covariance
        shrunk.flat[:: n_features + 1] += self.shrinkage
        if self.shrinkage > 0:
            # Sigma + shrinkage I is positive definite: its Cholesky solve equals the
            # pseudo-inverse at a fraction of the cost of pinvh's eigendecomposition.
            coef = cho_solve(cho_factor(shrunk), means.T).T
        else:
            coef = means @ pinvh(shrunk)
        return {
            "means_": means,
            "covariance_": covariance,
            "coef_": coef,
            "intercept_": -0.5 * np.einsum("kd,kd->k", coef, means),
        }

    def _scores(self, X):
        # The linear discriminants x^T Lambda mu_k - mu_k^T Lambda mu_k / 2.
        return X @ self.coef_.T + self.intercept_

    def predict_proba(self, X):
        """Class posteriors of the Gaussian model with equal priors; 0 for classes not learned.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query rows.

        Returns
        -------
        ndarray of shape (n_samples, n_classes)
            The softmax of the linear discriminants over the learned classes (as
            Hayes & Kanan's code gives it). The row's largest entry is its confidence.
        """
        return softmax(self._query_scores(X), axis=1)
