"""The base of the aligners: learn from a stream of ``partial_fit`` calls, align rows.

:class:`_StreamingAligner` writes the verbs once (``partial_fit``,
``partial_fit_transform``, ``fit``, ``fit_transform``, ``transform``): validation,
the array namespace, the all-or-nothing call and the float dtypes. An aligner
says how a call is learned and how rows are aligned at inference.
:class:`_TaskAligner` is the base of the training-time aligners, which align every
call to the first one (task 1).
"""

from sklearn.base import BaseEstimator, OneToOneFeatureMixin, TransformerMixin, _fit_context
from sklearn.utils._array_api import _max_precision_float_dtype, check_same_namespace
from sklearn.utils._param_validation import StrOptions
from sklearn.utils._set_output import _wrap_data_with_container
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from .._array_api import device, input_namespace
from .._utils import rollback_on_error
from .._validation import checked_params


def _as_float(X, xp):
    """The validated rows in float64, or float32 on a device without it (Apple's MPS)."""
    return xp.astype(X, _max_precision_float_dtype(xp, device(X)), copy=False)


class _StreamingAligner(OneToOneFeatureMixin, TransformerMixin, BaseEstimator):
    """Base of the aligners that learn from a stream of calls and align rows.

    Subclasses implement ``_learn_call(X, y, first_call)``, which returns the
    call's training output (float rows, a new array or ``X`` itself) and the
    fitted attributes to set, and ``_align_batch(X)``, the alignment of rows at
    inference; ``_passes_unchanged(X)`` says when ``transform`` returns its rows
    as they are. ``_reference_attribute`` names a fitted array: it marks a
    fitted aligner, and later calls must be in its namespace and on its device.
    ``fit`` and ``fit_transform`` drop the learned state and learn one call.
    """

    _reference_attribute = "reference_mean_"

    # The parameters transform reads once fitted, validated there (scikit-learn
    # validates them in fit and a first partial_fit only).
    _TRANSFORM_PARAMS = ()

    def _later_call_params(self):
        """The parameters a later ``partial_fit`` reads, validated there: all of them."""
        return tuple(self._parameter_constraints)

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
            first_call = not hasattr(self, self._reference_attribute)
            if not first_call:
                checked_params(self, self._later_call_params(), "partial_fit")
                check_same_namespace(
                    X, self, attribute=self._reference_attribute, method="partial_fit"
                )
            xp = input_namespace(X)
            X, y = self._validate_call(X, y, first_call, xp)
            aligned, fitted = self._learn_call(_as_float(X, xp), y, first_call)
        for name, value in fitted.items():
            setattr(self, name, value)
        return xp.astype(aligned, X.dtype, copy=False)

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit(self, X, y=None):
        """Learn one call of the stream.

        The first call sets the reference; a later call updates what the
        aligner learns from the stream (see the class description).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The call's rows.
        y : array-like of shape (n_samples,), default=None
            The call's labels, where the aligner uses them; ignored otherwise.

        Returns
        -------
        self : object
            The aligner.
        """
        self._partial_fit_transform(X, y)
        return self

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit_transform(self, X, y=None):
        """Learn one call of the stream and return its training output.

        This is the output the steps after the aligner learn from in an
        :class:`~sklearn_acil.IncrementalPipeline`.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The call's rows.
        y : array-like of shape (n_samples,), default=None
            The call's labels, where the aligner uses them; ignored otherwise.

        Returns
        -------
        X_out : array of shape (n_samples, n_features)
            The training output, in the input's float dtype, namespace and device.
        """
        aligned = self._partial_fit_transform(X, y)
        return _wrap_data_with_container("transform", aligned, X, self)

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Drop the learned state and learn ``X`` as the first call.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The reference rows.
        y : array-like of shape (n_samples,), default=None
            Their labels, where the aligner uses them; ignored otherwise.

        Returns
        -------
        self : object
            The aligner.
        """
        self._partial_fit_transform(X, y, reset=True)
        return self

    @_fit_context(prefer_skip_nested_validation=True)
    def fit_transform(self, X, y=None):
        """Drop the learned state, learn ``X`` as the first call, return its training output.

        The first call is the reference, so its training output is ``X`` itself
        (as float).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The reference rows.
        y : array-like of shape (n_samples,), default=None
            Their labels, where the aligner uses them; ignored otherwise.

        Returns
        -------
        X_out : array of shape (n_samples, n_features)
            The rows, in the input's float dtype, namespace and device.
        """
        return self._partial_fit_transform(X, y, reset=True)

    def transform(self, X):
        """Transform rows at inference time.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to transform (see the class description for what is done to them).

        Returns
        -------
        X_out : array of shape (n_samples, n_features)
            The rows, in the input's float dtype, namespace and device.

        Raises
        ------
        ValueError
            If the moments the aligner takes of the rows overflow float64
            (entries of about 1e154 or more): rescale the features.
        """
        check_is_fitted(self)
        checked_params(self, self._TRANSFORM_PARAMS, "transform")
        check_same_namespace(X, self, attribute=self._reference_attribute, method="transform")
        xp = input_namespace(X)
        X = validate_data(self, X, reset=False, dtype=[xp.float64, xp.float32])
        if self._passes_unchanged(X):
            return xp.asarray(X, copy=True)
        return xp.astype(self._align_batch(_as_float(X, xp)), X.dtype, copy=False)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64", "float32"]
        return tags


class _TaskAligner(_StreamingAligner):
    """Base of the training-time aligners: every call is aligned to the first (task 1).

    The first learned call is the reference and passes unchanged; every later
    call is aligned to it. Subclasses implement ``_learn_first_call`` and
    ``_learn_later_call`` (both return the call's aligned rows, in float64, and
    the fitted attributes to set) and ``_align_batch`` for ``inference="batch"``.
    A single call is its own reference, so ``fit_transform(X)`` equals
    ``fit(X).transform(X)``.
    """

    _parameter_constraints: dict = {
        "inference": [StrOptions({"identity", "batch"})],
    }

    _TRANSFORM_PARAMS = ("inference",)

    # Read by IncrementalPipeline: a later call's training output is aligned to
    # the task-1 reference the transformer keeps, so the steps after it may keep
    # learning from it at every call.
    _stream_safe = True

    def _learn_call(self, X, y, first_call):
        if first_call:
            aligned, fitted = self._learn_first_call(X, y)
            fitted["n_calls_"] = 1
        else:
            aligned, fitted = self._learn_later_call(X, y)
            fitted["n_calls_"] = self.n_calls_ + 1
        return aligned, fitted

    def _passes_unchanged(self, X):
        # The paper evaluates "without adapter inference": rows pass unchanged
        # unless inference="batch" asks for a test-time adaptation.
        return self.inference == "identity"
