"""The replay buffer's bookkeeping: storage types, slots, views, errors, eviction scores by hand."""

import numpy as np
import pytest
from scipy import stats

from baselines import ReplayBuffer
from baselines._buffer import _loss_eviction_score


def test_storage_types_are_fixed_whatever_the_input_types():
    buffer = ReplayBuffer(4, random_state=0)
    slots = buffer.add(np.arange(6.0).reshape(3, 2), [0, 1, 1], logits=np.ones((3, 2)), task=5)
    assert buffer.X.dtype == np.float32 and buffer.logits.dtype == np.float32
    assert buffer.y.dtype == np.int64 and buffer.tasks.dtype == np.int64
    assert buffer.scores.dtype == np.float64 and np.isnan(buffer.scores).all()
    assert slots.dtype == np.int64 and np.array_equal(slots, [0, 1, 2])
    assert np.array_equal(buffer.tasks, [5, 5, 5])
    buffer.remap_classes(np.array([0, 2]), 3)
    assert buffer.logits.dtype == np.float32


def test_views_are_none_before_any_row():
    buffer = ReplayBuffer(3)
    assert len(buffer) == 0 and buffer.n_seen == 0
    assert all(view is None for view in (buffer.X, buffer.y, buffer.logits, buffer.scores, buffer.tasks))


def test_rows_not_kept_get_slot_minus_one():
    buffer = ReplayBuffer(1, random_state=0)
    slots = buffer.add(np.arange(50.0)[:, None], np.zeros(50, dtype=int))
    assert slots[0] == 0
    assert set(slots[1:].tolist()) <= {-1, 0}
    assert np.sum(slots == -1) > 40
    # The row in the single slot is the last one stored there.
    assert buffer.X[0, 0] == np.flatnonzero(slots == 0).max()


def test_get_returns_every_field_of_the_rows():
    buffer = ReplayBuffer(5, random_state=0)
    buffer.add(np.arange(4.0)[:, None], [3, 2, 1, 0], logits=np.eye(4), scores=[0.5, 1.5, 2.5, 3.5], task=2)
    rows = buffer.get([1, 3])
    assert set(rows) == {"index", "X", "y", "logits", "scores", "tasks"}
    np.testing.assert_array_equal(rows["index"], [1, 3])
    np.testing.assert_array_equal(rows["X"][:, 0], [1.0, 3.0])
    np.testing.assert_array_equal(rows["y"], [2, 0])
    np.testing.assert_array_equal(rows["logits"], np.eye(4)[[1, 3]])
    np.testing.assert_array_equal(rows["scores"], [1.5, 3.5])
    np.testing.assert_array_equal(rows["tasks"], [2, 2])
    empty = buffer.get([])
    assert empty["X"].shape == (0, 1) and empty["y"].shape == (0,)


def test_sample_draws_with_the_generator_it_is_given():
    buffer = ReplayBuffer(20, random_state=0)
    buffer.add(np.arange(20.0)[:, None], np.zeros(20, dtype=int))
    own_state = buffer.rng.bit_generator.state
    first = buffer.sample(6, rng=np.random.default_rng(1))["index"]
    second = buffer.sample(6, rng=np.random.default_rng(1))["index"]
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, np.random.default_rng(1).choice(20, size=6, replace=False))
    assert buffer.rng.bit_generator.state == own_state


def test_remap_without_logits_moves_labels_only():
    buffer = ReplayBuffer(4, random_state=0)
    buffer.add(np.zeros((3, 1)), [0, 1, 0])
    buffer.remap_classes([1, 2], 3)
    np.testing.assert_array_equal(buffer.y, [1, 2, 1])
    assert buffer.logits is None


def test_update_scores_by_position():
    buffer = ReplayBuffer(4, random_state=0)
    buffer.add(np.zeros((4, 1)), [0, 1, 2, 3])
    buffer.update_scores([3, 0], [7, 9])
    np.testing.assert_array_equal(buffer.scores[[0, 3]], [9.0, 7.0])
    assert np.isnan(buffer.scores[[1, 2]]).all()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"capacity": 0}, "capacity must be a positive integer"),
        ({"policy": "fifo"}, "policy must be one of"),
        ({"alpha": -1.0}, "alpha must be non-negative"),
    ],
)
def test_bad_parameters_say_what_is_wrong(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReplayBuffer(**kwargs)


def test_smallest_valid_parameters_are_accepted():
    buffer = ReplayBuffer(1, "hybrid", alpha=0.0, random_state=0)
    buffer.add(np.zeros((3, 1)), [0, 1, 2], scores=[1.0, 2.0, 3.0])
    assert len(buffer) == 1 and buffer.alpha == 0.0


def test_logits_must_be_given_always_or_never():
    buffer = ReplayBuffer(3, random_state=0)
    buffer.add(np.zeros((1, 2)), [0])
    with pytest.raises(ValueError, match=r"^Either always or never store logits in one buffer\.$"):
        buffer.add(np.zeros((1, 2)), [0], logits=np.zeros((1, 2)))


def test_loss_eviction_score_by_hand():
    # Min-max scaled -loss: 1 for the lowest loss, 0 for the highest.
    np.testing.assert_allclose(_loss_eviction_score(np.array([1.0, 3.0, 2.0])), [1.0, 0.0, 0.5])
    # An unknown loss counts as the lowest known one.
    np.testing.assert_allclose(_loss_eviction_score(np.array([np.nan, 4.0, 2.0])), [1.0, 0.0, 1.0])
    for flat in (np.full(3, np.nan), np.full(3, 2.0)):
        score = _loss_eviction_score(flat)
        assert score.shape == (3,)
        np.testing.assert_array_equal(score, np.ones(3))


class _RecordingGenerator:
    """Stands in for the buffer's generator and records the eviction probabilities."""

    def choice(self, n, p):
        self.p = p
        return 0


def test_hardest_row_keeps_the_eviction_floor():
    # Two slots, losses 0 and 1: eviction scores (1, 0), plus a floor of
    # 1e-3 * mean score = 5e-4 each (and 1e-12 against all-zero scores), so the
    # hardest row stays evictable.
    buffer = ReplayBuffer(2, "loss_aware", random_state=0)
    buffer.add(np.zeros((2, 1)), [0, 0], scores=[0.0, 1.0])
    buffer.rng = _RecordingGenerator()
    buffer._victim()
    weights = np.array([1.0, 0.0]) + 5e-4 + 1e-12
    np.testing.assert_allclose(buffer.rng.p, weights / weights.sum(), rtol=1e-14)


def test_update_scores_of_no_rows_is_a_no_op():
    buffer = ReplayBuffer(3, random_state=0)
    buffer.add(np.zeros((2, 1)), [0, 1], scores=[1.0, 2.0])
    buffer.update_scores([], [])
    np.testing.assert_array_equal(buffer.scores, [1.0, 2.0])


def test_documented_defaults():
    buffer = ReplayBuffer()
    assert (buffer.capacity, buffer.policy, buffer.alpha) == (5000, "reservoir", 1.0)
    buffer.add(np.zeros((2, 1)), [0, 1])
    np.testing.assert_array_equal(buffer.tasks, [0, 0])


def test_reservoir_eviction_ignores_labels_and_losses():
    # Imbalanced labels and unequal losses would tilt every other policy's victim
    # (hybrid here: about 0.57, 0.29, 0.14); the reservoir's stays uniform.
    buffer = ReplayBuffer(3, "reservoir", random_state=0)
    buffer.add(np.zeros((3, 1)), [0, 0, 1], scores=[0.0, 5.0, 5.0])
    counts = np.bincount([buffer._victim() for _ in range(3000)], minlength=3)
    assert stats.chisquare(counts).pvalue > 1e-4
