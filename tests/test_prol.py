"""PROL on 1-D features: key isolation across tasks and the three regularizers."""

from functools import partial

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from baselines import PROLClassifier
from baselines.prol import (
    PROLNet,
    class_prototypes,
    cross_correlation_loss,
    key_orthogonality_loss,
    key_similarity_loss,
)

from _check_instances import PROL_SMALL
from _streams import (
    blobs,
    check_pickle_mid_stream_continues_identically,
    check_seeded_runs_are_identical,
)


small = partial(PROLClassifier, **PROL_SMALL)


stream = partial(blobs, n_classes=8, n_features=12, scale=2.0)


def _class_state(net):
    return {
        name: getattr(net, name).detach().clone() for name in ("keys", "scalers", "shifters")
    }


def test_current_keys_move_and_earlier_keys_do_not():
    X, y = stream()
    clf = small()
    clf.partial_fit(X[y < 4], y[y < 4], classes=np.arange(8))
    net = clf.module_
    after_one = _class_state(net)
    generator = [p.detach().clone() for p in (*net.down.parameters(), *net.up.parameters())]
    head = net.head.weight.detach().clone()
    clf.partial_fit(X[y >= 4], y[y >= 4])
    after_two = _class_state(net)
    old, new = slice(0, 4), slice(4, 8)
    for name in after_one:
        assert torch.equal(after_two[name][old], after_one[name][old]), name
    assert (after_two["keys"][new] != after_one["keys"][new]).any(dim=1).all()
    assert torch.equal(net.head.weight[old], head[old])
    # PROL trains its generator on the first task only.
    for before, now in zip(generator, (*net.down.parameters(), *net.up.parameters())):
        assert torch.equal(before, now)


def test_generator_keeps_learning_when_not_frozen():
    X, y = stream()
    clf = small(freeze_generator=False)
    clf.partial_fit(X[y < 4], y[y < 4])
    before = clf.module_.down.weight.detach().clone()
    clf.partial_fit(X[y >= 4], y[y >= 4])
    assert not torch.equal(before, clf.module_.down.weight)


def test_training_matches_current_keys_and_test_time_all_seen_keys():
    X, y = stream()
    clf = small()
    clf.partial_fit(X[y < 4], y[y < 4], classes=np.arange(8))
    clf.partial_fit(X[y >= 4], y[y >= 4])
    net = clf.module_
    # Left as training set it: the current task's classes.
    np.testing.assert_array_equal(net.candidates.numpy(), y_mask(4, 8))
    Xt = torch.as_tensor(X, dtype=torch.float32)
    net.eval()
    with torch.no_grad():
        net.candidates = torch.as_tensor(clf.seen_mask_)
        expected = net(Xt)
        net.candidates = torch.as_tensor(y_mask(4, 8))
        expected = torch.softmax(expected, 1).numpy()
        np.testing.assert_allclose(clf.predict_proba(X), expected, rtol=1e-5)
        # The prompt of a row only ever uses candidate keys.
        only = torch.zeros(8, dtype=torch.bool)
        only[2] = True
        net.candidates = only
        h = F.gelu(net.down(Xt))
        similarity = F.normalize(Xt, dim=1) @ F.normalize(net.keys[2], dim=0)
        by_hand = net.up(similarity[:, None] * (net.scalers[2] * h + net.shifters[2]))
        torch.testing.assert_close(net.prompt(Xt), by_hand)


def y_mask(lo, hi, n=8):
    mask = np.zeros(n, dtype=bool)
    mask[lo:hi] = True
    return mask


def test_similarity_loss_is_zero_when_keys_point_along_their_rows():
    rng = np.random.default_rng(0)
    keys = torch.as_tensor(np.linalg.qr(rng.normal(size=(16, 4)))[0].T, dtype=torch.float64)
    y = torch.tensor([0, 1, 1, 2, 3, 3])
    X = keys[y] * torch.tensor([1.0, 2.0, 0.5, 3.0, 1.0, 4.0], dtype=torch.float64)[:, None]
    assert key_similarity_loss(X, keys, y).item() == pytest.approx(0.0, abs=1e-12)
    # An old key orthogonal to every new key costs nothing; one equal to a new key does.
    orthogonal_old = keys[3:4] * 0 + torch.as_tensor(
        np.linalg.qr(rng.normal(size=(16, 6)))[0][:, 5], dtype=torch.float64
    )
    orthogonal_old = orthogonal_old - (orthogonal_old @ keys.T) @ keys
    assert key_similarity_loss(X, keys, y, orthogonal_old).item() == pytest.approx(0.0, abs=1e-12)
    assert key_similarity_loss(X, keys, y, keys[:1]).item() > 0.1
    # Any other key direction is worse.
    tilted = keys + 0.3 * torch.as_tensor(rng.normal(size=keys.shape))
    assert key_similarity_loss(X, tilted, y).item() > 0.01


def test_orthogonality_loss_is_zero_for_orthogonal_keys_only():
    rng = np.random.default_rng(0)
    q = torch.as_tensor(np.linalg.qr(rng.normal(size=(16, 5)))[0].T)
    scaled = q * torch.tensor([1.0, 3.0, 0.2, 7.0, 1.5], dtype=q.dtype)[:, None]
    assert key_orthogonality_loss(scaled).item() == pytest.approx(0.0, abs=1e-12)
    assert key_orthogonality_loss(q + 0.2 * torch.as_tensor(rng.normal(size=q.shape))).item() > 1e-3


def test_cross_correlation_loss_is_zero_for_unchanged_decorrelated_features():
    rng = np.random.default_rng(0)
    raw = rng.normal(size=(200, 6))
    raw = raw - raw.mean(0)
    # Whitened columns: the raw features' own correlation is the identity.
    raw = torch.as_tensor(np.linalg.qr(raw)[0] * np.sqrt(200))
    assert cross_correlation_loss(raw, raw, eps=0.0).item() == pytest.approx(0.0, abs=1e-10)
    correlated = torch.as_tensor(rng.normal(size=(200, 6)))
    # Without the off-diagonal term any unchanged feature map costs nothing.
    assert cross_correlation_loss(
        correlated, correlated, off_diagonal_weight=0.0, eps=0.0
    ).item() == pytest.approx(0.0, abs=1e-10)
    noise = torch.as_tensor(rng.normal(size=(200, 6)))
    assert cross_correlation_loss(raw, noise).item() > 0.5


def test_cross_correlation_off_diagonal_term_equals_the_explicit_matrix():
    rng = np.random.default_rng(1)
    a, b = (torch.as_tensor(rng.normal(size=(30, 5))) for _ in range(2))
    za = (a - a.mean(0)) / a.std(0, unbiased=False)
    zb = (b - b.mean(0)) / b.std(0, unbiased=False)
    c = za.T @ zb / 30
    off = c - torch.diag(torch.diag(c))
    expected = ((1 - torch.diag(c)) ** 2).mean() + 0.5 * (off**2).sum() / (5 * 4)
    got = cross_correlation_loss(a, b, off_diagonal_weight=0.5, eps=0.0)
    assert got.item() == pytest.approx(expected.item(), rel=1e-10)


def test_new_label_between_known_ones_reindexes_the_class_parameters():
    X, y = stream(n_classes=3)
    labels = np.array([10, 30, 20])[y]
    clf = small()
    clf.partial_fit(X[labels != 20], labels[labels != 20])
    before = _class_state(clf.module_)
    clf.partial_fit(X[labels == 20], labels[labels == 20])
    np.testing.assert_array_equal(clf.classes_, [10, 20, 30])
    after = _class_state(clf.module_)
    for name in before:
        assert torch.equal(after[name][[0, 2]], before[name])
    assert isinstance(clf.module_, PROLNet)


def test_seeded_runs_are_identical():
    X, y = stream()
    check_seeded_runs_are_identical(small, X, y, [y < 4, y >= 4])


def test_pickle_mid_stream_continues_identically():
    X, y = stream()
    check_pickle_mid_stream_continues_identically(
        small, X, y, y < 4, [y >= 4], classes=np.arange(8)
    )


def _digits_stream():
    """sklearn's digits, pixels / 16, 5 tasks of 2 classes; train and test rows."""
    from sklearn.datasets import load_digits
    from sklearn.model_selection import train_test_split

    X, y = load_digits(return_X_y=True)
    return train_test_split(X / 16, y, test_size=0.3, stratify=y, random_state=0)


def _seen_accuracy_after_each_task(clf):
    X_train, X_test, y_train, y_test = _digits_stream()
    accuracies = []
    for task in range(5):
        rows = (y_train >= 2 * task) & (y_train < 2 * task + 2)
        clf.partial_fit(X_train[rows], y_train[rows], classes=np.arange(10))
        seen = y_test < 2 * task + 2
        accuracies.append(clf.score(X_test[seen], y_test[seen]))
    return accuracies


def test_retains_more_than_fine_tuning_on_digits():
    from baselines import FineTuneClassifier

    prol = _seen_accuracy_after_each_task(PROLClassifier(random_state=0))
    fine_tune = _seen_accuracy_after_each_task(FineTuneClassifier(random_state=0))
    # Measured: PROL 1.0, 0.553, 0.429, 0.373, 0.346; Fine-tune 1.0 ... 0.176.
    assert prol[-1] > fine_tune[-1]
    assert prol[-1] > 0.2  # chance on the ten classes is 0.1


def test_prototype_keys_match_rows_to_their_class_where_uniform_keys_do_not():
    X_train, X_test, y_train, y_test = _digits_stream()
    first_train, first_test = y_train < 2, y_test < 2

    def matching_accuracy(key_init):
        clf = PROLClassifier(key_init=key_init, random_state=0)
        clf.partial_fit(X_train[first_train], y_train[first_train], classes=np.arange(10))
        keys = F.normalize(clf.module_.keys[:2].detach(), dim=1)
        rows = F.normalize(torch.as_tensor(X_test[first_test], dtype=torch.float32), dim=1)
        return float(((rows @ keys.T).argmax(1).numpy() == y_test[first_test]).mean())

    # The cause of the collapse: within a task's few dozen Adam steps, keys drawn from
    # uniform(-1, 1) barely move, so the matching that picks the prompt is at chance.
    assert matching_accuracy("prototype") > 0.95
    assert matching_accuracy("uniform") < 0.7


def test_class_prototypes_are_the_mean_directions_of_the_normalized_rows():
    X = torch.tensor([[3.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 2.0]])
    y = torch.tensor([0, 0, 1, 1])
    expected = torch.tensor([[1.0, 1.0], [1.0, 1.0]]) / 2**0.5
    torch.testing.assert_close(class_prototypes(X, y, torch.tensor([0, 1])), expected)
