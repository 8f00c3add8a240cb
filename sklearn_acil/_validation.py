"""scikit-learn's input and parameter validation, made cheap for a streaming call."""

import operator
import weakref

import numpy as np
from sklearn.utils._param_validation import validate_parameter_constraints
from sklearn.utils.validation import _check_feature_names, _check_n_features, validate_data

# Label dtypes that column_or_1d and check_classification_targets pass as they are:
# booleans, integers and strings (floats and objects need their value checks).
_PLAIN_LABEL_KINDS = frozenset("biuU")


def fast_validate_data(estimator, X, y="no_validation", *, reset, dtype):
    """:func:`~sklearn.utils.validation.validate_data` with ``dtype``, cheaper on plain arrays.

    A streaming call is a small numpy array, and most of
    :func:`~sklearn.utils.validation.check_array`'s cost on it is the dataframe
    detection and, for ``y``, :func:`~sklearn.utils.validation.column_or_1d`
    (measured on the speed page, "Where the core's thresholds come from"). When the
    input is one whose checked form is known to be the input itself, those checks
    are done here directly, and scikit-learn's own ``_check_n_features`` sets or
    checks ``n_features_in_`` (with its error); its feature-names check runs only
    for an estimator fitted with names (a numpy array has none: the check's
    dataframe detection, 20 us, would find nothing). That is when:

    - ``X`` is exactly a :class:`numpy.ndarray` (no subclass such as
      ``np.memmap`` or ``np.matrix``, no dataframe, no sparse matrix), 2-D, of a
      dtype in ``dtype`` (``check_array`` then neither converts nor copies it,
      whatever its memory order or writeability), with at least one row and one
      column, and finite;
    - ``y``, if given, is exactly a 1-D :class:`numpy.ndarray` of booleans,
      integers or strings, as long as ``X``.

    Every other input (lists, dataframes, sparse or array API inputs, NaN or
    infinity, another shape, a column ``y``, float or object labels, mismatched
    lengths) goes through ``validate_data`` unchanged, which raises or warns as
    scikit-learn does.

    Parameters
    ----------
    estimator : estimator instance
        The estimator the input is validated for.
    X : array-like of shape (n_samples, n_features)
        The rows.
    y : array-like of shape (n_samples,), default="no_validation"
        The labels; by default only ``X`` is validated.
    reset : bool
        Whether to set ``n_features_in_`` (first call) or check against it.
    dtype : list of dtypes
        The dtypes accepted as they are, as ``validate_data``'s ``dtype``.

    Returns
    -------
    X or (X, y)
        The validated input, as ``validate_data`` returns it; on the fast path
        ``y`` is returned as given, where ``column_or_1d`` returns a C-ordered
        view or copy of it (the same values).
    """
    no_labels = isinstance(y, str) and y == "no_validation"
    if _is_plain_float_matrix(X, dtype) and (no_labels or _is_plain_label_vector(y, X.shape[0])):
        # A numpy array has no feature names: the names check has nothing to do
        # (and is skipped, with its dataframe detection) unless the estimator was
        # fitted with names, which it then forgets (reset) or warns about.
        if "feature_names_in_" in vars(estimator):
            _check_feature_names(estimator, X, reset=reset)
        _check_n_features(estimator, X, reset=reset)
        return X if no_labels else (X, y)
    return validate_data(estimator, X, y, reset=reset, dtype=dtype)


def _is_plain_float_matrix(X, dtype):
    """True when ``check_array(X, dtype=dtype)`` would return ``X`` itself, unchanged."""
    if not (type(X) is np.ndarray and X.ndim == 2 and X.dtype in dtype and X.size > 0):
        return False
    # check_array's own first pass: the sum is finite only if every entry is (a
    # sum that overflows takes the full check, which then passes).
    with np.errstate(over="ignore"):
        return bool(np.isfinite(np.sum(X)))


def _is_plain_label_vector(y, n_samples):
    """True when ``check_X_y`` would pass ``y`` with its values unchanged and no warning."""
    return (
        type(y) is np.ndarray
        and y.ndim == 1
        and y.dtype.kind in _PLAIN_LABEL_KINDS
        and y.shape[0] == n_samples
    )


# Per estimator and tuple of parameter names, the values last found valid (the
# objects themselves). Weak keys: the memo neither keeps an estimator alive nor
# is part of its state (a prediction must not change the estimator's ``__dict__``,
# and a pickle or a skops file holds only what the estimator holds).
_VALIDATED = weakref.WeakKeyDictionary()


def checked_params(estimator, names, method, attributes=None):
    """The values of the parameters ``names``, checked where they act.

    scikit-learn validates ``_parameter_constraints`` in ``fit`` and in a first
    ``partial_fit`` only; a parameter changed after fitting (``set_params``, or
    an assignment) would otherwise act unchecked in a later ``partial_fit``,
    ``predict`` or ``transform``. The values are checked with scikit-learn's
    :func:`~sklearn.utils._param_validation.validate_parameter_constraints`
    against the estimator's own constraints, which raises
    :class:`~sklearn.utils._param_validation.InvalidParameterError` (a
    ``ValueError``) before the caller has changed anything. A call that finds the
    very objects it checked last for this estimator skips the check: an object
    found valid stays valid, so a stream validates once, then after each change.

    Parameters
    ----------
    estimator : estimator instance
        The estimator whose parameters act.
    names : tuple of str
        The parameters the caller reads.
    method : str
        The caller's name, for the error message.
    attributes : dict, default=None
        The estimator's attributes as the caller read them in one go (a copy of
        its ``__dict__``), so that its parameters and its fitted state come from
        one read; None reads them here.

    Returns
    -------
    params : dict
        The values of ``names``, in that order.
    """
    if attributes is None:
        attributes = vars(estimator).copy()
    values = tuple(map(attributes.__getitem__, names))
    known = _VALIDATED.get(estimator)
    last = None if known is None else known.get(names)
    # Identity, not equality: NaN != NaN, and 1 == True.
    if last is None or not all(map(operator.is_, last, values)):
        validate_parameter_constraints(
            estimator._parameter_constraints,
            dict(zip(names, values)),
            caller_name=f"{type(estimator).__name__}.{method}",
        )
        if known is None:
            known = _VALIDATED.setdefault(estimator, {})
        known[names] = values
    return dict(zip(names, values))


def fitted_attribute(estimator, name, detail=""):
    """The attribute ``name`` that fitting set, read from the instance dict.

    AttributeError when it is not set (``detail`` is appended to the message), so
    that ``hasattr`` on the fitted views built on it is False before fit.
    """
    try:
        return estimator.__dict__[name]
    except KeyError:
        raise AttributeError(f"This {type(estimator).__name__} is not fitted yet{detail}.") from None
