"""Small helpers shared by the estimators: all-or-nothing calls and a growing label set."""

import warnings
from contextlib import contextmanager

import numpy as np
from sklearn.utils.multiclass import check_classification_targets, unique_labels


@contextmanager
def rollback_on_error(estimator):
    """Restore ``estimator.__dict__`` if the block raises.

    The estimators never modify their arrays in place (every update builds new
    arrays and assigns them), so a shallow copy of the attribute dict is enough to
    put the estimator back exactly as it was before a failed call.
    """
    saved = dict(estimator.__dict__)
    try:
        yield
    except BaseException:
        restore_attributes(estimator, saved)
        raise


def restore_attributes(obj, saved):
    """Put ``obj``'s attribute dict back to ``saved``, touching only what differs.

    Attributes that still hold their saved object are left alone, changed ones
    are rebound, added ones removed last: a reader in another thread (a
    ``predict`` during a failed ``partial_fit``) never finds the dict emptied,
    only the old or the new binding of each attribute.
    """
    current = vars(obj)
    for name, value in saved.items():
        if name not in current or current[name] is not value:
            current[name] = value
    for name in [name for name in current if name not in saved]:
        del current[name]


def grow_label_set(known, declared, y):
    """The sorted label set after a call: known labels, declared ``classes`` and ``y``.

    The set only grows. A ``classes`` argument that leaves out a label learned
    before is an error; labels of incompatible types (strings and numbers) are
    rejected by :func:`sklearn.utils.multiclass.unique_labels`.

    A streaming call usually brings no new label: when ``classes`` repeats the
    known set (or is None) and every label of ``y`` is known, of the same kind
    (numbers with numbers, strings with strings), the known set is returned as it
    is, without :func:`~sklearn.utils.multiclass.unique_labels`' type checks of
    all three arrays (about 0.4 ms a call).
    """
    if known is not None and _only_known_labels(known, declared, y):
        return known
    parts = [np.asarray(y)]
    if declared is not None:
        declared = np.asarray(declared)
        parts.append(declared)
    if known is not None:
        parts.append(known)
        if declared is not None:
            missing = np.setdiff1d(known, declared)
            if missing.size:
                raise ValueError(
                    "`classes` must contain every label known to the estimator; "
                    f"it leaves out {missing.tolist()}. The label set only grows."
                )
    return unique_labels(*parts)


_NUMBER_KINDS = frozenset("biu")


def _same_label_kind(a, b):
    return (a.dtype.kind in _NUMBER_KINDS and b.dtype.kind in _NUMBER_KINDS) or (
        a.dtype.kind == "U" and b.dtype.kind == "U"
    )


def _only_known_labels(known, declared, y):
    """True when ``classes`` adds nothing to ``known`` and every label of ``y`` is in it."""
    y = np.asarray(y)
    if not _same_label_kind(known, y):
        return False
    if declared is not None:
        declared = np.asarray(declared)
        if not (_same_label_kind(known, declared) and np.array_equal(declared, known)):
            return False
    positions = np.minimum(np.searchsorted(known, y), len(known) - 1)
    return bool(np.all(known[positions] == y))


def check_call_targets(y):
    """:func:`~sklearn.utils.multiclass.check_classification_targets` for one call.

    scikit-learn warns when a target has more distinct labels than half its rows,
    a hint of a regression target. A class-incremental call routinely has that
    shape (a few rows of many new places), so the hint is silenced here; targets
    that are really continuous are still rejected.

    A 1-D array of integers, booleans or strings is always a binary or multiclass
    target, which the check accepts: it is passed without the check's passes over
    the rows (about 0.15 ms a call). Floats and objects get the full check.
    """
    y = np.asarray(y)
    if y.ndim == 1 and y.dtype.kind in "biuU":
        return
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The number of unique classes is greater than 50%")
        check_classification_targets(y)
