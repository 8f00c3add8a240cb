"""The shared skorch base of the neural baselines: label encoding, masked head, task protocol."""

from functools import partial

import numpy as np
import pytest
import torch

from baselines import BaseContinualClassifier
from baselines._base import grow_linear, masked_cross_entropy

import _streams
from _check_instances import NET_SMALL


# A configuration fast enough for sklearn's checks (a few hundred rows).
small = partial(BaseContinualClassifier, **NET_SMALL)


blobs = partial(_streams.blobs, n_features=8)


def test_masked_classes_are_never_predicted():
    X, y = blobs()
    first = y < 2
    clf = small().partial_fit(X[first], y[first], classes=np.arange(6))
    assert clf.predict_proba(X).shape == (len(X), 6)
    assert set(clf.predict(X)) <= {0, 1}
    np.testing.assert_array_equal(clf.predict_proba(X)[:, 2:], 0.0)
    np.testing.assert_allclose(clf.predict_proba(X).sum(axis=1), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(clf.seen_mask_, [1, 1, 0, 0, 0, 0])


def test_declared_classes_fix_the_head_and_predict_returns_labels():
    X, y = blobs()
    labels = np.array(["north", "east", "south", "west", "up", "down"])[y]
    clf = small()
    clf.partial_fit(X[y < 3], labels[y < 3], classes=np.unique(labels))
    # skorch would have set classes_ to this call's labels and predicted indices.
    np.testing.assert_array_equal(clf.classes_, np.unique(labels))
    assert clf.module_.head.out_features == 6
    clf.partial_fit(X[y >= 3], labels[y >= 3])
    np.testing.assert_array_equal(clf.classes_, np.unique(labels))
    assert clf.predict(X).dtype == labels.dtype
    assert set(clf.predict(X)) <= set(labels)
    assert clf.n_tasks_ == 2 and clf.n_samples_seen_ == len(y)


def test_a_new_label_grows_the_head_in_sorted_order():
    X, y = blobs(n_classes=3)
    labels = np.array([10, 20, 15])[y]
    clf = small()
    clf.partial_fit(X[labels != 15], labels[labels != 15])
    before = clf.predict_logits(torch.as_tensor(X[:5], dtype=torch.float32))
    clf.partial_fit(X[labels == 15], labels[labels == 15])
    np.testing.assert_array_equal(clf.classes_, [10, 15, 20])
    assert clf.module_.head.out_features == 3
    np.testing.assert_array_equal(clf.seen_mask_, [True, True, True])
    assert set(clf.predict(X)) <= {10, 15, 20}
    assert before.shape == (5, 2)


def test_grow_linear_moves_old_rows_to_their_new_positions():
    torch.manual_seed(0)
    layer = torch.nn.Linear(4, 2)
    wider = grow_linear(layer, torch.tensor([0, 2]), 3)
    x = torch.randn(5, 4)
    np.testing.assert_allclose(
        wider(x)[:, [0, 2]].detach(), layer(x).detach(), rtol=1e-6
    )


def test_later_classes_may_not_drop_a_known_label_and_state_is_unchanged():
    X, y = blobs()
    clf = small().partial_fit(X[y < 3], y[y < 3])
    state = {k: v.clone() for k, v in clf.module_.state_dict().items()}
    with pytest.raises(ValueError, match="drops labels"):
        clf.partial_fit(X[y >= 3], y[y >= 3], classes=[3, 4, 5])
    with pytest.raises(ValueError, match="features"):
        clf.partial_fit(X[:, :4], y)
    with pytest.raises(ValueError, match="NaN"):
        clf.partial_fit(np.full_like(X, np.nan), y)
    np.testing.assert_array_equal(clf.classes_, [0, 1, 2])
    assert clf.n_tasks_ == 1
    for k, v in clf.module_.state_dict().items():
        assert torch.equal(v, state[k])


def test_failed_first_call_leaves_estimator_unfitted():
    X, y = blobs()
    clf = small()
    with pytest.raises(ValueError):
        clf.partial_fit(X, y.astype(float) + 0.5)
    assert not hasattr(clf, "n_features_in_")
    assert not hasattr(clf, "classes_")


def test_ce_scope_task_gives_no_gradient_to_other_logits():
    X, y = blobs()
    clf = small(ce_scope="task").partial_fit(X[y < 2], y[y < 2], classes=np.arange(6))
    clf.partial_fit(X[(y >= 2) & (y < 4)], y[(y >= 2) & (y < 4)])
    logits = torch.randn(8, 6, requires_grad=True)
    target = torch.tensor([2, 3] * 4)
    clf.new_task_loss(logits, target).backward()
    assert torch.all(logits.grad[:, [0, 1, 4, 5]] == 0)
    assert torch.any(logits.grad[:, [2, 3]] != 0)
    clf.set_params(ce_scope="seen")
    logits.grad = None
    clf.new_task_loss(logits, target).backward()
    assert torch.any(logits.grad[:, [0, 1]] != 0)
    assert torch.all(logits.grad[:, [4, 5]] == 0)


def test_masked_cross_entropy_equals_cross_entropy_over_the_kept_columns():
    logits = torch.randn(6, 5)
    target = torch.tensor([0, 2, 2, 0, 3, 3])
    mask = torch.tensor([True, False, True, True, False])
    expected = torch.nn.functional.cross_entropy(
        logits[:, mask], torch.tensor([0, 1, 1, 0, 2, 2])
    )
    torch.testing.assert_close(masked_cross_entropy(logits, target, mask), expected)


def test_seeded_deterministic_and_leaves_global_torch_rng_alone():
    X, y = blobs()
    torch.manual_seed(123)
    rng_state = torch.get_rng_state()
    a = small(random_state=4, dropout=0.3).fit(X, y).predict_proba(X)
    assert torch.equal(torch.get_rng_state(), rng_state)
    b = small(random_state=4, dropout=0.3).fit(X, y).predict_proba(X)
    c = small(random_state=5, dropout=0.3).fit(X, y).predict_proba(X)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_float32_inside_whatever_the_input_dtype():
    X, y = blobs()
    p64 = small().fit(X.astype(np.float64), y)
    p32 = small().fit(X.astype(np.float32), y)
    assert all(p.dtype == torch.float32 for p in p64.module_.parameters())
    np.testing.assert_array_equal(p64.predict_proba(X), p32.predict_proba(X))


def test_fit_drops_all_state_and_learns_one_task():
    X, y = blobs()
    clf = small()
    clf.partial_fit(X[y < 3], y[y < 3]).partial_fit(X[y >= 3], y[y >= 3])
    clf.fit(X[y >= 4], y[y >= 4])
    np.testing.assert_array_equal(clf.classes_, [4, 5])
    assert clf.n_tasks_ == 1
    fresh = small().fit(X[y >= 4], y[y >= 4])
    np.testing.assert_array_equal(clf.predict_proba(X), fresh.predict_proba(X))


def test_max_epochs_per_task():
    X, y = blobs()
    clf = small(max_epochs=3)
    clf.partial_fit(X[y < 3], y[y < 3])
    assert len(clf.history) == 3
    clf.partial_fit(X[y >= 3], y[y >= 3])
    assert len(clf.history) == 6


def test_pickle_mid_stream_continues_identically():
    X, y = blobs()
    _streams.check_pickle_mid_stream_continues_identically(
        partial(small, dropout=0.2), X, y, y < 3, [y >= 3], classes=np.arange(6)
    )


def test_hooks_run_around_each_task_with_the_masks_set():
    calls = []

    class Recorder(BaseContinualClassifier):
        def begin_task(self, X, y):
            calls.append(("begin", len(self.history), self.old_mask_.sum(), self.seen_mask_.sum()))

        def end_task(self, X, y):
            calls.append(("end", len(self.history), int(y.max())))

    X, y = blobs()
    clf = Recorder(hidden_units=8, max_epochs=2, random_state=0)
    clf.partial_fit(X[y < 3], y[y < 3], classes=np.arange(6))
    clf.partial_fit(X[y >= 3], y[y >= 3])
    assert calls == [("begin", 0, 0, 3), ("end", 2, 2), ("begin", 2, 3, 6), ("end", 4, 5)]


def test_warm_start_fit_learns_one_more_task():
    X, y = blobs()
    clf = small(warm_start=True)
    clf.fit(X[y < 3], y[y < 3]).fit(X[y >= 3], y[y >= 3])
    assert clf.n_tasks_ == 2
    np.testing.assert_array_equal(clf.classes_, np.arange(6))


def test_make_buffer_streams_are_seeded_and_independent():
    X, y = blobs()
    clf = small().fit(X, y)
    first, again, other = clf.make_buffer(10), clf.make_buffer(10), clf.make_buffer(10, stream=1)
    draws = [b.rng.integers(10**9, size=4).tolist() for b in (first, again, other)]
    assert draws[0] == draws[1] != draws[2]


def test_scale_inputs_divides_by_the_first_calls_rms_and_ignores_units():
    X, y = blobs()
    a = small(scale_inputs=True).partial_fit(X[y < 3], y[y < 3]).partial_fit(X[y >= 3], y[y >= 3])
    assert a.input_scale_ == pytest.approx(np.sqrt(np.mean(X[y < 3] ** 2)))
    b = small(scale_inputs=True).partial_fit(X[y < 3] * 1e7, y[y < 3])
    b.partial_fit(X[y >= 3] * 1e7, y[y >= 3])
    np.testing.assert_allclose(a.predict_proba(X), b.predict_proba(X * 1e7), atol=1e-5)
    assert small().fit(X, y).input_scale_ == 1.0


def test_a_callback_stopping_between_epochs_still_ends_the_task():
    from skorch.callbacks import Callback

    class StopAfterFirstEpoch(Callback):
        # skorch's EarlyStopping stops training this way, between epochs.
        def on_epoch_end(self, net, **kwargs):
            raise KeyboardInterrupt

    X, y = blobs()
    clf = small(max_epochs=4, callbacks=[StopAfterFirstEpoch()])
    clf.partial_fit(X[y < 3], y[y < 3])
    assert len(clf.history) == 1 and clf.n_tasks_ == 1
    assert not hasattr(clf, "_interrupt")
