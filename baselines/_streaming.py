"""Shared base of the streaming baselines that need no torch: labels, validation, all or nothing.

:class:`StreamingClassifier` does what every class-incremental ``partial_fit`` classifier
of this package needs, so that each method's module holds only its own statistics:

- sklearn validation (``validate_data`` with ``reset`` at the first call, finite float64
  input (or another of the method's ``_dtypes``), ``n_features_in_`` / ``feature_names_in_``, ``_parameter_constraints``);
- a growing label set: ``classes_`` is sorted and holds the labels of ``classes`` (which
  pre-declares labels, at any call) and of every label met; when a new label sorts between
  known ones, the method re-indexes its per-class state with the ``position`` it is given
  (:func:`grow_rows`, :func:`grow_columns`);
- all or nothing: a subclass's :meth:`_update` returns the new state as a dict and the base
  sets it only when the whole call succeeded, so a failed call changes nothing;
- ``fit`` forgets every learned attribute, then makes one ``partial_fit`` call;
- ``predict`` is the arg-max of the method's scores over the learned classes (declared
  labels without a training row are never predicted); ``decision_function`` gives the
  scores, in sklearn's binary convention for two classes.

A subclass defines ``_update(X, codes, position, n_classes)`` and ``_scores(X)`` (or
overrides ``predict``).
"""

import numpy as np
from scipy import sparse
from sklearn.base import BaseEstimator, ClassifierMixin, _fit_context
from sklearn.utils.metaestimators import available_if
from sklearn.utils.multiclass import unique_labels
from sklearn.utils.validation import check_is_fitted, column_or_1d, validate_data

from sklearn_acil._utils import check_call_targets


def grow_rows(array, position, n_rows):
    """``array``'s rows placed at ``position`` in a zero array of ``n_rows`` rows.

    Re-indexes per-class state (rows indexed like ``classes_``) when the label set grew.
    """
    grown = np.zeros((n_rows, *array.shape[1:]), dtype=array.dtype)
    grown[position] = array
    return grown


def grow_columns(array, position, n_columns):
    """``array``'s columns placed at ``position`` in a zero array of ``n_columns`` columns."""
    grown = np.zeros((array.shape[0], n_columns), dtype=array.dtype)
    grown[:, position] = array
    return grown


def class_sums(X, codes, n_classes):
    """Sum of the rows of each class, shape (n_classes, n_features), by a sparse indicator."""
    indicator = sparse.csr_matrix(
        (np.ones(codes.size), (codes, np.arange(codes.size))), shape=(n_classes, codes.size)
    )
    return np.asarray(indicator @ X)


def merge_class_means(means, counts, X, codes):
    """Per-class means after adding the rows ``X`` of classes ``codes``.

    ``means`` (n_classes, n_features) and ``counts`` (n_classes,) are the state before,
    already indexed like the new ``classes_`` (zeros for a new class). Returns the new
    means, the call's own class means (zero for classes absent from it), the call's class
    counts and ``delta = call mean - old mean`` (the term of Chan et al.'s merge).
    """
    batch_counts = np.bincount(codes, minlength=counts.size)
    present = batch_counts > 0
    batch_means = np.zeros_like(means)
    batch_means[present] = (
        class_sums(X, codes, counts.size)[present] / batch_counts[present, None]
    )
    delta = np.where(present[:, None], batch_means - means, 0.0)
    share = np.divide(
        batch_counts, counts + batch_counts, out=np.zeros(counts.size), where=present
    )
    return means + share[:, None] * delta, batch_means, batch_counts, delta


def _has_scores(estimator):
    # Methods that predict by votes (retrieval) have no per-class scores to expose.
    return type(estimator)._scores is not StreamingClassifier._scores


class StreamingClassifier(ClassifierMixin, BaseEstimator):
    """Base of the torch-free streaming classifiers (not an estimator of its own).

    Learned attributes common to all: ``classes_`` (sorted labels), ``class_count_``
    (training rows per class; 0 for a declared label not met yet), ``n_features_in_``
    and, for DataFrame input, ``feature_names_in_``.
    """

    _parameter_constraints: dict = {}
    # The dtypes rows are validated to (the first one unless the input has another).
    _dtypes = np.float64

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = False
        return tags

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Forget everything learned, then learn ``X, y`` as one call.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training rows.
        y : array-like of shape (n_samples,)
            Their labels.

        Returns
        -------
        self : object
            The fitted estimator.
        """
        for name in [key for key in vars(self) if key.endswith("_") and not key.startswith("__")]:
            delattr(self, name)
        return self._partial_fit(X, y, classes=None)

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit(self, X, y, classes=None):
        """Learn ``X, y`` on top of what was learned before.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training rows of this call.
        y : array-like of shape (n_samples,)
            Their labels; labels not seen before extend ``classes_``.
        classes : array-like of shape (n_classes,), default=None
            Labels to declare (at the first call or later); they join ``classes_`` and
            are predicted once a training row of theirs arrives.

        Returns
        -------
        self : object
            The fitted estimator.
        """
        return self._partial_fit(X, y, classes=classes)

    def _partial_fit(self, X, y, classes):
        first_call = not hasattr(self, "classes_")
        X, y = validate_data(self, X, y, reset=first_call, dtype=self._dtypes)
        # A small call of many places would draw sklearn's "regression target?" hint.
        check_call_targets(y)
        old_classes = self.classes_ if not first_call else np.array([], dtype=y.dtype)
        parts = [y] if first_call else [old_classes, y]
        if classes is not None:
            # Not check_classification_targets: a declared label set is all distinct
            # labels, which that check would take for a regression target.
            parts.append(column_or_1d(classes))
        # unique_labels sorts, and rejects a mix of strings and numbers.
        new_classes = unique_labels(*parts)
        position = np.searchsorted(new_classes, old_classes)
        codes = np.searchsorted(new_classes, y)
        count = self._previous_counts(position, new_classes.size)
        count += np.bincount(codes, minlength=new_classes.size)
        state = self._update(X, codes, position, new_classes.size)
        for name, value in state.items():
            setattr(self, name, value)
        self.classes_ = new_classes
        self.class_count_ = count
        return self

    def _update(self, X, codes, position, n_classes):
        """The method's new state after learning ``X`` (labels ``codes`` into the new classes_).

        ``position[j]`` is the new index of the old class ``j``; on the first call
        ``position`` is empty and no state exists yet. Return the new attributes as a
        dict; do not set them (the base sets them when the call succeeded).
        """
        raise NotImplementedError

    def _previous(self, name, position, n_classes, n_features):
        """A per-class state array re-indexed like the new ``classes_`` (zeros at the first call)."""
        if not hasattr(self, name):
            return np.zeros((n_classes, n_features))
        return grow_rows(getattr(self, name), position, n_classes)

    def _previous_counts(self, position, n_classes):
        if not hasattr(self, "class_count_"):
            return np.zeros(n_classes, dtype=np.int64)
        return grow_rows(self.class_count_, position, n_classes)

    def _query_scores(self, X):
        """The (n_samples, n_classes) scores of query rows ``X``, validated here.

        Classes without a training row get ``-inf``: never the arg-max, probability 0.
        """
        scores = self._scores(self._validate_query(X))
        return np.where(self.class_count_ > 0, scores, -np.inf)

    @available_if(_has_scores)
    def decision_function(self, X):
        """Score of each row for each class, higher = more likely; ``-inf`` for classes not learned.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query rows.

        Returns
        -------
        ndarray of shape (n_samples, n_classes), or (n_samples,) for two classes
            The method's per-class scores (its class documentation says which).
            With two classes, sklearn's binary convention: the second class's score
            minus the first's.
        """
        scores = self._query_scores(X)
        if scores.shape[1] == 2:
            return scores[:, 1] - scores[:, 0]
        return scores

    def _scores(self, X):
        """The (n_samples, n_classes) scores of validated rows ``X``, before masking."""
        raise NotImplementedError

    def predict(self, X):
        """The learned class of highest score for each row.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query rows.

        Returns
        -------
        ndarray of shape (n_samples,)
            Predicted labels.
        """
        scores = self._query_scores(X)
        return self.classes_[np.argmax(scores, axis=1)]

    def _validate_query(self, X):
        check_is_fitted(self)
        return validate_data(self, X, reset=False, dtype=self._dtypes)
