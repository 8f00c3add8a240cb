"""Closed-form domain alignment: moment matching and Analytic A-DDA (Eq. 1-6).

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
from sklearn.base import BaseEstimator, OneToOneFeatureMixin, TransformerMixin, _fit_context
from sklearn.utils._array_api import (
    _add_to_diagonal,
    _is_numpy_namespace,
    _max_precision_float_dtype,
    check_same_namespace,
    device,
    get_namespace,
    move_to,
)
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils._set_output import _wrap_data_with_container
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from ._utils import rollback_on_error
from ._validation import checked_params

__all__ = ["MomentAligner", "AnalyticDomainAdapter"]


# From numpy 2.1 on, the numpy module has every function of the standard these
# modules use (astype, cumulative_sum, unique_inverse, asarray's copy=...), so
# numpy arrays are computed on with numpy itself: exactly the numpy calls of the
# numpy-only code, without scikit-learn's compatibility wrappers (some
# microseconds each, which a frame-by-frame stream pays on every frame).
_NUMPY_IS_AN_ARRAY_API = np.lib.NumpyVersion(np.__version__) >= "2.1.0"


def _namespace_and_device(X):
    """The array namespace and device of ``X``: numpy itself for a numpy array.

    Other arrays go through :func:`sklearn.utils._array_api.get_namespace`
    (numpy unless array API dispatch is on), then
    :func:`~sklearn.utils._array_api.device`; scikit-learn's
    ``get_namespace_and_device`` would first screen its arguments for data
    frames and sparse matrices, which costs some microseconds on every call.
    The look-up itself costs about 15 us on a torch tensor, so the public
    methods make it once and pass ``xp`` and ``device_`` to the functions below.
    """
    if _NUMPY_IS_AN_ARRAY_API and isinstance(X, np.ndarray):
        return np, None
    xp, is_array_api = get_namespace(X)
    return xp, (device(X) if is_array_api else None)


def _namespace(X, xp=None):
    """``xp`` if given, else the array namespace of ``X`` (see :func:`_namespace_and_device`)."""
    return _namespace_and_device(X)[0] if xp is None else xp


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
    xp = _namespace(X, xp=xp)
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
    xp = _namespace(X, xp=xp)
    scale = xp.sqrt(reference_var + eps) / xp.sqrt(source_var)
    return (X - source_mean) * scale + reference_mean


def _label_codes(y, xp, target_device):
    """Codes ``0..n_labels-1`` of the labels in sorted order, in ``xp`` on ``target_device``.

    The labels stay in their own namespace to be sorted (they may be strings,
    which only numpy holds); only the integer codes move to the rows' namespace.
    """
    labels, codes = _namespace(y).unique_inverse(y)
    if not (isinstance(codes, np.ndarray) and _is_numpy_namespace(xp)):
        codes = move_to(codes, xp=xp, device=target_device)
    return codes, labels.shape[0]


def _class_prototypes(X, y, xp=None, device_=None):
    """Class centroids of the rows, one row per label present (Eq. 3).

    Returns the prototype matrix ``P`` of shape (n_labels, n_features), labels in
    sorted order. numpy sums the rows of all classes in one scatter-add; the array
    API has none, so other namespaces sum them with one product by the one-hot
    membership matrix (a loop over classes with boolean masks, as scikit-learn's
    ``discriminant_analysis._class_means`` does, would wait on a GPU once per
    class for the mask's size).
    """
    if xp is None:
        xp, device_ = _namespace_and_device(X)
    codes, n_labels = _label_codes(y, xp, device_)
    if _is_numpy_namespace(xp):
        counts = np.bincount(codes, minlength=n_labels)
        sums = np.zeros((n_labels, X.shape[1]), dtype=X.dtype)
        np.add.at(sums, codes, X)
        return sums / counts[:, None]
    labels = xp.arange(n_labels, dtype=codes.dtype, device=device_)
    membership = xp.astype(codes[:, None] == labels[None, :], X.dtype)
    return (membership.T @ X) / xp.sum(membership, axis=0)[:, None]


def _add_to_diagonal_of(matrix, value, xp, device_):
    """``matrix + value * I``: in place on numpy, with an identity elsewhere.

    scikit-learn's ``_add_to_diagonal`` writes a non-numpy diagonal element by
    element, one kernel launch each on a GPU; the identity costs one D x D array.
    """
    if _is_numpy_namespace(xp):
        _add_to_diagonal(matrix, value, xp)
        return matrix
    return matrix + value * xp.eye(matrix.shape[0], dtype=matrix.dtype, device=device_)


def _solve_positive_definite(matrix, rhs, xp):
    """``matrix^{-1} rhs`` for a symmetric positive-definite ``matrix``.

    numpy uses LAPACK's Cholesky solver through scipy; the array API standard has
    a general ``linalg.solve`` only, which is exact for this small C x C system too.
    """
    if _is_numpy_namespace(xp):
        return linalg.solve(matrix, rhs, assume_a="pos")
    return xp.linalg.solve(matrix, rhs)


def _geometric_projection(prototypes, alpha, reg, xp=None, device_=None):
    """Closed-form geometric projection ``P_geom`` from class prototypes (Eq. 4-5).

    With centred prototypes ``A = P - mean(P)`` (C x D) and
    ``Sigma_proto = A^T A / C`` (Eq. 4),
    ``P_geom = I + alpha * (Sigma_proto (Sigma_proto + reg I)^{-1} - I)`` (Eq. 5).

    ``Sigma_proto`` has rank at most C - 1, so the D x D inverse is replaced by the
    push-through identity ``A^T A (A^T A + C reg I)^{-1} = A^T (A A^T + C reg I)^{-1} A``:
    one C x C positive-definite solve instead of a D x D one, same matrix.
    """
    if xp is None:
        xp, device_ = _namespace_and_device(prototypes)
    n_prototypes = prototypes.shape[0]
    centred = prototypes - xp.mean(prototypes, axis=0)
    gram = _add_to_diagonal_of(centred @ centred.T, n_prototypes * reg, xp, device_)
    shrinkage = centred.T @ _solve_positive_definite(gram, centred, xp)
    return _add_to_diagonal_of(alpha * shrinkage, 1.0 - alpha, xp, device_)


def _apply_projection(X, projection):
    """Fully aligned rows ``x_aligned = x_vda P_geom^T`` (Eq. 6)."""
    return X @ projection.T


class _SessionAlignerMixin(OneToOneFeatureMixin, TransformerMixin, BaseEstimator):
    """Task-stream protocol shared by the alignment transformers.

    The first learned call is the reference (task 1) and passes unchanged; every
    later call is aligned to it. Subclasses implement ``_learn_first_call``,
    ``_learn_later_call`` (both return the call's aligned rows, in float64, and
    the fitted attributes to set) and ``_align_batch`` for ``inference="batch"``.
    ``fit`` and ``fit_transform`` drop the learned state and learn one call, whose
    alignment is the identity: so ``fit_transform(X)`` equals ``fit(X).transform(X)``.
    """

    _parameter_constraints: dict = {
        "inference": [StrOptions({"identity", "batch"})],
    }

    # The parameters transform reads once fitted, validated there (scikit-learn
    # validates them in fit and a first partial_fit only); a later partial_fit
    # validates them all.
    _TRANSFORM_PARAMS = ("inference",)

    # Read by IncrementalPipeline: a later call's training output is aligned to
    # the task-1 reference the transformer keeps, so the steps after it may keep
    # learning from it at every call.
    _stream_safe = True

    def _reset(self):
        for attribute in [name for name in vars(self) if name.endswith("_")]:
            delattr(self, attribute)

    def _validate_call(self, X, y, first_call, xp):
        requires_y = self.__sklearn_tags__().target_tags.required
        dtype = [xp.float64, xp.float32]
        if requires_y:
            X, y = validate_data(self, X, y, reset=first_call, dtype=dtype)
            check_classification_targets(y)
        else:
            X = validate_data(self, X, reset=first_call, dtype=dtype)
        return X, y

    def _partial_fit_transform(self, X, y, reset=False):
        # Validation sets n_features_in_ / feature_names_in_ before it can fail;
        # restoring the attribute dict keeps a failed call free of side effects.
        with rollback_on_error(self):
            if reset:
                self._reset()
            first_call = not hasattr(self, "n_calls_")
            if not first_call:
                checked_params(self, tuple(self._parameter_constraints), "partial_fit")
                check_same_namespace(X, self, attribute="reference_mean_", method="partial_fit")
            xp, device_ = _namespace_and_device(X)
            X, y = self._validate_call(X, y, first_call, xp)
            X_float = xp.astype(X, _max_precision_float_dtype(xp, device_), copy=False)
            if first_call:
                aligned, fitted = self._learn_first_call(X_float, y)
                fitted["n_calls_"] = 1
            else:
                aligned, fitted = self._learn_later_call(X_float, y)
                fitted["n_calls_"] = self.n_calls_ + 1
        for name, value in fitted.items():
            setattr(self, name, value)
        return xp.astype(aligned, X.dtype, copy=False)

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit(self, X, y=None):
        """Learn one call (one task) of the stream.

        The first call stores the reference (task-1) statistics; a later call is
        aligned to them with its own statistics.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The call's rows.
        y : array-like of shape (n_samples,), default=None
            The call's labels, where the transformer uses them.

        Returns
        -------
        self : object
            The transformer.
        """
        self._partial_fit_transform(X, y)
        return self

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit_transform(self, X, y=None):
        """Learn one call of the stream and return its aligned rows.

        This is the training output: the first call is returned unchanged (it is
        the reference), a later call aligned to the reference.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The call's rows.
        y : array-like of shape (n_samples,), default=None
            The call's labels, where the transformer uses them.

        Returns
        -------
        X_aligned : array of shape (n_samples, n_features)
            The aligned rows, in the input's float dtype, namespace and device.
        """
        aligned = self._partial_fit_transform(X, y)
        return _wrap_data_with_container("transform", aligned, X, self)

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Drop the learned state and learn ``X`` as the reference call.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The reference (task-1) rows.
        y : array-like of shape (n_samples,), default=None
            Their labels, where the transformer uses them.

        Returns
        -------
        self : object
            The transformer.
        """
        self._partial_fit_transform(X, y, reset=True)
        return self

    @_fit_context(prefer_skip_nested_validation=True)
    def fit_transform(self, X, y=None):
        """Drop the learned state, learn ``X`` as the reference call, return it.

        A single call is its own reference, so the output equals the input
        (as float): the same as ``fit(X).transform(X)``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The reference (task-1) rows.
        y : array-like of shape (n_samples,), default=None
            Their labels, where the transformer uses them.

        Returns
        -------
        X_out : array of shape (n_samples, n_features)
            The rows, in the input's float dtype, namespace and device.
        """
        return self._partial_fit_transform(X, y, reset=True)

    def transform(self, X):
        """Transform rows at inference time.

        With ``inference="identity"`` (default; the paper evaluates "without
        adapter inference") the rows pass unchanged. With ``"batch"`` the given
        rows are aligned to the reference with their own statistics, as a
        test-time adaptation.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to transform.

        Returns
        -------
        X_out : array of shape (n_samples, n_features)
            The rows, in the input's float dtype, namespace and device.
        """
        check_is_fitted(self)
        checked_params(self, self._TRANSFORM_PARAMS, "transform")
        check_same_namespace(X, self, attribute="reference_mean_", method="transform")
        xp, device_ = _namespace_and_device(X)
        X = validate_data(self, X, reset=False, dtype=[xp.float64, xp.float32])
        if self.inference == "identity":
            return xp.asarray(X, copy=True)
        aligned = self._align_batch(
            xp.astype(X, _max_precision_float_dtype(xp, device_), copy=False)
        )
        return xp.astype(aligned, X.dtype, copy=False)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64", "float32"]
        return tags


class MomentAligner(_SessionAlignerMixin):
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
        **_SessionAlignerMixin._parameter_constraints,
        "eps": [Interval(Real, 0, None, closed="neither")],
    }
    _TRANSFORM_PARAMS = ("inference", "eps")

    def __init__(self, eps=1e-5, inference="identity"):
        self.eps = eps
        self.inference = inference

    def _learn_first_call(self, X, y):
        xp = _namespace(X)
        mean = xp.mean(X, axis=0)
        fitted = {"reference_mean_": mean, "reference_var_": _population_variance(X, mean, xp)}
        check_finite_moments(xp, *fitted.values())
        return X, fitted

    def _learn_later_call(self, X, y):
        return self._align_batch(X), {}

    def _align_batch(self, X):
        xp = _namespace(X)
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
        xp, device_ = _namespace_and_device(X)
        fitted["geometric_projection_"] = xp.eye(X.shape[1], dtype=X.dtype, device=device_)
        return aligned, fitted

    def _learn_later_call(self, X, y):
        xp, device_ = _namespace_and_device(X)
        source_mean, source_var = _source_moments(X, self.eps, xp=xp)
        x_vda = _moment_align(
            X, source_mean, source_var, self.reference_mean_, self.reference_var_, self.eps, xp=xp
        )
        projection = _geometric_projection(
            _class_prototypes(x_vda, y, xp, device_), self.alpha, self.reg, xp, device_
        )
        return _apply_projection(x_vda, projection), {"geometric_projection_": projection}

    def _align_batch(self, X):
        return _apply_projection(super()._align_batch(X), self.geometric_projection_)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = True
        return tags
