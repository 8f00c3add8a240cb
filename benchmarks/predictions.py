"""How a fitted run is queried: its own predictions, one head's, or under a test-time alignment mode.

A `Method` turns its rows and test-time modes into these views (`Method.evaluations`);
the place-recognition table queries the same views for candidates. None of them
changes the fitted estimator: each evaluation of a run sees it as it was trained.
"""

import copy

__all__ = ["predict", "predict_head", "session_aligned", "under_test_time", "with_params"]


def predict(estimator, X):
    """The fitted estimator's own predictions: the view of a run with a single head."""
    return estimator.predict(X)


def session_aligned(aligner, mode, X):
    """``X`` aligned by ``aligner`` in ``mode``, leaving the fitted aligner as it is.

    A shallow copy shares the fitted reference moments; only the copy's ``mode``
    changes, so the other evaluations of the same run see the aligner unchanged.
    """
    return copy.copy(aligner).set_params(mode=mode).transform(X)


def under_test_time(mode, predictor):
    """Evaluate a pipeline whose first step is a ``SessionAligner`` under one test-time mode.

    ``predictor(estimator, X) -> y_pred`` queries the rest of the pipeline.
    ``"none"`` gives the session's rows to it unchanged, as if the aligner were not
    there; the other modes align them first.
    """

    def evaluate(pipeline, X):
        aligner, rest = pipeline[0], pipeline[1:]
        return predictor(rest, X if mode == "none" else session_aligned(aligner, mode, X))

    return evaluate


def with_params(estimator, params):
    """A view of a fitted estimator with other parameters, sharing every fitted attribute.

    The estimator is not changed: the view is a shallow copy (a pipeline's view has
    its own ``steps`` list whose last step is the view of the final estimator). The
    copy is made from ``__dict__`` rather than ``copy.copy``, which for a skorch net
    goes through its pickling hooks and copies the torch modules.
    """
    if hasattr(estimator, "steps"):
        view = copy.copy(estimator)
        name, final = estimator.steps[-1]
        view.steps = [*estimator.steps[:-1], (name, with_params(final, params))]
        return view
    unknown = sorted(set(params) - set(estimator.get_params(deep=False)))
    if unknown:
        raise ValueError(f"{type(estimator).__name__} has no parameters {unknown}.")
    view = object.__new__(type(estimator))
    view.__dict__.update(estimator.__dict__)
    for key, value in params.items():
        setattr(view, key, value)
    return view


def predict_head(estimator, X, params):
    """Predictions of one head of a fitted run: ``estimator`` seen with ``params`` (not changed).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn.linear_model import SGDClassifier
    >>> X, y = np.arange(8.0).reshape(-1, 1), np.array([0, 0, 0, 0, 1, 1, 1, 1])
    >>> clf = SGDClassifier(random_state=0).fit(X, y)
    >>> predict_head(clf, X, {"verbose": 1}).shape, clf.verbose
    ((8,), 0)
    """
    return with_params(estimator, params).predict(X)
