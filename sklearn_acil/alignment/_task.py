"""Closed-form domain alignment to task 1: moment matching and Analytic A-DDA (Eq. 1-6).

The maths lives in the module-level functions, which work on arrays; the
estimators only validate input, keep the task-1 reference and call them.

The functions take any array-API namespace (numpy, torch, ``array_api_strict``,
on any device): with ``sklearn.set_config(array_api_dispatch=True)`` the
estimators keep their fitted arrays in the input's namespace and on its device.
numpy inputs run the same numpy calls as without dispatch.
"""

from numbers import Real

import numpy as np
from scipy import linalg
from sklearn.utils._array_api import move_to
from sklearn.utils._param_validation import Interval

from .._array_api import add_to_diagonal, device, namespace
from ._base import _TaskAligner
from ._moments import _moment_align, _population_variance, _source_moments, check_finite_moments

__all__ = ["MomentAligner", "AnalyticDomainAdapter"]


def _label_codes(y, xp, target_device):
    """Codes ``0..n_labels-1`` of the labels in sorted order, in ``xp`` on ``target_device``.

    The labels stay in their own namespace to be sorted (they may be strings,
    which only numpy holds); only the integer codes move to the rows' namespace.
    """
    labels, codes = namespace(y).unique_inverse(y)
    if not (isinstance(codes, np.ndarray) and xp is np):
        codes = move_to(codes, xp=xp, device=target_device)
    return codes, labels.shape[0]


def _class_prototypes(X, y):
    """Class centroids of the rows, one row per label present (Eq. 3).

    Returns the prototype matrix ``P`` of shape (n_labels, n_features), labels in
    sorted order. numpy sums the rows of all classes in one scatter-add; the array
    API has none, so other namespaces sum them with one product by the one-hot
    membership matrix (a loop over classes with boolean masks, as scikit-learn's
    ``discriminant_analysis._class_means`` does, would wait on a GPU once per
    class for the mask's size).
    """
    xp = namespace(X)
    codes, n_labels = _label_codes(y, xp, device(X))
    if xp is np:
        counts = np.bincount(codes, minlength=n_labels)
        sums = np.zeros((n_labels, X.shape[1]), dtype=X.dtype)
        np.add.at(sums, codes, X)
        return sums / counts[:, None]
    labels = xp.arange(n_labels, dtype=codes.dtype, device=device(X))
    membership = xp.astype(codes[:, None] == labels[None, :], X.dtype)
    return (membership.T @ X) / xp.sum(membership, axis=0)[:, None]


def _solve_positive_definite(matrix, rhs, xp):
    """``matrix^{-1} rhs`` for a symmetric positive-definite ``matrix``.

    numpy uses LAPACK's Cholesky solver through scipy; the array API standard has
    a general ``linalg.solve`` only, which is exact for this small C x C system too.
    """
    if xp is np:
        return linalg.solve(matrix, rhs, assume_a="pos")
    return xp.linalg.solve(matrix, rhs)


def _geometric_projection(prototypes, alpha, reg):
    """Closed-form geometric projection ``P_geom`` from class prototypes (Eq. 4-5).

    With centred prototypes ``A = P - mean(P)`` (C x D) and
    ``Sigma_proto = A^T A / C`` (Eq. 4),
    ``P_geom = I + alpha * (Sigma_proto (Sigma_proto + reg I)^{-1} - I)`` (Eq. 5).

    ``Sigma_proto`` has rank at most C - 1, so the D x D inverse is replaced by the
    push-through identity ``A^T A (A^T A + C reg I)^{-1} = A^T (A A^T + C reg I)^{-1} A``:
    one C x C positive-definite solve instead of a D x D one, same matrix.
    """
    xp = namespace(prototypes)
    n_prototypes = prototypes.shape[0]
    centred = prototypes - xp.mean(prototypes, axis=0)
    gram = add_to_diagonal(centred @ centred.T, n_prototypes * reg, xp)
    shrinkage = centred.T @ _solve_positive_definite(gram, centred, xp)
    return add_to_diagonal(alpha * shrinkage, 1.0 - alpha, xp)


def _apply_projection(X, projection):
    """Fully aligned rows ``x_aligned = x_vda P_geom^T`` (Eq. 6)."""
    return X @ projection.T


class MomentAligner(_TaskAligner):
    """Moment-matching domain alignment to the first task ("Vanilla DA", Eq. 1-2).

    The first ``partial_fit`` call stores the task-1 mean and population variance
    (ddof=0). Each later call is standardised with its own moments and rescaled
    to the task-1 ones::

        x_vda = (x - mu_src) / sqrt(var_src + eps) * sqrt(var_task1 + eps) + mu_task1

    The paper aligns only while training and evaluates on raw features, so
    ``partial_fit_transform`` returns aligned rows while ``transform`` is the
    identity unless ``inference="batch"``.

    Parameters
    ----------
    eps : float, default=1e-5
        Stabilising constant added once to each variance, as Eq. 1-2 write it.
    inference : {"identity", "batch"}, default="identity"
        What ``transform`` does: pass rows unchanged (the paper's evaluation) or
        align the given rows to task 1 with their own moments.

    Attributes
    ----------
    reference_mean_ : array of shape (n_features,)
        Task-1 mean (float64), in the input's namespace and on its device.
    reference_var_ : array of shape (n_features,)
        Task-1 population variance, without ``eps`` (float64).
    n_calls_ : int
        Number of calls learned (tasks seen).
    n_features_in_ : int
        Number of features seen during the first call.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen during the first call, when they are all strings.

    See Also
    --------
    AnalyticDomainAdapter : Moment matching followed by the class-prototype
        geometric projection (Eq. 3-6).
    sklearn.preprocessing.TargetEncoder : Another transformer whose
        ``fit_transform`` differs from ``fit().transform()``.

    Notes
    -----
    Training output and inference output differ by design, as in
    :class:`~sklearn.preprocessing.TargetEncoder`. Since a single call is its own
    reference, ``fit_transform(X)`` is ``X`` and equals ``fit(X).transform(X)``.

    Array API: as for :class:`~sklearn_acil.SessionAligner`, with
    ``sklearn.set_config(array_api_dispatch=True)`` the rows may be torch tensors
    (any device) or ``array_api_strict`` arrays; the fitted arrays and the outputs
    stay in the first call's namespace and on its device, in float64 (float32 on a
    device without it), and later calls must use the same (a ``ValueError`` says
    so otherwise).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import MomentAligner
    >>> rng = np.random.default_rng(0)
    >>> task1 = rng.normal(0.0, 1.0, size=(200, 3))
    >>> task2 = rng.normal(5.0, 3.0, size=(200, 3))
    >>> aligner = MomentAligner()
    >>> np.allclose(aligner.partial_fit_transform(task1), task1)
    True
    >>> aligned = aligner.partial_fit_transform(task2)
    >>> np.allclose(aligned.mean(axis=0), task1.mean(axis=0))
    True
    >>> np.allclose(aligner.transform(task2), task2)
    True
    """

    _parameter_constraints: dict = {
        **_TaskAligner._parameter_constraints,
        "eps": [Interval(Real, 0, None, closed="neither")],
    }
    _TRANSFORM_PARAMS = ("inference", "eps")

    def __init__(self, eps=1e-5, inference="identity"):
        self.eps = eps
        self.inference = inference

    def _learn_first_call(self, X, y):
        xp = namespace(X)
        mean = xp.mean(X, axis=0)
        fitted = {"reference_mean_": mean, "reference_var_": _population_variance(X, mean, xp)}
        check_finite_moments(xp, *fitted.values())
        return X, fitted

    def _learn_later_call(self, X, y):
        return self._align_batch(X), {}

    def _align_batch(self, X):
        xp = namespace(X)
        source_mean, source_var = _source_moments(X, self.eps, xp=xp)
        return _moment_align(
            X, source_mean, source_var, self.reference_mean_, self.reference_var_, self.eps, xp=xp
        )

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.array_api_support = True
        return tags


class AnalyticDomainAdapter(MomentAligner):
    """Analytic A-DDA: moment matching plus a closed-form geometric projection (Eq. 1-6).

    Each call after the first is moment-aligned to task 1 (Eq. 1-2); the class
    prototypes of the aligned rows (Eq. 3) give the prototype covariance (Eq. 4),
    from which the Tikhonov-regularised projection

        P_geom = I + alpha * (Sigma_proto (Sigma_proto + reg I)^{-1} - I)

    is built (Eq. 5) and applied, ``x_aligned = x_vda P_geom^T`` (Eq. 6). The
    first call is the reference and passes unchanged. ``transform`` is the
    identity unless ``inference="batch"``.

    Parameters
    ----------
    alpha : float, default=0.01
        Residual smoothing factor of Eq. 5 (strength of the geometric correction).
    reg : float, default=0.1
        Tikhonov regularisation ``lambda_reg`` of Eq. 5.
    eps : float, default=1e-5
        Stabilising constant added once to each variance, as Eq. 1-2 write it.
    inference : {"identity", "batch"}, default="identity"
        What ``transform`` does: pass rows unchanged (the paper's evaluation), or
        moment-align the given rows with their own moments and apply the
        ``geometric_projection_`` of the latest call (labels are unknown at
        inference, so no new prototypes can be formed).

    Attributes
    ----------
    reference_mean_ : array of shape (n_features,)
        Task-1 mean (float64), in the input's namespace and on its device.
    reference_var_ : array of shape (n_features,)
        Task-1 population variance, without ``eps`` (float64).
    geometric_projection_ : array of shape (n_features, n_features)
        ``P_geom`` of the latest call (the identity after the first call).
    n_calls_ : int
        Number of calls learned (tasks seen).
    n_features_in_ : int
        Number of features seen during the first call.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen during the first call, when they are all strings.

    See Also
    --------
    MomentAligner : The moment-matching stage alone ("Vanilla DA").

    Notes
    -----
    The prototypes are those of the labels present in the call (the paper's
    "unique local labels present in task t"). ``Sigma_proto`` has rank at most
    C - 1, so ``P_geom`` is computed with one C x C solve (push-through
    identity) rather than a D x D inverse; the matrix is the same.

    Array API: as for :class:`MomentAligner`. The labels may stay numpy
    (strings, say): they are sorted there, and only their integer codes move to
    the rows' device.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import AnalyticDomainAdapter
    >>> rng = np.random.default_rng(0)
    >>> X1, y1 = rng.normal(size=(100, 4)), np.repeat([0, 1], 50)
    >>> X2, y2 = rng.normal(2.0, 2.0, size=(100, 4)), np.repeat([2, 3], 50)
    >>> adda = AnalyticDomainAdapter()
    >>> adda.partial_fit_transform(X1, y1).shape
    (100, 4)
    >>> aligned = adda.partial_fit_transform(X2, y2)
    >>> adda.geometric_projection_.shape
    (4, 4)
    """

    _parameter_constraints: dict = {
        **MomentAligner._parameter_constraints,
        "alpha": [Interval(Real, 0, 1, closed="both")],
        "reg": [Interval(Real, 0, None, closed="neither")],
    }

    def __init__(self, alpha=0.01, reg=0.1, eps=1e-5, inference="identity"):
        self.alpha = alpha
        self.reg = reg
        self.eps = eps
        self.inference = inference

    def _learn_first_call(self, X, y):
        aligned, fitted = super()._learn_first_call(X, y)
        identity = namespace(X).eye(X.shape[1], dtype=X.dtype, device=device(X))
        fitted["geometric_projection_"] = identity
        return aligned, fitted

    def _learn_later_call(self, X, y):
        x_vda = super()._align_batch(X)
        projection = _geometric_projection(_class_prototypes(x_vda, y), self.alpha, self.reg)
        return _apply_projection(x_vda, projection), {"geometric_projection_": projection}

    def _align_batch(self, X):
        return _apply_projection(super()._align_batch(X), self.geometric_projection_)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = True
        return tags
