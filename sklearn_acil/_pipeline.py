"""A scikit-learn Pipeline whose ``partial_fit`` streams one call through every step.

scikit-learn's own :class:`~sklearn.pipeline.Pipeline` has no ``partial_fit``
(scikit-learn issue 15749). This subclass adds it the way imbalanced-learn's
pipeline adds ``fit_resample``: a new verb, its own metadata routes, and the
ordinary ``fit`` / ``predict`` / ``score`` left as they are.
"""

from sklearn.base import _fit_context
from sklearn.pipeline import Pipeline, _final_estimator_has, _name_estimators
from sklearn.utils import Bunch
from sklearn.utils.metadata_routing import (
    MetadataRouter,
    MethodMapping,
    _routing_enabled,
    process_routing,
)
from sklearn.utils.metaestimators import available_if

from ._utils import all_or_nothing

__all__ = ["IncrementalPipeline", "make_incremental_pipeline"]

# The verbs ``partial_fit`` routes to, per kind of intermediate step.
_STEP_CALLEES = ("partial_fit", "fit", "transform")


def _is_fitted(estimator):
    """Whether ``estimator`` has learned anything, by scikit-learn's convention.

    ``check_is_fitted`` treats a stateless estimator (``requires_fit=False``, e.g.
    ``Normalizer``) as always fitted, but such a step still needs one ``fit`` to
    record ``n_features_in_`` for the pipeline's feature names, so the rule is
    applied here without that shortcut.
    """
    if hasattr(estimator, "__sklearn_is_fitted__"):
        return estimator.__sklearn_is_fitted__()
    return any(name.endswith("_") and not name.startswith("__") for name in vars(estimator))


def _is_stream_safe(step):
    """Whether a step declares that it may keep learning in a stream.

    A step is stream-safe when its training output for a later call is defined
    against a reference it keeps (the project's aligners: task 1, or all training
    rows for ``SessionAligner``), so that what the later steps learned from its
    earlier output stays consistent. It declares so with the class attribute
    ``_stream_safe = True``.
    """
    return getattr(step, "_stream_safe", False) is True


def _can_update(step):
    return hasattr(step, "partial_fit_transform") or hasattr(step, "partial_fit")


def _partial_fit_transform_one(step, X, y, params):
    """Learn one call in an intermediate step and return its output.

    ``partial_fit_transform`` if the step has it (its training output may differ
    from ``transform``, as for the alignment transformers), else ``partial_fit``
    then ``transform``, else ``fit`` once (a stateless or fit-once step such as
    ``Normalizer`` or ``GaussianRandomProjection``) then ``transform``.
    """
    if hasattr(step, "partial_fit_transform"):
        return step.partial_fit_transform(X, y, **params.partial_fit, **params.transform)
    if hasattr(step, "partial_fit"):
        step.partial_fit(X, y, **params.partial_fit)
    elif not _is_fitted(step):
        step.fit(X, y, **params.fit)
    return step.transform(X, **params.transform)


class IncrementalPipeline(Pipeline):
    """Pipeline with a ``partial_fit`` that streams each call through every step.

    ``partial_fit(X, y, classes=None, **params)`` learns each intermediate step
    on the first call (until the step is fitted) and afterwards only transforms
    with it, so that its output keeps the meaning the final step's accumulated
    state was learned on. A step that declares itself stream-safe (the
    project's aligners: ``MomentAligner``, ``AnalyticDomainAdapter``,
    ``DisentangledDomainAdapter``, ``SessionAligner``) or that is named in
    ``update_steps`` keeps learning at every call. A step learns by what it
    offers: ``partial_fit_transform`` (the alignment transformers, whose
    training output is aligned), else ``partial_fit`` then ``transform``, else
    ``fit`` then ``transform``. The final step gets ``partial_fit``, with
    ``classes`` when given. A call is all-or-nothing: if any step raises, every
    step is put back as it was before the call. Everything else (``fit``,
    ``predict``, ``score``, ``transform``...) is the ordinary
    :class:`~sklearn.pipeline.Pipeline`.

    Parameters
    ----------
    steps : list of tuples
        ``(name, estimator)`` pairs, as for :class:`~sklearn.pipeline.Pipeline`.
        The final estimator must have ``partial_fit`` for ``partial_fit`` to be
        available.
    memory : str or object with the joblib.Memory interface, default=None
        Passed to :class:`~sklearn.pipeline.Pipeline` (used by ``fit`` only:
        ``partial_fit`` updates the steps in place and never caches them).
    transform_input : list of str, default=None
        Passed to :class:`~sklearn.pipeline.Pipeline` (used by ``fit`` only).
    verbose : bool, default=False
        Passed to :class:`~sklearn.pipeline.Pipeline`.
    update_steps : list of str, default=None
        Names of intermediate steps that ``partial_fit`` keeps updating at every
        call (by their ``partial_fit``), although they are not stream-safe, e.g.
        a :class:`~sklearn.preprocessing.StandardScaler`. This breaks exactness:
        the final step's state from earlier calls was learned on the step's
        earlier output, which no longer matches what it outputs now, so the
        result is no longer the joint solution on any fixed representation.
        ``None`` (default): only stream-safe steps keep learning.

    Attributes
    ----------
    named_steps : :class:`~sklearn.utils.Bunch`
        Access to the steps by name.
    classes_ : ndarray of shape (n_classes,)
        The classes of the final estimator, when it is a classifier.
    n_features_in_ : int
        Number of features seen by the first step.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen by the first step, when they are all strings.

    See Also
    --------
    make_incremental_pipeline : Build one without naming the steps.
    sklearn.pipeline.Pipeline : The parent class.

    Notes
    -----
    Why steps are frozen: the analytic classifiers accumulate exact statistics
    of every call's features. A step updated later (a ``StandardScaler`` whose
    mean and scale move with each task) changes what "the same feature" means
    between calls, and the accumulated statistics stop describing any single
    representation. A step is stream-safe if its class sets
    ``_stream_safe = True``: its later training output is defined against a
    reference it keeps, so the earlier output stays valid.

    A call that raises in any step (bad input, a bad ``sample_weight`` for the
    final step...) leaves every step as it was before the call. The steps a call
    reaches are deep-copied before they learn (the price of scikit-learn steps
    that update arrays in place), and put back from the copies on error.

    Per-call parameters reach the steps as for ``Pipeline.fit``: without metadata
    routing as ``step__param`` (given to whichever learning method the step gets),
    and with ``sklearn.set_config(enable_metadata_routing=True)`` through each
    step's requests (``set_partial_fit_request``, ``set_fit_request`` for a
    fit-once step, ``set_transform_request``), resolved by ``process_routing``.
    A frozen step only transforms, so after its first call it receives only its
    ``transform`` parameters.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn.linear_model import SGDClassifier
    >>> from sklearn.preprocessing import Normalizer
    >>> from sklearn_acil import MomentAligner, make_incremental_pipeline
    >>> rng = np.random.default_rng(0)
    >>> pipe = make_incremental_pipeline(
    ...     MomentAligner(), Normalizer(), SGDClassifier(random_state=0)
    ... )
    >>> for task in range(3):
    ...     y = rng.integers(2 * task, 2 * task + 2, size=50)
    ...     X = rng.normal(size=(50, 4)) + y[:, None]
    ...     pipe = pipe.partial_fit(X, y, classes=np.arange(6))
    >>> pipe.predict(X).shape
    (50,)

    A ``StandardScaler`` is fitted on the first call only, unless opted in:

    >>> from sklearn.preprocessing import StandardScaler
    >>> pipe = make_incremental_pipeline(StandardScaler(), SGDClassifier(random_state=0))
    >>> pipe = pipe.partial_fit(X, y, classes=np.arange(6)).partial_fit(X + 5, y)
    >>> int(pipe[0].n_samples_seen_)
    50
    >>> pipe = pipe.set_params(update_steps=["standardscaler"]).partial_fit(X + 5, y)
    >>> int(pipe[0].n_samples_seen_)
    100
    """

    _parameter_constraints: dict = {
        **Pipeline._parameter_constraints,
        "update_steps": [list, tuple, None],
    }

    def __init__(
        self, steps, *, transform_input=None, memory=None, verbose=False, update_steps=None
    ):
        super().__init__(
            steps, transform_input=transform_input, memory=memory, verbose=verbose
        )
        self.update_steps = update_steps

    @available_if(_final_estimator_has("partial_fit"))
    @_fit_context(
        # estimators in Pipeline.steps are not validated yet
        prefer_skip_nested_validation=False
    )
    def partial_fit(self, X, y=None, classes=None, **params):
        """Learn one call (one task) in every step, in order.

        Parameters
        ----------
        X : iterable
            The call's rows; must fulfil the input requirements of the first step.
        y : iterable, default=None
            The call's targets.
        classes : array-like of shape (n_classes,), default=None
            Forwarded to the final step's ``partial_fit``, which declares the
            label set with it (as a classifier's own ``partial_fit`` does).
        **params : dict of str -> object
            Without metadata routing: ``step__param`` pairs, each given to the
            learning method that step gets. With metadata routing: metadata
            requested by the steps.

        Returns
        -------
        self : object
            The pipeline.
        """
        routed_params = self._check_partial_fit_params(params)
        self.steps = list(self.steps)
        self._validate_steps()
        updated = self._check_update_steps()
        # Each step is saved before it learns: with a deep copy (a scikit-learn step
        # may update its arrays in place), or by its attribute dict alone for the
        # analytic classifiers, which only rebind theirs (_rebinds_state).
        with all_or_nothing() as save:
            Xt = X
            for _, name, step in self._iter(with_final=False, filter_passthrough=True):
                if name in updated or _is_stream_safe(step) or not _is_fitted(step):
                    save(step)
                    Xt = _partial_fit_transform_one(step, Xt, y, routed_params[name])
                else:
                    Xt = step.transform(Xt, **routed_params[name].transform)
            final_name, final_step = self.steps[-1]
            if final_step is not None and final_step != "passthrough":
                final_params = dict(routed_params[final_name].partial_fit)
                if classes is not None:
                    final_params["classes"] = classes
                save(final_step)
                final_step.partial_fit(Xt, y, **final_params)
        return self

    def _check_update_steps(self):
        """The names in ``update_steps``, checked against the steps, as a set."""
        if self.update_steps is None:
            return set()
        intermediate = dict(self.steps[:-1])
        for name in self.update_steps:
            if name == self.steps[-1][0]:
                raise ValueError(
                    f"update_steps names the final step {name!r}, which partial_fit "
                    "always updates; list intermediate steps only."
                )
            if name not in intermediate:
                raise ValueError(
                    f"update_steps names {name!r}, which is no step of the pipeline; "
                    f"its intermediate steps are {sorted(intermediate)}."
                )
            step = intermediate[name]
            if step is not None and step != "passthrough" and not _can_update(step):
                raise ValueError(
                    f"update_steps names {name!r}, but {type(step).__name__} has no "
                    "partial_fit to update it with."
                )
        return set(self.update_steps)

    def _check_partial_fit_params(self, params):
        if _routing_enabled():
            return process_routing(self, "partial_fit", **params)
        routed = Bunch(
            **{
                name: Bunch(**{callee: {} for callee in _STEP_CALLEES})
                for name, step in self.steps
                if step is not None and step != "passthrough"
            }
        )
        for key, value in params.items():
            if "__" not in key:
                raise ValueError(
                    f"{type(self).__name__}.partial_fit does not accept the {key} "
                    "parameter. You can pass parameters to specific steps of your "
                    "pipeline using the stepname__parameter format, e.g. "
                    f"`{type(self).__name__}.partial_fit(X, y, "
                    "sgdclassifier__sample_weight=sample_weight)`."
                )
            name, param = key.split("__", 1)
            if name not in routed:
                raise ValueError(
                    f"{key!r} names no step of the pipeline; its steps are "
                    f"{sorted(routed)}."
                )
            # Without routing a parameter goes to the step's learning method,
            # whichever of partial_fit / fit the step gets (as Pipeline.fit does).
            routed[name].partial_fit[param] = value
            routed[name].fit[param] = value
        return routed

    def get_metadata_routing(self):
        """Get metadata routing of this object.

        The routes of :class:`~sklearn.pipeline.Pipeline`, plus those of
        ``partial_fit``: an intermediate step with ``partial_fit`` (or
        ``partial_fit_transform``) gets its ``partial_fit`` and ``transform``
        requests, a fit-once step its ``fit`` and ``transform`` requests, and the
        final step its ``partial_fit`` requests.

        Returns
        -------
        routing : MetadataRouter
            A :class:`~sklearn.utils.metadata_routing.MetadataRouter` encapsulating
            routing information.
        """
        parent_routes = dict(super().get_metadata_routing())
        router = MetadataRouter(owner=self)
        steps = list(self._iter(with_final=False, filter_passthrough=True))
        final_name, final_step = self.steps[-1]
        if final_step is not None and final_step != "passthrough":
            steps.append((len(self.steps) - 1, final_name, final_step))
        for idx, name, step in steps:
            mapping = MethodMapping()
            for pair in parent_routes[name].mapping:
                mapping.add(caller=pair.caller, callee=pair.callee)
            if idx == len(self.steps) - 1:
                mapping.add(caller="partial_fit", callee="partial_fit")
            else:
                learner = "partial_fit" if _can_update(step) else "fit"
                mapping.add(caller="partial_fit", callee=learner).add(
                    caller="partial_fit", callee="transform"
                )
            router.add(method_mapping=mapping, **{name: step})
        return router


def make_incremental_pipeline(
    *steps, memory=None, transform_input=None, verbose=False, update_steps=None
):
    """Construct an :class:`IncrementalPipeline` from the given estimators.

    The steps are named after their classes, lower-cased, as
    :func:`~sklearn.pipeline.make_pipeline` does.

    Parameters
    ----------
    *steps : list of estimators
        The steps, the last one with ``partial_fit`` for streaming.
    memory : str or object with the joblib.Memory interface, default=None
        Passed to the pipeline (used by ``fit`` only).
    transform_input : list of str, default=None
        Passed to the pipeline (used by ``fit`` only).
    verbose : bool, default=False
        Passed to the pipeline.
    update_steps : list of str, default=None
        Intermediate steps (by their generated names) that ``partial_fit`` keeps
        updating although they are not stream-safe; breaks exactness (see
        :class:`IncrementalPipeline`).

    Returns
    -------
    pipeline : IncrementalPipeline
        The pipeline.

    Examples
    --------
    >>> from sklearn.linear_model import SGDClassifier
    >>> from sklearn.preprocessing import Normalizer
    >>> from sklearn_acil import AnalyticDomainAdapter, make_incremental_pipeline
    >>> make_incremental_pipeline(AnalyticDomainAdapter(), Normalizer(), SGDClassifier())
    IncrementalPipeline(steps=[('analyticdomainadapter', AnalyticDomainAdapter()),
                               ('normalizer', Normalizer()),
                               ('sgdclassifier', SGDClassifier())])
    """
    return IncrementalPipeline(
        _name_estimators(steps),
        memory=memory,
        transform_input=transform_input,
        verbose=verbose,
        update_steps=update_steps,
    )
