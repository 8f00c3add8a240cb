"""The task-specialist teacher (paper Eq. 7-9)."""

from numbers import Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, _fit_context
from sklearn.utils._array_api import check_same_namespace
from sklearn.utils._param_validation import Interval
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import _check_sample_weight, check_is_fitted, validate_data

from ._array_api import (
    add_to_diagonal,
    cho_factor,
    cho_solve,
    input_namespace,
    labels_at,
    namespace,
    to_numpy,
)
from ._targets import cosine_logits, l2_rows, onehot_targets
from ._validation import checked_params

# Eq. 8: eps_stable = 1e-5 * Tr(R) / D.
_STABILITY = 1e-5
# Eq. 7: the teacher's ridge lambda inside the continual classifier.
TEACHER_REG = 0.1


def teacher_statistics(X_normalized, targets, sample_weight):
    """The sums of Eq. 7 without the regularizer: ``X^T diag(w) X`` and ``X^T diag(w) Y``.

    Sums over rows, so the statistics of a call split into chunks add up.
    """
    root = namespace(sample_weight).sqrt(sample_weight)[:, None]
    X_weighted = X_normalized * root
    return X_weighted.T @ X_weighted, X_weighted.T @ (targets * root)


def solve_teacher(gram, cross, reg):
    """Teacher weights from its statistics, Eq. 7-8.

    ``R = reg * I + gram`` and ``W = (R + eps_stable I)^{-1} cross`` with
    ``eps_stable = 1e-5 * Tr(R) / D``.
    """
    xp = namespace(gram)
    precision = add_to_diagonal(gram + 0.0, reg, xp)
    eps_stable = _STABILITY * xp.sum(xp.linalg.diagonal(precision)) / precision.shape[0]
    precision = add_to_diagonal(precision, eps_stable, xp)
    return cho_solve(cho_factor(precision, xp), cross, xp)


def teacher_weights(X_normalized, targets, sample_weight, reg):
    """Ridge weights of the teacher on one call's rows, Eq. 7-8."""
    return solve_teacher(*teacher_statistics(X_normalized, targets, sample_weight), reg)


class TaskSpecialistTeacher(ClassifierMixin, BaseEstimator):
    """Closed-form ridge teacher of one task, the paper's task specialist (Eq. 7-9).

    Rows are L2-normalized, the one-hot targets are regressed with Tikhonov
    regularization ``reg`` plus ``eps_stable = 1e-5 * Tr(R) / D``, and the logits are
    cosine similarities to the L2-normalized weight columns, scaled by ``kappa``.
    :class:`AnalyticClassifier` with ``targets="teacher"`` fits one such teacher on
    every ``partial_fit`` call and learns from its softened logits.

    Parameters
    ----------
    reg : float, default=0.1
        Ridge regularization lambda of Eq. 7.
    kappa : float, default=16.0
        Logit scale of Eq. 9.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted labels seen in ``fit`` (numpy, whatever the input).
    coef_ : ndarray of shape (n_features, n_classes)
        Ridge weights ``W_teacher`` of Eq. 8 (before column normalization),
        float64, in the namespace and on the device of the rows of ``fit`` when
        array API dispatch is on (see :class:`AnalyticClassifier`).
    n_features_in_ : int
        Number of features seen in ``fit``.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen in ``fit``, when they are all strings.

    See Also
    --------
    AnalyticClassifier : The continual classifier that learns from this teacher.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import TaskSpecialistTeacher
    >>> X = np.array([[1.0, 0.1], [0.9, 0.0], [0.1, 1.0], [0.0, 0.8]])
    >>> y = np.array([0, 0, 1, 1])
    >>> teacher = TaskSpecialistTeacher().fit(X, y)
    >>> teacher.predict(X)
    array([0, 0, 1, 1])
    """

    _parameter_constraints = {
        "reg": [Interval(Real, 0, None, closed="neither")],
        "kappa": [Interval(Real, 0, None, closed="neither")],
    }

    def __init__(self, reg=0.1, kappa=16.0):
        self.reg = reg
        self.kappa = kappa

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sample_weight=None):
        """Fit the ridge teacher on one task's rows.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The task's feature rows.
        y : array-like of shape (n_samples,)
            The task's labels.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative row weights.

        Returns
        -------
        self : TaskSpecialistTeacher
            The fitted teacher.
        """
        xp = input_namespace(X)
        X, y = validate_data(self, X, to_numpy(y), dtype=xp.float64)
        check_classification_targets(y)
        sample_weight = _check_sample_weight(
            sample_weight, X, dtype=xp.float64, ensure_non_negative=True
        )
        classes, y_indices = np.unique(y, return_inverse=True)
        X_normalized = l2_rows(X)
        targets = onehot_targets(y_indices, len(classes), like=X_normalized)
        self.coef_ = teacher_weights(X_normalized, targets, sample_weight, self.reg)
        self.classes_ = classes
        return self

    def decision_function(self, X):
        """Cosine logits of Eq. 9.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        scores : ndarray of shape (n_samples, n_classes) or (n_samples,)
            Logits; 1-D (``logit_1 - logit_0``) in the two-class case.
        """
        logits = self._logits(X, "decision_function")
        if logits.shape[1] == 2:
            return logits[:, 1] - logits[:, 0]
        return logits

    def predict(self, X):
        """Class of the largest teacher logit.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to classify.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,)
            Predicted labels.
        """
        logits = self._logits(X, "predict")
        return labels_at(self.classes_, namespace(logits).argmax(logits, axis=1))

    def _logits(self, X, method):
        check_is_fitted(self)
        kappa = checked_params(self, ("kappa",), method)["kappa"]
        X = validate_data(self, X, dtype=input_namespace(X).float64, reset=False)
        check_same_namespace(X, self, attribute="coef_", method=method)
        return cosine_logits(l2_rows(X), self.coef_, kappa)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.array_api_support = True
        return tags
