"""An analytic classifier over hashed sub-classes, each class scored by its best sub-class.

A place seen from several viewpoints, or in several lights, is not one blob in
descriptor space: nearest-neighbour retrieval copes with that by keeping every
frame, a single ridge column per class cannot. Here each class is split into
sub-classes by a fixed random hash of the row's direction (the index of the
largest of ``n_codes`` random projections, drawn from the input width alone),
the sub-classes are learned as classes of one :class:`AnalyticClassifier`, and a
class scores the largest logit of its sub-classes (averaged over a few
independent hash tables). The hash reads one row at a time, so the sub-class
targets, and with them the analytic state, are the same for any split of the
rows into calls.
"""

import copy
from numbers import Integral, Real

import numpy as np
from scipy.special import log_softmax, softmax
from sklearn.base import BaseEstimator, ClassifierMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import _check_sample_weight, check_is_fitted, validate_data

from ._analytic import AnalyticClassifier
from ._utils import check_call_targets, grow_label_set, rollback_on_error

__all__ = ["HashedSubclassClassifier", "center_rows"]


def center_rows(X):
    """Subtract from each row the mean of its own features.

    A row-wise, session-free normalization: it removes an offset shared by all
    the channels of one frame (a brightness-like change of the camera response)
    without any statistic of other rows, so it is the same in training and at
    inference and needs no fitting.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Rows.

    Returns
    -------
    X_centered : ndarray of shape (n_samples, n_features)
        Each row minus its mean.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import center_rows
    >>> center_rows(np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 3.0]]))
    array([[-1.,  0.,  1.],
           [-1., -1.,  2.]])
    """
    X = np.asarray(X, dtype=np.result_type(np.asarray(X).dtype, np.float32))
    return X - X.mean(axis=1, keepdims=True)


def hash_codes(X, directions, n_tables=1):
    """The sub-class code of each row in each table: the index of its largest projection.

    ``directions`` holds ``n_tables`` blocks of ``n_codes`` columns; the code of
    row ``x`` in table ``t`` is ``argmax_j x . r_tj`` over the block's columns.
    The code does not change when a row is multiplied by a positive number, so it
    is the code of the L2-normalized row the analytic classifier learns on.
    Returns an array of shape (n_tables, n_samples).
    """
    projections = (X @ directions).reshape(X.shape[0], n_tables, -1)
    return np.argmax(projections, axis=2).T


def subclass_labels(class_ids, codes, n_codes):
    """Integer sub-class labels ``(class_id * n_tables + table) * n_codes + code``.

    ``codes`` is (n_tables, n_samples); the labels have the same shape and sort
    by class, then table, then code.
    """
    n_tables = codes.shape[0]
    tables = np.arange(n_tables, dtype=np.int64)[:, None]
    return (np.asarray(class_ids, dtype=np.int64)[None, :] * n_tables + tables) * n_codes + codes


def pool_subclasses(logits, sub_labels, n_codes, n_tables, n_ids):
    """Per row and class id, the mean over tables of the largest logit of its sub-classes.

    ``logits`` has one column per learned sub-class, labelled by ``sub_labels``
    (sorted, so the sub-classes of a class and table are contiguous); a class id
    without a learned sub-class in some table gets ``-inf``.
    """
    groups = sub_labels // n_codes  # class_id * n_tables + table
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    best = np.full((logits.shape[0], n_ids * n_tables), -np.inf)
    best[:, groups[starts]] = np.maximum.reduceat(logits, starts, axis=1)
    return best.reshape(logits.shape[0], n_ids, n_tables).mean(axis=2)


class HashedSubclassClassifier(ClassifierMixin, BaseEstimator):
    """Analytic class-incremental classifier over hashed sub-classes.

    Each of ``n_tables`` hash tables gives a row a code, the index of the largest
    of its ``n_codes`` random projections of the row (directions drawn from a
    standard normal, seeded by ``random_state``, on the first call, from the input
    width only); the row's sub-class in a table is its class and that code. The
    sub-classes of all tables are learned as the classes of one
    :class:`AnalyticClassifier` (recursive ridge regression on L2-normalized
    rows, one-hot targets, cosine logits, Eq. 15-17): each row is learned once
    per table, with that table's sub-class as its label, so the tables share one
    precision matrix and each sub-class column is the ridge solution of its own
    table. A class scores, per table, the largest logit of its learned
    sub-classes, averaged over the tables (independent hashes average out the
    luck of one partition). Only the sub-classes that receive rows are added to
    the analytic state, so its width is at most ``n_classes * n_tables *
    n_codes`` columns, whatever the number of rows.

    The ridge regularization follows the data: ``reg = relative_reg * n / d``,
    with ``n`` the learned weight of the rows in the analytic state (``n_tables``
    times their number, without ``sample_weight``) and ``d`` the input width.
    The rows are L2-normalized, so ``n / d`` is the mean eigenvalue of the Gram
    part of R, and ``relative_reg`` the regularization relative to it: the same
    shrinkage whatever the length of the stream, the width of the rows or the
    number of tables. As ``reg`` acts when W is solved,
    not when rows are learned, the rule gives, for any split of the rows into
    calls, the classifier that learned all of them at once.

    Parameters
    ----------
    n_codes : int, default=64
        Number of random directions of each hash table, i.e. of sub-classes a
        class can be split into. 1 (with ``n_tables=1``) gives plain ACIL with
        the regularization rule.
    n_tables : int, default=2
        Number of independent hash tables. The update costs ``n_tables`` Gram
        products of the call's rows.
    relative_reg : float, default=16.0
        Ridge regularization in units of the mean eigenvalue of the Gram part of
        R (``reg = relative_reg * n / d``). Read when W is solved, so that
        ``set_params(relative_reg=...)`` on a fitted classifier applies at once.
    kappa : float, default=16.0
        Logit scale of the cosine logits (Eq. 17).
    random_state : int, RandomState instance or None, default=None
        Seeds the hash directions.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted label set: declared by ``classes`` and grown by new labels.
    learned_mask_ : ndarray of bool of shape (n_classes,)
        Which classes have a learned sub-class. The others get logit 0,
        probability 0, and are never predicted.
    directions_ : ndarray of shape (`n_features_in_`, n_tables * n_codes)
        The hash directions, table after table.
    class_ids_ : ndarray of int64 of shape (n_classes,)
        The id of each class in the sub-class labels (ids are given in the order
        the classes are first declared or seen, so that a new class never
        renames the sub-classes already learned).
    estimator_ : AnalyticClassifier
        The analytic classifier of the sub-classes, whose labels are
        ``(class_id * n_tables + table) * n_codes + code``.
    reg_ : float
        The ``reg`` the rule gives for the rows learned so far.
    coef_ : ndarray of shape (n_classes, `n_features_in_`)
        Only with ``n_codes=1`` (one sub-class per class and table, all tables
        alike): the ridge weights ``W^T`` of the classes at ``reg_``, learned on
        the L2-normalized rows (no projection: their width is the input's), zero
        for a class not learned; read-only. With more codes a class scores the
        largest logit of its sub-classes, which is not one linear map, and reading
        ``coef_`` raises AttributeError (as ``SVC.coef_`` with a non-linear
        kernel); the sub-classes' weights at ``reg_`` are then
        ``copy.copy(estimator_).set_params(reg=reg_).coef_``.
    n_features_in_ : int
        Number of features seen in the first call.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen in the first call, when they are all strings.

    See Also
    --------
    AnalyticClassifier : The analytic classifier of the sub-classes.
    make_place_recognizer : The place-recognition pipeline built on it.

    Notes
    -----
    Memory is that of the analytic state, O(d^2 + d S) for S learned
    sub-classes (at most ``n_classes * n_tables * n_codes``), plus the d x
    ``n_tables * n_codes`` directions; no row is kept. ``merge`` adds the states of two classifiers
    with the same directions. ``unlearn`` and ``dask_partial_fit`` are not
    offered.

    Examples
    --------
    Each class is seen from two opposite sides, which one ridge column per class
    cannot separate:

    >>> import numpy as np
    >>> from sklearn_acil import ACILClassifier, HashedSubclassClassifier
    >>> rng = np.random.default_rng(0)
    >>> y = np.repeat(np.arange(2), 100)
    >>> views = np.array([[1.0, 0, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 0], [0, -1, 0, 0]])
    >>> X = views[2 * y + rng.integers(0, 2, size=200)] + 0.2 * rng.normal(size=(200, 4))
    >>> float(ACILClassifier().fit(X, y).score(X, y))
    0.57
    >>> clf = HashedSubclassClassifier(n_codes=8, random_state=0)
    >>> clf = clf.partial_fit(X[:150], y[:150], classes=[0, 1]).partial_fit(X[150:], y[150:])
    >>> float(clf.score(X, y))
    1.0
    >>> float(clf.reg_) == 16.0 * 2 * 200 / 4  # relative_reg * n_tables * rows / features
    True
    """

    _parameter_constraints: dict = {
        "n_codes": [Interval(Integral, 1, None, closed="left")],
        "n_tables": [Interval(Integral, 1, None, closed="left")],
        "relative_reg": [Interval(Real, 0, None, closed="neither")],
        "kappa": [Interval(Real, 0, None, closed="neither")],
        "random_state": ["random_state"],
    }

    # Read by IncrementalPipeline: a call rebinds the attributes to new objects
    # (the analytic classifier is updated on a copy), never changes one in place,
    # so restoring the attribute dict undoes a failed call without a deep copy.
    _rebinds_state = True

    def __init__(self, n_codes=64, n_tables=2, relative_reg=16.0, kappa=16.0, random_state=None):
        self.n_codes = n_codes
        self.n_tables = n_tables
        self.relative_reg = relative_reg
        self.kappa = kappa
        self.random_state = random_state

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sample_weight=None):
        """Drop all learned state and learn all rows as one call.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training rows.
        y : array-like of shape (n_samples,)
            Labels.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative row weights.

        Returns
        -------
        self : HashedSubclassClassifier
            The fitted classifier.
        """
        return self._partial_fit(X, y, None, sample_weight, reset=True)

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit(self, X, y, classes=None, sample_weight=None):
        """Learn one call (one task, one batch, or a single row).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The call's rows.
        y : array-like of shape (n_samples,)
            The call's labels; a label never seen or declared extends the label set.
        classes : array-like of shape (n_classes,), default=None
            Labels to declare; a later call may add labels but must keep every
            known one.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative row weights.

        Returns
        -------
        self : HashedSubclassClassifier
            The updated classifier.
        """
        return self._partial_fit(X, y, classes, sample_weight, reset=not hasattr(self, "estimator_"))

    def _partial_fit(self, X, y, classes, sample_weight, reset):
        with rollback_on_error(self):
            if reset:
                for name in [name for name in vars(self) if name.endswith("_")]:
                    delattr(self, name)
            X, y = validate_data(self, X, y, reset=reset, dtype=[np.float64, np.float32])
            check_call_targets(y)
            if sample_weight is not None:
                sample_weight = _check_sample_weight(sample_weight, X, ensure_non_negative=True)
            known = None if reset else self.classes_
            classes_ = grow_label_set(known, classes, y)
            class_ids = self._grown_ids(known, classes_)
            if reset:
                rng = check_random_state(self.random_state)
                directions = rng.standard_normal(size=(X.shape[1], self.n_tables * self.n_codes))
                estimator = AnalyticClassifier(reg=1.0, kappa=self.kappa, solver="cholesky")
            else:
                directions = self.directions_
                # A copy: a failed update below must leave the fitted state as it was.
                estimator = copy.copy(self.estimator_)
            codes = hash_codes(X, directions, self.n_tables)
            ids = class_ids[np.searchsorted(classes_, y)]
            labels = subclass_labels(ids, codes, self.n_codes).ravel()
            # Each row once per table: the tables share R (n_tables times the Gram,
            # matched by the rule's n) and each keeps its own sub-class columns.
            rows = np.tile(X, (self.n_tables, 1)) if self.n_tables > 1 else X
            weights = None if sample_weight is None else np.tile(sample_weight, self.n_tables)
            estimator.partial_fit(rows, labels, sample_weight=weights)
            self.directions_ = directions
            self.classes_ = classes_
            self.class_ids_ = class_ids
            self.estimator_ = estimator
        return self

    def _grown_ids(self, known, classes_):
        """Class ids over the new label set: the known classes keep theirs."""
        if known is None:
            return np.arange(len(classes_), dtype=np.int64)
        if len(known) == len(classes_):
            return self.class_ids_
        ids = np.full(len(classes_), -1, dtype=np.int64)
        ids[np.searchsorted(classes_, known)] = self.class_ids_
        new = ids < 0
        ids[new] = self.class_ids_.max() + 1 + np.arange(new.sum())
        return ids

    @property
    def reg_(self):
        check_is_fitted(self)
        n_rows = float(np.sum(self.estimator_.class_count_))
        return self.relative_reg * max(n_rows, 1.0) / self.n_features_in_

    @property
    def learned_mask_(self):
        check_is_fitted(self)
        learned_ids = np.unique(self._learned_sub_labels() // (self.n_codes * self.n_tables))
        return np.isin(self.class_ids_, learned_ids)

    @property
    def coef_(self):
        check_is_fitted(self)
        if self.n_codes != 1:
            # AttributeError, as SVC's coef_ with a non-linear kernel: hasattr is False.
            raise AttributeError(
                f"coef_ is only available with n_codes=1: with n_codes={self.n_codes} a class "
                "scores the largest logit of its sub-classes, which is not one linear map."
            )
        # One sub-class per class and table, and every table learns the same columns:
        # the class's row is its table-0 sub-class, (class_id * n_tables + 0) * 1 + 0.
        estimator = self._solved_estimator()
        sub_labels = self.class_ids_ * self.n_tables
        learned = np.isin(sub_labels, estimator.classes_)
        coef = np.zeros((len(self.classes_), self.n_features_in_))
        coef[learned] = estimator.coef_[np.searchsorted(estimator.classes_, sub_labels[learned])]
        coef.setflags(write=False)
        return coef

    def _learned_sub_labels(self):
        inner = self.estimator_
        return inner.classes_[inner.learned_mask_]

    def _solved_estimator(self):
        """The sub-class classifier at the rule's ``reg`` (a view if it differs; never changed)."""
        estimator = self.estimator_
        reg = self.reg_
        if estimator.reg == reg:
            return estimator
        view = copy.copy(estimator)
        view.reg = reg
        return view

    def _pooled_logits(self, X):
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=[np.float64, np.float32])
        estimator = self._solved_estimator()
        sub_logits = estimator.decision_function(X)
        learned = estimator.learned_mask_
        if sub_logits.ndim == 1:  # two sub-classes: sklearn's binary convention
            sub_logits = np.column_stack([np.zeros_like(sub_logits), sub_logits])
        pooled = pool_subclasses(
            sub_logits[:, learned],
            estimator.classes_[learned],
            self.n_codes,
            self.n_tables,
            self.class_ids_.max() + 1,
        )
        return pooled[:, self.class_ids_]

    def decision_function(self, X):
        """Per class, the mean over tables of its best sub-class's cosine logit; 0 if unlearned.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        scores : ndarray of shape (n_samples, n_classes) or (n_samples,)
            Logits. In the two-class case, ``logit_1 - logit_0``; if only one of
            the two classes is learned, +inf or -inf toward it.
        """
        logits = self._pooled_logits(X)
        if len(self.classes_) == 2:
            return logits[:, 1] - logits[:, 0]
        logits[:, ~self.learned_mask_] = 0.0
        return logits

    def predict(self, X):
        """Label of the largest pooled logit among learned classes.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to classify.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,)
            Predicted labels (never a class that is not learned).
        """
        logits = self._pooled_logits(X)
        return self.classes_[np.argmax(logits, axis=1)]

    def predict_proba(self, X):
        """Softmax of the pooled logits over learned classes; 0 for the others.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        proba : ndarray of shape (n_samples, n_classes)
            Class probabilities in the order of ``classes_``.
        """
        logits = self._pooled_logits(X)
        return softmax(logits, axis=1)

    def predict_log_proba(self, X):
        """Logarithm of :meth:`predict_proba` (-inf for classes not learned).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        log_proba : ndarray of shape (n_samples, n_classes)
            Log-probabilities in the order of ``classes_``.
        """
        logits = self._pooled_logits(X)
        return log_softmax(logits, axis=1)

    def merge(self, other):
        """Absorb the state of ``other``, a classifier that learned other rows.

        The result is the classifier that learned both row sets (the analytic
        state is additive). Both must have the same parameters, the same hash
        directions (the same ``random_state`` and input width) and the same label
        set with the same class ids: declare every class with ``classes`` on the
        first call of each.

        Parameters
        ----------
        other : HashedSubclassClassifier
            A fitted classifier.

        Returns
        -------
        self : HashedSubclassClassifier
            This classifier, updated in place.
        """
        check_is_fitted(self)
        check_is_fitted(other)
        same = (
            self.get_params() == other.get_params()
            and np.array_equal(self.directions_, other.directions_)
            and np.array_equal(self.classes_, other.classes_)
            and np.array_equal(self.class_ids_, other.class_ids_)
        )
        if not same:
            raise ValueError(
                "merge needs two classifiers with the same parameters, hash directions "
                "and label set: build both with the same random_state and declare every "
                "class with `classes` on the first call of each."
            )
        self.estimator_ = copy.copy(self.estimator_).merge(other.estimator_)
        return self

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = False
        return tags

    def _expected_failed_checks(self):
        """scikit-learn common checks this classifier fails by design, ``{check: reason}``.

        Read by ``tests/test_common.py`` and ``python -m benchmarks conformance``.
        """
        if self.n_codes == 1:
            return {}
        return {
            "check_classifiers_train": (
                "the check's 3 blobs have 2 features: L2-normalized, a row is an angle, "
                "and the hash cuts each blob into angular sectors scored by their own "
                "few-row sub-class columns, which at the default n_codes stays below "
                "the 0.83 training accuracy asked (n_codes=1, one column per class, "
                "passes); the "
                "sub-classes are meant for descriptors of hundreds of features"
            )
        }
