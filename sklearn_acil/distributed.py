"""Analytic learning beyond one machine: sufficient statistics computed by Dask.

The analytic state is additive: one call adds ``eta Z^T diag(w gamma_k) Z`` to each
component's precision ``R_k`` and ``Z^T diag(w gamma_k) Y`` to its cross-correlation
``Q_k`` (paper Eq. 15). These sums split over row chunks, so a cluster can compute
them chunk by chunk and add them up in a tree; the estimator then takes them in ONE
update, the same as one ``partial_fit`` on all the rows in memory.

What a call computes is defined once, in ``sklearn_acil._call_statistics``, for
both ``partial_fit`` and this module; here are only the chunking, the per-chunk
validation and the tree reduction of its passes, each a pass over the chunks:

1. the call's labels, and which of them have rows of positive weight (they grow the
   label set, mark classes learned and give ``C_known`` of Eq. 12);
2. with teacher targets, the call's own teacher (Eq. 7-8): the D x D Gram and the
   D x C_call cross-correlation of the L2-normalized input rows;
3. with unscented targets (Eq. 10), the moments of the teacher's scaled logits over
   all the call's rows (merged across chunks with Chan et al.'s parallel update);
4. the per-component sums themselves, with the teacher's targets and the GMM
   responsibilities row by row, then taken by the estimator with the same
   ``absorb`` step as ``partial_fit``.

:func:`dask_unlearn` makes the same passes over rows learned before and removes
them with the ``remove`` step of ``unlearn``.

Every pass reads ``X`` again, so nothing larger than a chunk is held anywhere; when
``X`` is expensive to compute and fits in the cluster's memory, ``X.persist()`` it
first.

This module imports Dask; the package itself does not import this module, so Dask
stays an optional dependency (``pip install sklearn-acil[distributed]``).
"""

import functools
import operator
from numbers import Integral

import numpy as np
from scipy import sparse
from sklearn.base import clone
from sklearn.random_projection import GaussianRandomProjection, SparseRandomProjection
from sklearn.utils.validation import (
    _check_sample_weight,
    _is_fitted,
    check_array,
    check_is_fitted,
    check_consistent_length,
    validate_data,
)

from ._analytic import AnalyticClassifier, _check_numpy_state
from ._call_statistics import (
    CallModel,
    absorb,
    call_targets,
    check_labels_learned,
    component_rows,
    keeps_feature_statistics,
    logit_moments,
    remove,
    student_rows,
    teacher_sums,
)
from ._mixture import given_partition
from ._state import AnalyticState
from ._targets import l2_rows
from ._utils import check_call_targets, grow_label_set, rollback_on_error

try:
    import dask
    import dask.array as da
except ImportError as error:  # pragma: no cover - depends on the environment
    raise ImportError(
        "sklearn_acil.distributed needs Dask: pip install 'sklearn-acil[distributed]'."
    ) from error

__all__ = ["dask_partial_fit", "dask_unlearn"]

# Random projections are fitted from the shape of X alone (scikit-learn documents
# that "only the shape is used"), so the first call can fit them without the rows.
_SHAPE_FITTED_PROJECTIONS = (GaussianRandomProjection, SparseRandomProjection)


def dask_partial_fit(est, X, y, classes=None, sample_weight=None, *, split_every=8):
    """Learn one call from row-chunked Dask arrays, as ``est.partial_fit`` would.

    The call's sufficient statistics are computed chunk by chunk by Dask (on a
    ``dask.distributed`` cluster when a ``Client`` is active, else on Dask's
    default scheduler), tree-reduced, and taken by ``est`` in one update. The
    result equals ``est.partial_fit(X.compute(), y.compute(), classes,
    sample_weight.compute())`` up to rounding (1e-9 relative on W), with the
    call's own teacher, unscented spread, ``eta`` and responsibilities. Like
    ``partial_fit`` the call is all-or-nothing: if it fails, ``est`` is left
    exactly as it was.

    Parameters
    ----------
    est : AnalyticClassifier
        The estimator to update in place (any preset or variant).
    X : dask.array.Array of shape (n_samples, n_features)
        The call's rows, chunked along rows (column chunks are merged). Chunk
        sizes must be known (see ``dask.array.Array.compute_chunk_sizes``).
    y : dask.array.Array or array-like of shape (n_samples,)
        The call's labels; rechunked to the row chunks of ``X``.
    classes : array-like of shape (n_classes,), default=None
        Labels to declare, as for ``partial_fit``.
    sample_weight : dask.array.Array or array-like of shape (n_samples,), default=None
        Non-negative row weights; rechunked to the row chunks of ``X``.
    split_every : int, default=8
        Fan-in of the tree reduction: how many partial sums one task adds.

    Returns
    -------
    est : AnalyticClassifier
        The updated estimator.

    Raises
    ------
    ValueError
        For the input errors ``partial_fit`` reports, and when the call would be
        the estimator's first and it would fit a GMM partition (``n_components >
        1`` without a given ``partition``) or a projection other than a random
        projection: K-Means (or PCA...) on
        all the call's rows is not a reduction over chunks. Make that first call
        in memory with ``est.partial_fit`` (on the first task, or on a computed
        sample of it), then stream the rest with this function.

    Notes
    -----
    A random projection (``GaussianRandomProjection``, ``SparseRandomProjection``)
    is fitted on the first call from the shape of ``X`` alone, as its ``fit``
    does. With ``n_components=1`` the first call's partition center (the weighted
    mean of the student rows) is reduced with the statistics; with a given
    ``partition`` the first call uses it. The GMM responsibilities of later calls
    use the frozen partition, so any ``n_components`` works once the estimator is
    fitted.

    Every pass over the chunks reads ``X`` anew (2 passes for one-hot targets, 3
    with the teacher, 4 with unscented targets, the first reading only ``y`` and
    ``sample_weight``), which keeps memory at one chunk per worker.

    Examples
    --------
    >>> import dask.array as da
    >>> import numpy as np
    >>> from sklearn_acil import ACILClassifier
    >>> from sklearn_acil.distributed import dask_partial_fit
    >>> rng = np.random.default_rng(0)
    >>> centers = rng.normal(size=(3, 5))
    >>> y = rng.integers(0, 3, size=300)
    >>> X = centers[y] + 0.1 * rng.normal(size=(300, 5))
    >>> clf = dask_partial_fit(ACILClassifier(), da.from_array(X, chunks=70), y)
    >>> in_memory = ACILClassifier().partial_fit(X, y)
    >>> bool(np.allclose(clf.decision_function(X), in_memory.decision_function(X)))
    True
    """
    _check_arguments("dask_partial_fit", est, split_every)
    est._validate_params()
    X, y, sample_weight = _row_chunked(X, y, sample_weight)
    reset = not _is_fitted(est)
    if reset:
        _check_first_call_is_a_reduction(est)
    _update(est, X, y, classes, sample_weight, reset, split_every)
    return est


def dask_unlearn(est, X, y, sample_weight=None, *, split_every=8):
    """Unlearn rows given as row-chunked Dask arrays, as ``est.unlearn`` would.

    The rows' statistics are computed and reduced as in :func:`dask_partial_fit`
    and subtracted from the state in one step; the result equals
    ``est.unlearn(X.compute(), y.compute(), sample_weight.compute())`` up to
    rounding, with the same exactness and the same refusals (see
    :meth:`AnalyticClassifier.unlearn`). All-or-nothing: if it fails, ``est`` is
    left exactly as it was.

    Parameters
    ----------
    est : AnalyticClassifier
        A fitted estimator, updated in place.
    X : dask.array.Array of shape (n_samples, n_features)
        Rows learned before, chunked along rows.
    y : dask.array.Array or array-like of shape (n_samples,)
        Their labels.
    sample_weight : dask.array.Array or array-like of shape (n_samples,), default=None
        The weights to remove (those they were learned with, or less).
    split_every : int, default=8
        Fan-in of the tree reduction.

    Returns
    -------
    est : AnalyticClassifier
        The updated estimator.

    Examples
    --------
    >>> import dask.array as da
    >>> import numpy as np
    >>> from sklearn_acil import ACILClassifier
    >>> from sklearn_acil.distributed import dask_unlearn
    >>> rng = np.random.default_rng(0)
    >>> y = rng.integers(0, 3, size=300)
    >>> X = rng.normal(size=(3, 5))[y] + 0.1 * rng.normal(size=(300, 5))
    >>> clf = ACILClassifier().partial_fit(X, y)
    >>> clf = dask_unlearn(clf, da.from_array(X[y == 2], chunks=40), y[y == 2])
    >>> clf.learned_mask_
    array([ True,  True, False])
    """
    _check_arguments("dask_unlearn", est, split_every)
    check_is_fitted(est)
    est._validate_params()
    X, y, sample_weight = _row_chunked(X, y, sample_weight)
    _update(est, X, y, None, sample_weight, False, split_every, unlearn=True)
    return est


def _check_arguments(function, est, split_every):
    """Raise unless ``est`` is an AnalyticClassifier and ``split_every`` an integer of 2 or more."""
    if not isinstance(est, AnalyticClassifier):
        raise TypeError(f"{function} updates an AnalyticClassifier, got {type(est).__name__}.")
    if not isinstance(split_every, Integral) or split_every < 2:
        raise ValueError(f"split_every must be an integer >= 2, got {split_every!r}.")


def _row_chunked(X, y, sample_weight):
    """``X`` as one column chunk, ``y`` and ``sample_weight`` on its row chunks."""
    if not isinstance(X, da.Array):
        raise TypeError(
            f"X must be a dask array, got {type(X).__name__}; use est.partial_fit for "
            "data in memory."
        )
    if any(np.isnan(size) for size in X.shape):
        raise ValueError(
            "X has unknown chunk sizes; call X.compute_chunk_sizes() first."
        )
    y = da.asarray(y)
    check_consistent_length(X, y, *([] if sample_weight is None else [sample_weight]))
    if y.ndim != 1:
        raise ValueError(f"y should be a 1d array, got an array of shape {y.shape} instead.")
    if X.ndim == 2:
        X = X.rechunk({1: -1})
    row_chunks = X.chunks[0]
    y = y.rechunk((row_chunks,))
    if sample_weight is not None:
        sample_weight = da.asarray(sample_weight)
        if sample_weight.ndim != 1:
            raise ValueError(
                "Sample weights must be 1D array or scalar, got "
                f"{sample_weight.ndim}D array."
            )
        sample_weight = sample_weight.rechunk((row_chunks,))
    return X, y, sample_weight


def _check_first_call_is_a_reduction(est):
    projection = est.projection
    if projection is not None and not isinstance(projection, _SHAPE_FITTED_PROJECTIONS):
        raise ValueError(
            f"dask_partial_fit cannot make the first call of an estimator whose "
            f"projection is a {type(projection).__name__}: fitting it needs the rows in "
            "memory (only random projections are fitted from the shape alone). Make "
            "the first call in memory with est.partial_fit, then use dask_partial_fit."
        )
    if est.n_components > 1 and est.partition is None:
        raise ValueError(
            f"dask_partial_fit cannot make the first call of an estimator with "
            f"n_components={est.n_components}: that call fits the K-Means partition "
            "on all its rows, which is not a reduction over chunks. Make the first "
            "call in memory with est.partial_fit (e.g. on the first task), or pass a "
            "partition fitted on a sample (`partition`), then use dask_partial_fit."
        )


def _update(est, X, y, classes, sample_weight, reset, split_every, unlearn=False):
    """One call, all-or-nothing: reductions of the call's statistics, then one absorb.

    With ``unlearn``, the rows' statistics are removed instead (``remove``). If
    anything fails, ``est`` is left as it was.
    """
    with rollback_on_error(est):
        # sklearn's own checks (dimensions, empty input, n_features_in_) on a
        # one-row stand-in of X; the values are checked chunk by chunk.
        validate_data(est, np.zeros((min(X.shape[0], 1),) + X.shape[1:]), reset=reset)
        _update_state(est, X, y, classes, sample_weight, reset, split_every, unlearn)


def _update_state(est, X, y, classes, sample_weight, reset, split_every, unlearn):
    """The body of :func:`_update`, on rows whose shape ``validate_data`` accepted."""
    n_rows, n_features = X.shape
    reduce = _tree_reducer(_blocks(X, y, sample_weight), split_every)

    labels = reduce(_labels_of_chunk, _unite_labels, read_X=False)
    check_call_targets(labels["all"])
    if labels["positive"].size == 0:
        raise ValueError("Sample weights must contain at least one non-zero number.")
    if not reset:
        # The chunks' sums are numpy: a state on another namespace cannot take them.
        _check_numpy_state(est, "dask_partial_fit" if not unlearn else "dask_unlearn")
    previous = None if reset else est._state_to_continue()
    if unlearn:
        check_labels_learned(previous, labels["all"])
    classes_ = grow_label_set(None if reset else previous.classes, classes, labels["all"])
    positions = np.searchsorted(classes_, labels["positive"])

    if reset:
        projection = None
        if est.projection is not None:
            # Only the shape (and float64 dtype) of X enter a random projection's fit.
            projection = clone(est.projection).fit(
                sparse.csr_matrix((n_rows, n_features), dtype=np.float64)
            )
        width = student_rows(projection, np.zeros((1, n_features))).shape[1]
        if est.partition is not None:
            centers = given_partition(est.partition, est.n_components, width)
        else:
            # A single component gives every row responsibility 1 whatever its
            # center (see _mixture.responsibilities); the real one is reduced below.
            centers = np.zeros((1, width))
    else:
        projection, centers = previous.projection, previous.centers
    model = CallModel.for_call(est, classes_, projection, centers)

    teacher = None
    if model.uses_teacher:
        teacher = model.teacher(positions)
        teacher = teacher.solved(reduce(_teacher_sums_of_chunk, _add, model, teacher))
        if model.unscented_alpha is not None:
            moments = reduce(_logit_moments_of_chunk, _add, teacher)
            teacher = teacher.with_spread(moments, model.unscented_alpha)
    sums = reduce(_component_sums_of_chunk, _add, model, teacher)

    if reset:
        if est.partition is None:
            centers = (sums.row_sum / sums.weight)[np.newaxis, :]
        previous = AnalyticState.initial(
            classes_, projection, centers, est.reg, est.solver, keeps_feature_statistics(est)
        )
    if unlearn:
        est._install_state(remove(previous, model, sums, est.solver))
    else:
        est._install_state(absorb(previous, model, sums, positions, est.solver))


# --- the Dask side: chunk tasks and their tree reduction ---------------------------

def _blocks(X, y, sample_weight):
    """One ``(X, y, sample_weight)`` triple of delayed blocks per row chunk."""
    X_blocks = X.to_delayed().reshape(-1)
    y_blocks = y.to_delayed().reshape(-1)
    w_blocks = (
        [None] * len(y_blocks) if sample_weight is None else sample_weight.to_delayed().reshape(-1)
    )
    return list(zip(X_blocks, y_blocks, w_blocks))


def _tree_reducer(blocks, split_every):
    """``reduce(chunk_fn, combine, *args)``: map over the chunks, tree-combine, compute.

    ``chunk_fn(X_block, y_block, w_block, *args)`` gets ``X_block=None`` when
    ``read_X=False``, so that a pass over the labels does not compute ``X``.
    ``args`` are shipped once per computation (one graph key each), not once per
    chunk task.
    """

    def reduce(chunk_fn, combine, *args, read_X=True):
        shared = [dask.delayed(arg, pure=False) for arg in args]
        parts = [
            dask.delayed(chunk_fn, pure=True)(
                X_block if read_X else None, y_block, w_block, *shared
            )
            for X_block, y_block, w_block in blocks
        ]
        while len(parts) > 1:
            parts = [
                dask.delayed(combine, pure=True)(parts[i : i + split_every])
                for i in range(0, len(parts), split_every)
            ]
        (result,) = dask.compute(parts[0])
        return result

    return reduce


def _add(parts):
    """The sum of a few chunk records (each record type defines its own ``+``)."""
    return functools.reduce(operator.add, parts)


def _validated_labels(y_block, w_block):
    """A chunk's labels and weights, checked as ``partial_fit`` checks the call's."""
    y_block = check_array(
        y_block, ensure_2d=False, dtype=None, ensure_min_samples=0, input_name="y"
    )
    # All-zero weights are legal in one chunk; the call as a whole is checked.
    w_block = _check_sample_weight(
        w_block, y_block, dtype=np.float64, ensure_non_negative=True, allow_all_zero_weights=True
    )
    return y_block, w_block


def _validated_block(X_block, y_block, w_block):
    """One chunk checked as ``partial_fit`` checks the call, X as float64."""
    X_block = check_array(
        X_block, dtype=[np.float64, np.float32], ensure_min_samples=0
    ).astype(np.float64, copy=False)
    return (X_block, *_validated_labels(y_block, w_block))


def _labels_of_chunk(X_block, y_block, w_block):
    """The chunk's labels, and those of its rows of positive weight (``X`` unread)."""
    y_block, w_block = _validated_labels(y_block, w_block)
    return {"all": np.unique(y_block), "positive": np.unique(y_block[w_block > 0])}


def _unite_labels(parts):
    return {
        name: np.unique(np.concatenate([part[name] for part in parts]))
        for name in ("all", "positive")
    }


def _teacher_sums_of_chunk(X_block, y_block, w_block, model, teacher):
    X_block, y_block, w_block = _validated_block(X_block, y_block, w_block)
    return teacher_sums(teacher, l2_rows(X_block), model.label_indices(y_block), w_block)


def _logit_moments_of_chunk(X_block, y_block, w_block, teacher):
    X_block, _, w_block = _validated_block(X_block, y_block, w_block)
    return logit_moments(teacher.scaled_logits(l2_rows(X_block)), w_block)


def _component_sums_of_chunk(X_block, y_block, w_block, model, teacher):
    X_block, y_block, w_block = _validated_block(X_block, y_block, w_block)
    scaled = None if teacher is None else teacher.scaled_logits(l2_rows(X_block))
    y_indices = model.label_indices(y_block)
    targets = call_targets(model, teacher, y_indices, scaled)
    student = model.student_rows(X_block)
    return component_rows(model, student, targets, y_indices, w_block).sums()
