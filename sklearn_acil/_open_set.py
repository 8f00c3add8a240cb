"""A reject option for any classifier: answer "unknown" when its open-set score is low.

scikit-learn splits a score (``decision_function``) from the decision made on it
(``FixedThresholdClassifier``, ``TunedThresholdClassifierCV``); this module is the
decision for open-set recognition. The score comes from the wrapped estimator: its
``score_samples(X, kind=...)`` (the analytic classifiers), its own ``score_samples``
(a retrieval baseline's similarity to the nearest stored frame), or the largest
probability of ``predict_proba`` or logit of ``decision_function``.
"""

import inspect
from numbers import Real

import numpy as np
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, ClassifierMixin, MetaEstimatorMixin, _fit_context, clone
from sklearn.utils import get_tags
from sklearn.utils._param_validation import HasMethods, Interval
from sklearn.utils.metaestimators import available_if
from sklearn.utils.validation import check_is_fitted

from ._array_api import to_numpy
from ._validation import fitted_attribute
from .metrics import accept_precision_recall


def _estimator_has(method):
    """``available_if`` check: the fitted estimator, else the unfitted one, has ``method``."""

    def check(self):
        return hasattr(self.__dict__.get("estimator_", self.estimator), method)

    return check


def _accepts_kind(method):
    try:
        return "kind" in inspect.signature(method).parameters
    except (TypeError, ValueError):
        return False


def open_set_score(estimator, X, kind):
    """The open-set score of ``kind`` from a fitted ``estimator``: higher is more typical.

    ``kind=None`` is the estimator's own ``score_samples(X)``. A string kind goes to
    ``score_samples(X, kind=kind)`` when the estimator (or a pipeline's final step,
    after the pipeline's transforms) takes one; otherwise ``"max-softmax"`` is the
    largest probability of ``predict_proba``, and ``"max-logit"`` and ``"energy"``
    the largest and the ``logsumexp`` of ``decision_function``'s columns.
    """
    if kind is None:
        if not hasattr(estimator, "score_samples"):
            raise ValueError(
                f"kind=None uses the estimator's own score_samples, and a "
                f"{type(estimator).__name__} has none; name a kind."
            )
        return np.asarray(to_numpy(estimator.score_samples(X)), dtype=np.float64)
    final, rows = estimator, X
    if hasattr(estimator, "steps"):
        final = estimator.steps[-1][1]
        if _accepts_kind(getattr(final, "score_samples", None)):
            rows = estimator[:-1].transform(X)
    if _accepts_kind(getattr(final, "score_samples", None)):
        return np.asarray(to_numpy(final.score_samples(rows, kind=kind)), dtype=np.float64)
    if kind == "max-softmax" and hasattr(estimator, "predict_proba"):
        return np.asarray(to_numpy(estimator.predict_proba(X))).max(axis=1)
    if kind in ("max-logit", "energy") and hasattr(estimator, "decision_function"):
        logits = np.asarray(to_numpy(estimator.decision_function(X)), dtype=np.float64)
        if logits.ndim == 2:
            return logits.max(axis=1) if kind == "max-logit" else logsumexp(logits, axis=1)
    raise ValueError(
        f"A {type(estimator).__name__} gives no score of kind {kind!r}: it has no "
        "score_samples(X, kind=...), and the kind cannot be read from predict_proba "
        "('max-softmax') or a 2-D decision_function ('max-logit', 'energy')."
    )


def _with_unknown(predictions, accepted, unknown_label):
    """``predictions`` where accepted, ``unknown_label`` elsewhere, in a dtype holding both."""
    predictions = np.asarray(predictions)
    unknown_dtype = np.asarray(unknown_label).dtype
    # numpy would promote -1 and string labels to the string "-1": keep each as it is.
    if (predictions.dtype.kind in "US") != (unknown_dtype.kind in "US"):
        dtype = object
    else:
        try:
            dtype = np.result_type(predictions.dtype, unknown_dtype)
        except TypeError:
            dtype = object
    answers = predictions.astype(dtype, copy=True)
    answers[~accepted] = unknown_label
    return answers


class OpenSetClassifier(MetaEstimatorMixin, ClassifierMixin, BaseEstimator):
    """A classifier that answers ``unknown_label`` when its open-set score is low.

    ``fit`` and ``partial_fit`` pass through to the wrapped estimator (so it learns
    as a stream); ``predict`` gives the estimator's answer where the open-set score
    (:meth:`score_samples`) is at least ``threshold``, and ``unknown_label``
    elsewhere: a robot that says "unknown place" instead of closing a false loop.
    :meth:`tune_threshold` sets the threshold on held-out labelled rows to a
    target precision of the accepted answers. ``predict_proba`` and
    ``decision_function`` are the estimator's, unchanged.

    Parameters
    ----------
    estimator : estimator instance
        A classifier, cloned on ``fit`` and on the first ``partial_fit``: an
        analytic classifier (whose ``score_samples`` takes ``kind``), a
        pipeline ending in one, or any classifier with ``predict_proba``,
        ``decision_function`` or a ``score_samples`` of its own.
    kind : str or None, default="max-softmax"
        The open-set score: a kind of
        :meth:`AnalyticClassifier.score_samples <sklearn_acil.AnalyticClassifier.score_samples>`
        (``"max-softmax"``, ``"max-logit"``, ``"energy"``, ``"variance"``,
        ``"mahalanobis"``, ``"relative-mahalanobis"``, ``"cosine"``), or for
        an estimator without one ``"max-softmax"`` (from ``predict_proba``),
        ``"max-logit"`` or ``"energy"`` (from a 2-D ``decision_function``).
        None uses the estimator's own ``score_samples(X)`` (a retrieval
        baseline's similarity to the nearest stored frame).
    threshold : float or None, default=None
        Rows scoring below it get ``unknown_label``. None accepts every answer
        (the estimator's predictions unchanged). :meth:`tune_threshold` sets it.
    unknown_label : object, default=-1
        The answer for a rejected row. Predictions take a dtype that holds it
        and the labels (object for string labels and a number).

    Attributes
    ----------
    estimator_ : estimator instance
        The fitted clone of ``estimator``.
    classes_ : ndarray of shape (n_classes,)
        The estimator's labels (``unknown_label`` is not one of them).
    n_features_in_ : int
        Number of features seen during fit.

    See Also
    --------
    sklearn.model_selection.FixedThresholdClassifier : The same split of score and
        decision, for binary classifiers.
    sklearn.model_selection.TunedThresholdClassifierCV : Tunes a binary decision
        threshold by cross-validation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import ACILClassifier, OpenSetClassifier
    >>> rng = np.random.default_rng(0)
    >>> centers = rng.normal(size=(4, 16))
    >>> y = np.repeat(np.arange(4), 40)
    >>> X = centers[y] + 0.3 * rng.normal(size=(160, 16))
    >>> clf = OpenSetClassifier(ACILClassifier(), kind="mahalanobis")
    >>> clf = clf.partial_fit(X[y < 3][::2], y[y < 3][::2])  # place 3 never visited
    >>> clf = clf.tune_threshold(X[y < 3][1::2], y[y < 3][1::2], target_precision=1.0)
    >>> answers = clf.predict(X)
    >>> float(np.mean(answers[y == 3] == -1)), float(np.mean(answers[y < 3] == y[y < 3]))
    (1.0, 1.0)
    """

    _parameter_constraints = {
        "estimator": [HasMethods(["fit", "predict"])],
        "kind": [str, None],
        "threshold": [Interval(Real, None, None, closed="both"), None],
        "unknown_label": "no_validation",
    }

    def __init__(self, estimator, kind="max-softmax", threshold=None, unknown_label=-1):
        self.estimator = estimator
        self.kind = kind
        self.threshold = threshold
        self.unknown_label = unknown_label

    @_fit_context(prefer_skip_nested_validation=False)
    def fit(self, X, y, **fit_params):
        """Fit a clone of the estimator on all rows (``fit_params`` go to its ``fit``).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training rows.
        y : array-like of shape (n_samples,)
            Labels.
        **fit_params : dict
            Passed to the estimator's ``fit`` (``sample_weight``...).

        Returns
        -------
        self : OpenSetClassifier
            The fitted classifier.
        """
        self.estimator_ = clone(self.estimator).fit(X, y, **fit_params)
        return self

    @available_if(_estimator_has("partial_fit"))
    @_fit_context(prefer_skip_nested_validation=False)
    def partial_fit(self, X, y, classes=None, **params):
        """Learn one call with the estimator's ``partial_fit`` (a clone on the first call).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The call's rows.
        y : array-like of shape (n_samples,)
            Their labels.
        classes : array-like of shape (n_classes,), default=None
            Labels to declare, passed on when given.
        **params : dict
            Other parameters of the estimator's ``partial_fit``.

        Returns
        -------
        self : OpenSetClassifier
            The updated classifier.
        """
        # The estimator's own partial_fit is all-or-nothing (the analytic ones are):
        # a failed first call leaves no estimator_ behind.
        estimator = self.__dict__.get("estimator_")
        if estimator is None:
            estimator = clone(self.estimator)
        if classes is not None:
            params["classes"] = classes
        estimator.partial_fit(X, y, **params)
        self.estimator_ = estimator
        return self

    @property
    def classes_(self):
        return self._fitted().classes_

    @property
    def n_features_in_(self):
        return self._fitted().n_features_in_

    @property
    def feature_names_in_(self):
        return self._fitted().feature_names_in_

    def _fitted(self):
        return fitted_attribute(self, "estimator_")

    def __sklearn_is_fitted__(self):
        return "estimator_" in self.__dict__

    def score_samples(self, X):
        """The open-set score of ``kind`` of each row: higher is more typical.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        scores : ndarray of shape (n_samples,)
            Scores (numpy, float64).
        """
        check_is_fitted(self)
        return open_set_score(self.estimator_, X, self.kind)

    def predict(self, X):
        """The estimator's answer where the score reaches ``threshold``, else ``unknown_label``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to classify.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,)
            Labels, or ``unknown_label`` for the rejected rows. Without a threshold,
            the estimator's predictions themselves.
        """
        check_is_fitted(self)
        predictions = self.estimator_.predict(X)
        if self.threshold is None:
            return predictions
        accepted = self.score_samples(X) >= self.threshold
        return _with_unknown(to_numpy(predictions), accepted, self.unknown_label)

    @available_if(_estimator_has("predict_proba"))
    def predict_proba(self, X):
        """The estimator's class probabilities, unchanged.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        proba : ndarray of shape (n_samples, n_classes)
            Probabilities in the order of ``classes_``.
        """
        check_is_fitted(self)
        return self.estimator_.predict_proba(X)

    @available_if(_estimator_has("predict_log_proba"))
    def predict_log_proba(self, X):
        """The estimator's log-probabilities, unchanged.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        log_proba : ndarray of shape (n_samples, n_classes)
            Log-probabilities in the order of ``classes_``.
        """
        check_is_fitted(self)
        return self.estimator_.predict_log_proba(X)

    @available_if(_estimator_has("decision_function"))
    def decision_function(self, X):
        """The estimator's decision function, unchanged.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        scores : ndarray of shape (n_samples,) or (n_samples, n_classes)
            As the estimator returns them.
        """
        check_is_fitted(self)
        return self.estimator_.decision_function(X)

    def tune_threshold(self, X, y, target_precision=0.95):
        """Set ``threshold`` on held-out labelled rows to a target precision of accepted answers.

        An accepted answer (score at least the threshold) is correct when it is the
        row's label; a row whose label the estimator never learned (an unvisited
        place) has no correct answer, so accepting it is a false positive. Among the
        thresholds whose accepted answers reach ``target_precision``, the one with
        the largest recall (correct accepted answers over the rows that have a
        correct answer) is set, the highest such score on ties. If only accepting
        nothing reaches the target, the threshold is ``inf`` (every row is
        rejected). Like ``TunedThresholdClassifierCV`` with a precision constraint,
        on given rows rather than by cross-validation: tune on rows the estimator
        did not learn, with unvisited places among them if the robot will meet
        some.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Held-out rows.
        y : array-like of shape (n_samples,)
            Their labels; labels the estimator did not learn count as unknown.
        target_precision : float in (0, 1], default=0.95
            The precision the accepted answers must reach on these rows.

        Returns
        -------
        self : OpenSetClassifier
            This classifier, with ``threshold`` set (``set_params``).

        Raises
        ------
        ValueError
            If ``target_precision`` is not in (0, 1], or no row of ``y`` has a
            learned label (recall is then undefined).
        """
        check_is_fitted(self)
        if not (isinstance(target_precision, Real) and 0 < target_precision <= 1):
            raise ValueError(f"target_precision must be a number in (0, 1], got {target_precision!r}.")
        y = np.asarray(to_numpy(y))
        scores = self.score_samples(X)
        correct = np.asarray(to_numpy(self.estimator_.predict(X))) == y
        has_match = np.isin(y, self._learned_classes())
        precision, recall, thresholds = accept_precision_recall(correct & has_match, scores, has_match)
        # The last point (accept nothing) has no threshold.
        meets = np.flatnonzero(precision[:-1] >= target_precision)
        if meets.size == 0:
            threshold = np.inf
        else:
            best = meets[recall[meets] == recall[meets].max()]
            threshold = float(thresholds[best].max())
        return self.set_params(threshold=threshold)

    def _learned_classes(self):
        """The labels the estimator can answer correctly (its learned classes, if it says)."""
        final = self.estimator_
        if hasattr(final, "steps"):
            final = final.steps[-1][1]
        learned = getattr(final, "learned_mask_", None)
        classes = np.asarray(to_numpy(self.classes_))
        return classes if learned is None else classes[np.asarray(learned)]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        inner = get_tags(self.estimator)
        tags.input_tags.sparse = inner.input_tags.sparse
        tags.input_tags.allow_nan = inner.input_tags.allow_nan
        return tags
