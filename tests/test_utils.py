"""Shared helpers: the growing label set and the per-call target check, fast paths included."""

import numpy as np
import pytest
from sklearn.utils.multiclass import check_classification_targets, unique_labels

from sklearn_acil._utils import check_call_targets, grow_label_set

KNOWN = np.arange(10)
LABEL_CASES = [
    (KNOWN, None, np.array([3, 1, 3])),  # known labels only: the fast path
    (KNOWN, KNOWN.tolist(), np.array([9, 0])),  # the same classes declared again
    (KNOWN, None, np.array([3, 12])),  # a new label
    (KNOWN, np.arange(12), np.array([1])),  # new declared labels
    (KNOWN, None, np.array([True, False])),  # booleans are numbers
    (np.array(["a", "c"]), None, np.array(["c", "a", "c"])),
    (np.array(["a", "c"]), ["a", "c"], np.array(["b"])),
    (None, [2, 0], np.array([1, 0])),  # the first call
]


@pytest.mark.parametrize("known, declared, y", LABEL_CASES)
def test_grow_label_set_equals_unique_labels(known, declared, y):
    parts = [y] + [np.asarray(p) for p in (declared, known) if p is not None]
    assert np.array_equal(grow_label_set(known, declared, y), unique_labels(*parts))


def test_unchanged_label_set_is_returned_as_is():
    assert grow_label_set(KNOWN, None, np.array([4, 2])) is KNOWN


@pytest.mark.parametrize(
    "known, declared, y, message",
    [
        (KNOWN, None, np.array(["3"]), "Mix of label input types"),
        (np.array(["a", "b"]), None, np.array([1]), "Mix of label input types"),
        (KNOWN, [0, 1], np.array([0]), "leaves out"),
    ],
)
def test_grow_label_set_keeps_its_errors(known, declared, y, message):
    with pytest.raises(ValueError, match=message):
        grow_label_set(known, declared, y)


@pytest.mark.parametrize(
    "y",
    [np.array([0, 5, 5]), np.array([True, False]), np.array(["a", "b"]), np.array([1.0, 2.0]), np.array([3], dtype=np.uint8)],
)
def test_check_call_targets_accepts_what_sklearn_accepts(y):
    check_classification_targets(y)
    check_call_targets(y)


@pytest.mark.parametrize("y", [np.array([0.5, 1.0]), np.array([[0.5, 1.0], [1.0, 2.0]]), np.array([1, "a"], dtype=object)])
def test_check_call_targets_rejects_what_sklearn_rejects(y):
    with pytest.raises(ValueError):
        check_classification_targets(y)
    with pytest.raises(ValueError):
        check_call_targets(y)


def test_restore_attributes_rebinds_only_what_differs():
    from types import SimpleNamespace

    from sklearn_acil._utils import restore_attributes

    kept, old, new = object(), object(), object()
    obj = SimpleNamespace(kept=kept, changed=old, removed_by_call=1)
    saved = dict(vars(obj))
    obj.changed = new
    obj.added_by_call = 2
    del obj.removed_by_call
    restore_attributes(obj, saved)
    assert vars(obj) == saved
    assert obj.kept is kept and obj.changed is old
    assert list(vars(obj)) == ["kept", "changed", "removed_by_call"]
