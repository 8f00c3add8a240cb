"""HAT (PureHATNet): gates, compensation, gradient protection, class-incremental inference."""

import math
from functools import partial

import numpy as np
import pytest
import torch

from baselines import HATClassifier
from baselines.hat import (
    HATNet,
    anneal_scale,
    compactness_penalty,
    compensate_embedding_grad,
    protection_factor,
)

from _check_instances import HAT_SMALL
from _streams import (
    blobs,
    check_learns_at_any_input_scale,
    check_pickle_mid_stream_continues_identically,
    check_seeded_runs_are_identical,
)


small = partial(HATClassifier, **HAT_SMALL)


stream = partial(blobs, n_classes=8, n_features=12, scale=2.0)


def test_compensation_matches_hand_computation():
    e = torch.tensor([0.5, -2.0, 0.01, 1.0], dtype=torch.float64)
    q = torch.tensor([1.0, 2.0, -3.0, 0.5], dtype=torch.float64)
    s, s_max = 2.0, 400.0
    expected = [
        s_max * (math.cosh(s * ei) + 1) / (s * (math.cosh(ei) + 1)) * qi
        for ei, qi in zip(e.tolist(), q.tolist())
    ]
    np.testing.assert_allclose(compensate_embedding_grad(q, e, s, s_max), expected, rtol=1e-12)
    # s e = 400 is clamped to 50 inside cosh: the factor stays finite.
    clamped = compensate_embedding_grad(q[3:], e[3:], 400.0, s_max, clamp=50.0)
    hand = s_max * (math.cosh(50.0) + 1) / (400.0 * (math.cosh(1.0) + 1)) * 0.5
    np.testing.assert_allclose(clamped, [hand], rtol=1e-12)
    assert torch.isfinite(compensate_embedding_grad(q, 100 * e, 400.0, s_max).float()).all()


def test_scale_is_annealed_from_one_over_s_max_within_an_epoch():
    s = [anneal_scale(b, 10, 400.0) for b in range(10)]
    assert s[0] == pytest.approx(1 / 400)
    assert all(a < b for a, b in zip(s, s[1:]))
    assert s[-1] == pytest.approx(1 / 400 + (400 - 1 / 400) * 0.9)


def test_protection_factor_is_one_minus_min_of_the_two_masks():
    a_out = torch.tensor([1.0, 0.0, 0.3])
    a_in = torch.tensor([0.2, 1.0])
    w, b = protection_factor(a_out, a_in)
    np.testing.assert_allclose(w, [[0.8, 0.0], [1.0, 1.0], [0.8, 0.7]], rtol=1e-6)
    np.testing.assert_allclose(b, [0.0, 1.0, 0.7], rtol=1e-6)
    w_first, _ = protection_factor(a_out)
    np.testing.assert_allclose(w_first[:, 0], [0.0, 1.0, 0.7], rtol=1e-6)


def test_compactness_penalty_by_hand():
    masks = [torch.tensor([1.0, 0.5, 0.0]), torch.tensor([0.25, 0.25])]
    assert compactness_penalty(masks).item() == pytest.approx(2.0 / 5)
    cumulative = [torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 1.0])]
    # Free units: 2 + 1; used among them: 0.5 + 0.0 + 0.25.
    assert compactness_penalty(masks, cumulative).item() == pytest.approx(0.75 / 3)


def test_masks_approach_zero_or_one_at_s_max():
    X, y = stream()
    clf = small(hidden_units=32, max_epochs=10).partial_fit(X[y < 4], y[y < 4])
    net = clf.module_
    with torch.no_grad():
        hard = torch.cat(net.masks(0, clf.s_max))
        soft = torch.cat(net.masks(0, 1.0 / clf.s_max))
    binary = ((hard < 1e-3) | (hard > 1 - 1e-3)).float().mean().item()
    assert binary > 0.95
    # The same embeddings at s = 1/s_max are nowhere near binary.
    assert ((soft - 0.5).abs() < 0.05).all()
    # Any embedding of magnitude >= 0.05 gives a gate within 1e-8 of 0 or 1.
    e = torch.tensor([0.05, -0.05, 1.0, -6.0], dtype=torch.float64)
    gate = torch.sigmoid(400.0 * e)
    assert (torch.minimum(gate, 1 - gate) < 1e-8).all()


def test_weights_protected_by_task_one_are_bit_identical_after_task_two():
    X, y = stream()
    clf = small(hidden_units=32, max_epochs=8, c=0.1)
    clf.partial_fit(X[y < 4], y[y < 4], classes=np.arange(8))
    net = clf.module_
    before = [(layer.weight.detach().clone(), layer.bias.detach().clone()) for layer in net.layers]
    masks = clf.cumulative_masks_
    factors = [protection_factor(m, masks[i - 1] if i else None) for i, m in enumerate(masks)]

    clf.partial_fit(X[y >= 4], y[y >= 4])
    n_protected = n_changed = 0
    for layer, (w0, b0), (fw, fb) in zip(net.layers, before, factors):
        fw = fw.expand_as(w0)
        protected_w, protected_b = fw == 0, fb == 0
        assert torch.equal(layer.weight[protected_w], w0[protected_w])
        assert torch.equal(layer.bias[protected_b], b0[protected_b])
        n_protected += int(protected_w.sum())
        n_changed += int((layer.weight[~protected_w] != w0[~protected_w]).sum())
    # Not vacuous: task 1 protects some weights and task 2 moves the others.
    assert n_protected > 0 and n_changed > 0


def test_prediction_follows_the_most_confident_task():
    X, y = stream()
    clf = small(hidden_units=32, max_epochs=8)
    for task in range(2):
        rows = (y >= 4 * task) & (y < 4 * (task + 1))
        clf.partial_fit(X[rows], y[rows], classes=np.arange(8))
    net = clf.module_
    clf.module_.eval()
    # The network sees the inputs divided by input_scale_ (scale_inputs=True by default).
    Xt = torch.as_tensor(X / clf.input_scale_, dtype=torch.float32)
    best_conf = np.full(len(X), -np.inf)
    best_class = np.zeros(len(X), dtype=int)
    with torch.no_grad():
        for task in range(2):
            net.task, net.s = task, clf.s_max
            logits = net(Xt)[:, 4 * task : 4 * (task + 1)]
            p = torch.softmax(logits, dim=1).numpy()
            better = p.max(axis=1) > best_conf
            best_conf = np.where(better, p.max(axis=1), best_conf)
            best_class = np.where(better, 4 * task + p.argmax(axis=1), best_class)
    np.testing.assert_array_equal(clf.predict(X), best_class)
    assert clf.score(X, y) > 0.5


def test_one_embedding_per_task_and_old_embeddings_frozen():
    X, y = stream()
    clf = small()
    clf.partial_fit(X[y < 4], y[y < 4])
    e0 = [e.detach().clone() for e in clf.module_.embeddings[0]]
    clf.partial_fit(X[y >= 4], y[y >= 4])
    assert clf.module_.n_tasks == 2 and isinstance(clf.module_, HATNet)
    for old, now in zip(e0, clf.module_.embeddings[0]):
        assert torch.equal(old, now)
    for e in clf.module_.embeddings[1]:
        assert e.abs().max() <= clf.embedding_clamp


def test_seeded_runs_are_identical():
    X, y = stream()
    check_seeded_runs_are_identical(small, X, y, [y < 4, y >= 4])


def test_pickle_mid_stream_continues_identically():
    X, y = stream()
    check_pickle_mid_stream_continues_identically(
        small, X, y, y < 4, [y >= 4], classes=np.arange(8)
    )


def test_input_scaling_lets_the_defaults_learn_at_any_input_scale():
    X, y = stream()
    check_learns_at_any_input_scale(small, X, y, min_score=0.5)
