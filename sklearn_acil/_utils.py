"""Small helpers shared by the estimators and the pipeline: all-or-nothing calls and a growing label set."""

import copy
import dataclasses
import warnings
from contextlib import contextmanager

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.multiclass import check_classification_targets, unique_labels


@contextmanager
def all_or_nothing():
    """Put back every object the block registered if the block raises.

    The block registers each object with the yielded ``save`` before it changes
    it. An object is saved twice: its attribute dict (the objects themselves) and
    a deep copy (by the object's own copy protocol, so a skorch net copies its
    torch modules and optimizer together), because scikit-learn estimators may
    update arrays in place (``SGDClassifier.coef_``). On error each attribute
    gets its own object back if it still equals the copy, else the copy; so an
    object that only rebinds its attributes is restored object for object
    (``joblib.hash`` equal, views included), and the objects themselves stay the
    ones every reference points to. An object that cannot be deep-copied is
    saved by its attribute dict only, and so is one that declares (class
    attribute ``_rebinds_state = True``, the analytic classifiers; or
    ``save(obj, rebinds=True)``) that it never changes an object it holds, only
    rebinds its attributes to new ones: its deep copy (a d x d matrix per
    component, a sizeable part of a small-batch call) would restore nothing
    the dict does not.
    """
    saved = []

    def save(obj, rebinds=None):
        if rebinds is None:
            rebinds = getattr(obj, "_rebinds_state", False) is True
        deep = None
        if not rebinds:
            try:
                deep = vars(copy.deepcopy(obj))
            except Exception:  # not deep-copyable: rebinding objects are still restored
                deep = None
        saved.append((obj, dict(vars(obj)), deep))

    try:
        yield save
    except BaseException:
        for obj, attributes, deep in reversed(saved):
            if deep is not None:
                attributes = {
                    name: deep[name] if name in deep and not _same_state(value, deep[name]) else value
                    for name, value in attributes.items()
                }
            restore_attributes(obj, attributes)
        raise


@contextmanager
def rollback_on_error(estimator):
    """Restore ``estimator``'s attributes if the block raises (:func:`all_or_nothing` of one estimator).

    The estimators never modify their arrays in place (every update builds new
    arrays and assigns them), so their attribute dict is enough to put the
    estimator back exactly as it was before a failed call: no deep copy.
    """
    with all_or_nothing() as save:
        save(estimator, rebinds=True)
        yield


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


def _same_state(value, saved, depth=0):
    """Whether ``value`` still equals ``saved``, its deep copy from before the call.

    Arrays by dtype, shape and content; lists, tuples, dicts, estimators and
    dataclasses (the analytic state record) item by item, a few levels deep;
    anything else by ``==``. When unsure (an object without a meaningful
    ``==``, or deeper than that), the answer is no.
    """
    if isinstance(value, np.ndarray) or isinstance(saved, np.ndarray):
        return (
            type(value) is type(saved)
            and value.dtype == saved.dtype
            and value.shape == saved.shape
            and np.array_equal(value, saved, equal_nan=value.dtype.kind in "fc")
        )
    if type(value) is not type(saved) or depth > 4:
        return False
    if isinstance(value, (list, tuple)):
        return len(value) == len(saved) and all(_same_state(a, b, depth + 1) for a, b in zip(value, saved))
    if isinstance(value, dict):
        return value.keys() == saved.keys() and all(
            _same_state(value[key], saved[key], depth + 1) for key in value
        )
    if isinstance(value, BaseEstimator) or dataclasses.is_dataclass(value):
        return _same_state(vars(value), vars(saved), depth + 1)
    try:
        return bool(value == saved)
    except Exception:  # an == that returns an array or refuses the comparison
        return False


def grow_label_set(known, declared, y):
    """The sorted label set after a call: known labels, declared ``classes`` and ``y``.

    The set only grows. A ``classes`` argument that leaves out a label learned
    before is an error; labels of incompatible types (strings and numbers) are
    rejected by :func:`sklearn.utils.multiclass.unique_labels`.

    A streaming call usually brings no new label: when ``classes`` repeats the
    known set (or is None) and every label of ``y`` is known, of the same kind
    (numbers with numbers, strings with strings), the known set is returned as it
    is, without :func:`~sklearn.utils.multiclass.unique_labels`' type checks of
    all three arrays (a fixed cost on every call).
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
    the rows. Floats and objects get the full check.
    """
    y = np.asarray(y)
    if y.ndim == 1 and y.dtype.kind in "biuU":
        return
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The number of unique classes is greater than 50%")
        check_classification_targets(y)
