"""Faults during a baseline's ``partial_fit``: nothing half-applied, Ctrl-C propagates.

Every baseline is driven through the same faults (SPEC §8): an exception and a
KeyboardInterrupt injected at the second training batch, labels of the wrong type,
and inputs a million times larger than usual. A failed call must leave the learned
state bit-identical (``joblib.hash`` of every learned attribute, torch tensors as
arrays) and the next good call must give what an uninterrupted stream gives.
"""

import contextlib
from functools import partial

import joblib
import numpy as np
import pytest
import torch
from sklearn.base import clone

from baselines import (
    CLEARClassifier,
    CLSLAMClassifier,
    DERClassifier,
    DualLoRAClassifier,
    FineTuneClassifier,
    HATClassifier,
    LwFClassifier,
    PROLClassifier,
)

from _check_instances import (
    CLSLAM_SMALL,
    DUALLORA_SMALL,
    HAT_SMALL,
    NET_SMALL,
    PROL_SMALL,
    REPLAY_SMALL,
)
import _streams

# Two epochs of batches of 32: the second task's 120 rows give 4 batches an epoch.
FAST = dict(max_epochs=2, batch_size=32)

BASELINES = [
    FineTuneClassifier(**{**NET_SMALL, **FAST}),
    LwFClassifier(**{**NET_SMALL, **FAST}),
    CLEARClassifier(**{**REPLAY_SMALL, **FAST}),
    DERClassifier(**{**REPLAY_SMALL, **FAST}),
    HATClassifier(**{**HAT_SMALL, **FAST}),
    CLSLAMClassifier(**{**CLSLAM_SMALL, **FAST, "buffer_size": 50}),
    PROLClassifier(**{**PROL_SMALL, **FAST}),
    DualLoRAClassifier(**{**DUALLORA_SMALL, **FAST}),
]

blobs = partial(_streams.blobs, n_features=8)


def _name(estimator):
    return type(estimator).__name__


def _plain(value):
    """``value`` with torch tensors, modules, optimizers and generators as plain data."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    if isinstance(value, torch.nn.Module):
        attributes = {k: v for k, v in vars(value).items() if not k.startswith("_")}
        return {
            "state": _plain(dict(value.state_dict())),
            "requires_grad": [p.requires_grad for p in value.parameters()],
            "attributes": _plain(attributes),
        }
    if isinstance(value, torch.optim.Optimizer):
        return _plain(value.state_dict())
    if isinstance(value, torch.Generator):
        return value.get_state().numpy()
    if isinstance(value, np.random.Generator):
        return value.bit_generator.state
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "__dict__") and not isinstance(value, type):
        return _plain(vars(value))
    return value


def state_hash(clf, *, with_history=True):
    """``joblib.hash`` of every learned attribute (and skorch's private bookkeeping).

    ``callbacks_`` holds timers; ``with_history=False`` also drops ``history_``, whose
    epoch durations differ between two runs of the same stream.
    """
    skip = {"callbacks_"} | (set() if with_history else {"history_"})
    state = {
        k: v
        for k, v in vars(clf).items()
        if (k.endswith("_") or k.startswith("_")) and k not in skip
    }
    return joblib.hash(_plain(state))


class InjectedFault(RuntimeError):
    pass


@contextlib.contextmanager
def fault_at_batch(clf, exception, batch=2):
    """Raise ``exception`` at the ``batch``-th training step (after earlier steps applied)."""
    cls = type(clf)
    original = cls.train_step_single
    calls = {"n": 0}

    def faulty(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == batch:
            raise exception
        return original(self, *args, **kwargs)

    cls.train_step_single = faulty
    try:
        yield calls
    finally:
        cls.train_step_single = original


def _two_tasks():
    X, y = blobs()
    first, second = y < 3, y >= 3
    return X, (X[first], y[first]), (X[second], y[second])


@pytest.mark.parametrize("fault", [InjectedFault("boom"), KeyboardInterrupt()], ids=repr)
@pytest.mark.parametrize("estimator", BASELINES, ids=_name)
def test_fault_at_second_batch_changes_nothing_and_stream_continues(estimator, fault):
    X, task1, task2 = _two_tasks()
    clf = clone(estimator).partial_fit(*task1)
    # predict_proba leaves the module in eval mode: hash after it.
    proba = clf.predict_proba(X)
    before = state_hash(clf)
    with fault_at_batch(clf, fault) as calls, pytest.raises(type(fault)):
        # The second call grows the head (labels 3-5 were not declared).
        clf.partial_fit(*task2)
    assert calls["n"] == 2
    assert state_hash(clf) == before
    np.testing.assert_array_equal(clf.predict_proba(X), proba)

    clf.partial_fit(*task2)
    reference = clone(estimator).partial_fit(*task1).partial_fit(*task2)
    assert state_hash(clf, with_history=False) == state_hash(reference, with_history=False)
    assert len(clf.history) == len(reference.history)
    np.testing.assert_array_equal(clf.predict_proba(X), reference.predict_proba(X))


@pytest.mark.parametrize("fault", [InjectedFault("boom"), KeyboardInterrupt()], ids=repr)
@pytest.mark.parametrize("estimator", BASELINES, ids=_name)
def test_fault_in_first_call_leaves_estimator_unfitted(estimator, fault):
    X, task1, _ = _two_tasks()
    clf = clone(estimator)
    with fault_at_batch(clf, fault), pytest.raises(type(fault)):
        clf.partial_fit(*task1)
    assert not hasattr(clf, "classes_") and not hasattr(clf, "n_features_in_")
    clf.partial_fit(*task1)
    reference = clone(estimator).partial_fit(*task1)
    np.testing.assert_array_equal(clf.predict_proba(X), reference.predict_proba(X))


@pytest.mark.parametrize("estimator", BASELINES, ids=_name)
def test_string_labels_into_an_int_stream_raise_and_change_nothing(estimator):
    X, (X1, y1), (X2, y2) = _two_tasks()
    clf = clone(estimator).partial_fit(X1, y1, classes=np.arange(6))
    before = state_hash(clf)
    with pytest.raises(ValueError, match="Mix of label input types"):
        clf.partial_fit(X2, y2.astype(str))
    with pytest.raises(ValueError, match="Mix of label input types"):
        clf.partial_fit(X2, y2, classes=np.arange(6).astype(str))
    assert state_hash(clf) == before
    assert clf.classes_.dtype.kind == "i"


@pytest.mark.parametrize("estimator", BASELINES, ids=_name)
def test_int_labels_into_a_string_stream_raise(estimator):
    X, (X1, y1), (X2, y2) = _two_tasks()
    clf = clone(estimator).partial_fit(X1, y1.astype(str))
    before = state_hash(clf)
    with pytest.raises(ValueError, match="Mix of label input types"):
        clf.partial_fit(X2, y2)
    assert state_hash(clf) == before


@pytest.mark.parametrize("estimator", BASELINES, ids=_name)
def test_inputs_scaled_by_1e6_learn_or_raise_never_nan(estimator):
    X, (X1, y1), (X2, y2) = _two_tasks()
    clf = clone(estimator)
    try:
        clf.partial_fit(X1 * 1e6, y1)
        before = state_hash(clf)
        try:
            clf.partial_fit(X2 * 1e6, y2)
        except (ValueError, FloatingPointError):
            assert state_hash(clf) == before
            raise
    except (ValueError, FloatingPointError) as exc:
        assert "scale" in str(exc)
        return
    proba = clf.predict_proba(X * 1e6)
    assert np.isfinite(proba).all()
    assert all(torch.isfinite(p).all() for p in clf.module_.parameters())


SCALED = [est for est in BASELINES if est.get_params()["scale_inputs"]]


@pytest.mark.parametrize("estimator", SCALED, ids=_name)
def test_scaled_baselines_predict_the_same_whatever_the_units(estimator):
    X, (X1, y1), (X2, y2) = _two_tasks()
    unit = clone(estimator).partial_fit(X1, y1).partial_fit(X2, y2)
    large = clone(estimator).partial_fit(X1 * 1e5, y1).partial_fit(X2 * 1e5, y2)
    np.testing.assert_allclose(large.predict_proba(X * 1e5), unit.predict_proba(X), atol=1e-3)
