"""The place-recognition metrics against hand-computed values."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.metrics import average_precision_score, precision_recall_curve

from sklearn_acil.metrics import (
    accept_average_precision,
    accept_precision_recall,
    localization_error,
    place_centroids,
    recall_at_n,
    recall_at_precision,
)

# Four queries on a line, three ranked candidates each (radius 25):
# - query 0: first candidate at distance 5 (hit from n=1);
# - query 1: first at 30, second exactly at 25 (hit from n=2: the boundary counts);
# - query 2: only the third candidate, at 24, is within (hit from n=3);
# - query 3: nothing within 25 (never a hit, still in the denominator).
QUERIES = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0], [300.0, 0.0]])
CANDIDATES = np.array(
    [
        [[5.0, 0.0], [60.0, 0.0], [0.0, 0.0]],
        [[130.0, 0.0], [100.0, 25.0], [100.0, 0.0]],
        [[260.0, 0.0], [150.0, 0.0], [224.0, 0.0]],
        [[0.0, 0.0], [330.0, 0.0], [300.0, 40.0]],
    ]
)


def test_recall_at_n_counts_the_first_n_candidates_within_the_radius():
    assert recall_at_n(QUERIES, CANDIDATES, n=(1, 2, 3), radius=25) == {
        1: 0.25,
        2: 0.5,
        3: 0.75,
    }


def test_recall_at_n_a_candidate_exactly_at_the_radius_is_a_hit():
    assert recall_at_n(QUERIES, CANDIDATES, n=2, radius=25)[2] == 0.5
    assert recall_at_n(QUERIES, CANDIDATES, n=2, radius=24.999)[2] == 0.25


def test_recall_at_n_larger_than_the_candidates_counts_all_of_them():
    assert recall_at_n(QUERIES, CANDIDATES, n=(3, 20), radius=25) == {3: 0.75, 20: 0.75}


def test_recall_at_n_an_int_gives_one_key_and_the_default_four():
    assert recall_at_n(QUERIES, CANDIDATES, n=1) == {1: 0.25}
    assert list(recall_at_n(QUERIES, CANDIDATES)) == [1, 5, 10, 20]


def test_recall_at_n_in_three_dimensions_and_without_candidates():
    queries = np.zeros((2, 3))
    candidates = np.array([[[1.0, 2.0, 2.0]], [[0.0, 0.0, 4.0]]])  # distances 3 and 4
    assert recall_at_n(queries, candidates, n=1, radius=3.0) == {1: 0.5}
    assert recall_at_n(queries, np.zeros((2, 0, 3)), n=(1, 5)) == {1: 0.0, 5: 0.0}


@pytest.mark.parametrize(
    "candidates",
    [CANDIDATES[:3], CANDIDATES[..., :1], CANDIDATES[:, 0, :]],
    ids=["fewer queries", "other dimension", "two-dimensional"],
)
def test_recall_at_n_rejects_shapes_that_do_not_match(candidates):
    with pytest.raises(ValueError, match="candidate_positions must have shape"):
        recall_at_n(QUERIES, candidates)


@pytest.mark.parametrize("n", [0, (1, 0), (1, 2.5), ()])
def test_recall_at_n_rejects_cut_offs_that_are_not_positive_integers(n):
    with pytest.raises(ValueError, match="n"):
        recall_at_n(QUERIES, CANDIDATES, n=n)


def test_recall_at_n_rejects_a_negative_radius_and_non_finite_positions():
    with pytest.raises(ValueError, match="radius"):
        recall_at_n(QUERIES, CANDIDATES, radius=-1.0)
    bad = CANDIDATES.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        recall_at_n(QUERIES, bad)


def test_localization_error_is_the_euclidean_distance_per_query():
    errors = localization_error(QUERIES[:3], CANDIDATES[:3, 0])
    assert_allclose(errors, [5.0, 30.0, 60.0])
    assert errors.shape == (3,)


def test_localization_error_rejects_shapes_that_differ():
    with pytest.raises(ValueError, match="shape of query_positions"):
        localization_error(QUERIES, QUERIES[:2])
    with pytest.raises(ValueError, match="2D array"):
        localization_error(QUERIES[:, 0], QUERIES[:, 0])


# Six queries sorted by score, two of them tied at 0.8 (one correct, one wrong),
# the last one without a match (answered wrong whatever it answers):
#   score   0.9   0.8   0.8   0.7   0.5   0.4
#   correct  T     T     F     T     F     F
#   match    T     T     T     T     T     F     -> has_match.sum() = 5
CORRECT = np.array([True, True, False, True, False, False])
SCORES = np.array([0.9, 0.8, 0.8, 0.7, 0.5, 0.4])
HAS_MATCH = np.array([True, True, True, True, True, False])


def test_accept_precision_recall_by_hand_with_ties_and_a_query_without_match():
    precision, recall, thresholds = accept_precision_recall(CORRECT, SCORES, HAS_MATCH)
    # threshold 0.4 accepts all 6 (3 correct), 0.5 five (3), 0.7 four (3),
    # 0.8 three (2: the tie is accepted together), 0.9 one (1); then nothing.
    assert_allclose(thresholds, [0.4, 0.5, 0.7, 0.8, 0.9])
    assert_allclose(precision, [3 / 6, 3 / 5, 3 / 4, 2 / 3, 1.0, 1.0])
    assert_allclose(recall, [3 / 5, 3 / 5, 3 / 5, 2 / 5, 1 / 5, 0.0])


def test_accept_precision_recall_does_not_depend_on_the_order_of_the_queries():
    order = np.random.default_rng(0).permutation(CORRECT.size)
    for expected, got in zip(
        accept_precision_recall(CORRECT, SCORES, HAS_MATCH),
        accept_precision_recall(CORRECT[order], SCORES[order], HAS_MATCH[order]),
    ):
        assert_array_equal(got, expected)


def test_accept_precision_recall_is_sklearns_curve_when_every_match_is_answered():
    rng = np.random.default_rng(1)
    correct = rng.random(40) < 0.6
    scores = rng.integers(0, 10, 40) / 10.0  # many ties
    precision, recall, thresholds = accept_precision_recall(correct, scores, correct)
    expected = precision_recall_curve(correct, scores, drop_intermediate=False)
    for got, want in zip((precision, recall, thresholds), expected):
        assert_allclose(got, want)
    assert_allclose(
        accept_average_precision(correct, scores, correct),
        average_precision_score(correct, scores),
    )
    # More matchable queries than correct answers scale the recall down.
    has_match = correct | (rng.random(40) < 0.5)
    _, scaled, _ = accept_precision_recall(correct, scores, has_match)
    assert_allclose(scaled, recall * correct.sum() / has_match.sum())


def test_recall_at_precision_by_hand():
    assert recall_at_precision(CORRECT, SCORES, HAS_MATCH) == pytest.approx(1 / 5)
    assert recall_at_precision(CORRECT, SCORES, HAS_MATCH, precision=0.7) == pytest.approx(3 / 5)
    assert recall_at_precision(CORRECT, SCORES, HAS_MATCH, precision=0.0) == pytest.approx(3 / 5)


def test_recall_at_precision_is_zero_when_the_most_confident_answer_is_wrong():
    assert recall_at_precision([False, True], [0.9, 0.5], [True, True]) == 0.0
    # A tie of a correct and a wrong answer at the top cannot reach precision 1.
    assert recall_at_precision([True, False], [0.9, 0.9], [True, True]) == 0.0


def test_accept_average_precision_by_hand():
    # Recall steps of 1/5 at precision 1 (0.9), 1/5 at 2/3 (0.8), 1/5 at 3/4 (0.7).
    expected = (1.0 + 2 / 3 + 3 / 4) / 5
    assert accept_average_precision(CORRECT, SCORES, HAS_MATCH) == pytest.approx(expected)


def test_accept_metrics_reject_inconsistent_inputs():
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        accept_precision_recall(CORRECT, SCORES[:4], HAS_MATCH)
    with pytest.raises(ValueError, match="correct=True must have has_match=True"):
        accept_precision_recall([True], [0.5], [False])
    with pytest.raises(ValueError, match="recall is undefined"):
        recall_at_precision([False, False], [0.5, 0.4], [False, False])
    with pytest.raises(ValueError, match="NaN"):
        accept_average_precision(CORRECT, np.r_[SCORES[:-1], np.nan], HAS_MATCH)
    with pytest.raises(ValueError, match="precision"):
        recall_at_precision(CORRECT, SCORES, HAS_MATCH, precision=1.5)


def test_place_centroids_are_the_mean_position_of_each_place():
    positions = [[0.0, 0.0], [4.0, 2.0], [10.0, 10.0], [1.0, 1.0], [2.0, 0.0]]
    labels, centroids = place_centroids(positions, [7, 7, 3, 9, 7])
    assert_array_equal(labels, [3, 7, 9])
    assert_allclose(centroids, [[10.0, 10.0], [2.0, 2 / 3], [1.0, 1.0]])


def test_place_centroids_rejects_lengths_that_differ():
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        place_centroids([[0.0, 0.0], [1.0, 1.0]], [1, 2, 3])
