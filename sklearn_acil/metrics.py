"""Place-recognition metrics as pure functions of positions, answers and scores.

These are the yardsticks of visual place recognition (VPR): Recall@N within a
radius, the localization error of the answer, and the precision-recall of
accepting the top-1 answer. They take plain arrays, so they work on any user's
data: positions in any unit (metres, usually) and in any number of dimensions,
``radius`` in the same unit.

A classifier answers a place label; :func:`place_centroids` turns its labels into
positions (the mean position of each place's training frames), so that a
classifier's answers and a retrieval method's ranked frames are measured alike.
"""

from numbers import Integral, Real

import numpy as np
from sklearn.utils import check_array, check_consistent_length, column_or_1d
from sklearn.utils._param_validation import Interval, validate_params

__all__ = [
    "accept_average_precision",
    "accept_precision_recall",
    "localization_error",
    "place_centroids",
    "recall_at_n",
    "recall_at_precision",
]


def _positions(positions, name):
    return check_array(positions, dtype=np.float64, input_name=name)


def _n_values(n):
    """The requested cut-offs as a tuple of positive ints (an int gives one)."""
    if isinstance(n, Integral) and not isinstance(n, bool):
        values = (n,)
    else:
        values = tuple(np.asarray(n).ravel().tolist())
        if not values:
            raise ValueError("n is empty; give at least one cut-off, e.g. n=(1, 5, 10).")
    for value in values:
        if not isinstance(value, Integral) or isinstance(value, bool) or value < 1:
            raise ValueError(f"Every n must be a positive integer; got {value!r}.")
    return tuple(int(value) for value in values)


@validate_params(
    {
        "query_positions": ["array-like"],
        "candidate_positions": ["array-like"],
        "n": [Interval(Integral, 1, None, closed="left"), "array-like"],
        "radius": [Interval(Real, 0, None, closed="left")],
    },
    prefer_skip_nested_validation=True,
)
def recall_at_n(query_positions, candidate_positions, n=(1, 5, 10, 20), radius=25.0):
    """Share of queries with a correct answer among their first ``n`` candidates.

    A query is a hit at ``n`` when any of its first ``min(n, N)`` candidates lies
    within ``radius`` of it (Euclidean distance ``<= radius``, the boundary counts).
    The denominator is every query, also those that no candidate could match; ``n``
    larger than the number ``N`` of candidates is allowed and counts all ``N``.

    Parameters
    ----------
    query_positions : array-like of shape (n_queries, n_dims)
        Position of each query (usually 2-D, e.g. easting and northing in metres).
    candidate_positions : array-like of shape (n_queries, n_candidates, n_dims)
        Positions of each query's ranked answers, best first (the retrieved frames'
        positions, or the centroids of a classifier's ranked places).
    n : int or array-like of int, default=(1, 5, 10, 20)
        The cut-offs N of Recall@N.
    radius : float, default=25.0
        The largest distance of a correct answer, in the positions' unit.

    Returns
    -------
    dict of {int: float}
        ``{n: recall}`` for every requested ``n``, in the order given (one key when
        ``n`` is an int); recalls in ``[0, 1]``.

    Examples
    --------
    Three queries, two candidates each. The first is matched by its first candidate,
    the second only by its second (exactly at the radius: a hit), the third by none:

    >>> queries = [[0, 0], [100, 0], [200, 0]]
    >>> candidates = [[[3, 4], [90, 0]], [[160, 0], [125, 0]], [[0, 0], [260, 0]]]
    >>> recall_at_n(queries, candidates, n=(1, 2, 5), radius=25)
    {1: 0.333..., 2: 0.666..., 5: 0.666...}
    """
    queries = _positions(query_positions, "query_positions")
    candidates = check_array(
        candidate_positions,
        dtype=np.float64,
        allow_nd=True,
        ensure_min_features=0,
        input_name="candidate_positions",
    )
    if candidates.ndim != 3 or candidates.shape[0] != queries.shape[0] or (
        candidates.shape[2] != queries.shape[1]
    ):
        raise ValueError(
            "candidate_positions must have shape (n_queries, n_candidates, n_dims) = "
            f"({queries.shape[0]}, N, {queries.shape[1]}) to match query_positions; "
            f"got {candidates.shape}."
        )
    cutoffs = _n_values(n)
    within = np.linalg.norm(candidates - queries[:, None, :], axis=2) <= radius
    # hit_by[:, j]: some candidate among the first j + 1 is within the radius.
    hit_by = np.logical_or.accumulate(within, axis=1)
    n_candidates = within.shape[1]
    return {
        cutoff: float(hit_by[:, min(cutoff, n_candidates) - 1].mean()) if n_candidates else 0.0
        for cutoff in cutoffs
    }


@validate_params(
    {"query_positions": ["array-like"], "predicted_positions": ["array-like"]},
    prefer_skip_nested_validation=True,
)
def localization_error(query_positions, predicted_positions):
    """Euclidean distance from each query to the position of its answer.

    Parameters
    ----------
    query_positions : array-like of shape (n_queries, n_dims)
        True position of each query.
    predicted_positions : array-like of shape (n_queries, n_dims)
        Position of each query's top-1 answer (a retrieved frame's position or a
        predicted place's centroid).

    Returns
    -------
    ndarray of shape (n_queries,)
        The distances, in the positions' unit. Summaries such as the median or the
        90th percentile are ``np.median`` / ``np.percentile`` of it.

    Examples
    --------
    >>> localization_error([[0, 0], [10, 0], [0, 5]], [[3, 4], [10, 0], [0, -7]])
    array([ 5.,  0., 12.])
    """
    queries = _positions(query_positions, "query_positions")
    predicted = _positions(predicted_positions, "predicted_positions")
    if predicted.shape != queries.shape:
        raise ValueError(
            "predicted_positions must have the shape of query_positions "
            f"{queries.shape}; got {predicted.shape}."
        )
    return np.linalg.norm(predicted - queries, axis=1)


def _accept_inputs(correct, scores, has_match):
    correct = column_or_1d(correct).astype(bool, copy=False)
    has_match = column_or_1d(has_match).astype(bool, copy=False)
    scores = column_or_1d(check_array(scores, dtype=np.float64, ensure_2d=False, input_name="scores"))
    check_consistent_length(correct, scores, has_match)
    if np.any(correct & ~has_match):
        raise ValueError(
            "A query with correct=True must have has_match=True: a correct top-1 answer "
            "is a learned place within the radius."
        )
    if not has_match.any():
        raise ValueError(
            "has_match has no True entry: with no query that could be answered "
            "correctly, recall is undefined."
        )
    return correct, scores, has_match


@validate_params(
    {"correct": ["array-like"], "scores": ["array-like"], "has_match": ["array-like"]},
    prefer_skip_nested_validation=True,
)
def accept_precision_recall(correct, scores, has_match):
    """Precision and recall of accepting the top-1 answer when its score is high enough.

    At a threshold ``t`` the answers with ``scores >= t`` are accepted. An accepted
    correct answer is a true positive; an accepted wrong one a false positive (also
    for a query that no learned place matches: it should have been rejected).
    ``precision = TP / accepted`` and ``recall = TP / has_match.sum()``: the share of
    the queries that could be answered correctly that were. The shapes follow
    :func:`sklearn.metrics.precision_recall_curve` (with ``drop_intermediate=False``):
    one threshold per distinct score (tied scores are accepted or rejected together),
    increasing; ``precision[i]`` and ``recall[i]`` belong to ``thresholds[i]``, and a
    last point ``(precision, recall) = (1, 0)``, accepting nothing, has no threshold.

    Parameters
    ----------
    correct : array-like of bool, shape (n_queries,)
        Whether the top-1 answer is correct (within the radius of the query).
    scores : array-like of shape (n_queries,)
        The method's confidence in its top-1 answer, higher = more confident
        (max-softmax of a classifier, similarity of a retrieval method).
    has_match : array-like of bool, shape (n_queries,)
        Whether some learned place lies within the radius of the query (a correct
        answer exists). Must be True wherever ``correct`` is, and somewhere.

    Returns
    -------
    precision : ndarray of shape (n_thresholds + 1,)
    recall : ndarray of shape (n_thresholds + 1,)
        Decreasing; at most ``correct.sum() / has_match.sum()``.
    thresholds : ndarray of shape (n_thresholds,)
        The distinct scores, increasing.

    Examples
    --------
    The most confident answer is correct, the second is wrong, the third is correct
    and the fourth query has no match (its answer is wrong whatever it is):

    >>> precision, recall, thresholds = accept_precision_recall(
    ...     correct=[True, False, True, False],
    ...     scores=[0.9, 0.8, 0.7, 0.6],
    ...     has_match=[True, True, True, False],
    ... )
    >>> thresholds
    array([0.6, 0.7, 0.8, 0.9])
    >>> precision
    array([0.5       , 0.66666667, 0.5       , 1.        , 1.        ])
    >>> recall
    array([0.66666667, 0.66666667, 0.33333333, 0.33333333, 0.        ])
    """
    correct, scores, has_match = _accept_inputs(correct, scores, has_match)
    order = np.argsort(-scores, kind="stable")
    sorted_scores = scores[order]
    # The last row of each run of tied scores: a threshold accepts the whole run.
    last_of_run = np.r_[np.flatnonzero(np.diff(sorted_scores)), sorted_scores.size - 1]
    true_positives = np.cumsum(correct[order])[last_of_run]
    accepted = last_of_run + 1
    precision = true_positives / accepted
    recall = true_positives / has_match.sum()
    reverse = slice(None, None, -1)
    return (
        np.r_[precision[reverse], 1.0],
        np.r_[recall[reverse], 0.0],
        sorted_scores[last_of_run][reverse],
    )


@validate_params(
    {
        "correct": ["array-like"],
        "scores": ["array-like"],
        "has_match": ["array-like"],
        "precision": [Interval(Real, 0, 1, closed="both")],
    },
    prefer_skip_nested_validation=True,
)
def recall_at_precision(correct, scores, has_match, precision=1.0):
    """The largest recall of a threshold whose precision reaches a target.

    Parameters
    ----------
    correct, scores, has_match : array-like of shape (n_queries,)
        As in :func:`accept_precision_recall`.
    precision : float in [0, 1], default=1.0
        The target precision; 1.0 gives "recall at 100 % precision", the share of
        matchable queries answered before the first wrong answer is accepted.

    Returns
    -------
    float
        The recall; 0.0 when no threshold reaches the target (accepting nothing has
        precision 1 and recall 0).

    Examples
    --------
    >>> args = ([True, False, True, False], [0.9, 0.8, 0.7, 0.6], [True, True, True, False])
    >>> recall_at_precision(*args)
    0.333...
    >>> recall_at_precision(*args, precision=0.6)
    0.666...
    """
    precisions, recalls, _ = accept_precision_recall(correct, scores, has_match)
    return float(recalls[precisions >= precision].max())


@validate_params(
    {"correct": ["array-like"], "scores": ["array-like"], "has_match": ["array-like"]},
    prefer_skip_nested_validation=True,
)
def accept_average_precision(correct, scores, has_match):
    """Area under the precision-recall curve of accepting the top-1 answer.

    Computed as :func:`sklearn.metrics.average_precision_score` does, step-wise
    without interpolation: ``AP = sum_i (R_i - R_{i-1}) P_i`` over the thresholds of
    :func:`accept_precision_recall`, from the highest to the lowest. Its recall
    divides by ``has_match.sum()``, so the area is at most
    ``correct.sum() / has_match.sum()``: wrong answers that no threshold can make
    right lower it, as they should.

    Parameters
    ----------
    correct, scores, has_match : array-like of shape (n_queries,)
        As in :func:`accept_precision_recall`.

    Returns
    -------
    float
        The area, in ``[0, 1]``.

    Examples
    --------
    Recall rises by 1/3 at precision 1 and by 1/3 at precision 2/3:

    >>> accept_average_precision(
    ...     [True, False, True, False], [0.9, 0.8, 0.7, 0.6], [True, True, True, False]
    ... )
    0.555...
    """
    precisions, recalls, _ = accept_precision_recall(correct, scores, has_match)
    return float(-np.sum(np.diff(recalls) * precisions[:-1]))


@validate_params(
    {"positions": ["array-like"], "places": ["array-like"]},
    prefer_skip_nested_validation=True,
)
def place_centroids(positions, places):
    """The mean position of each place's frames.

    Parameters
    ----------
    positions : array-like of shape (n_frames, n_dims)
        Position of each (training) frame.
    places : array-like of shape (n_frames,)
        The place label of each frame.

    Returns
    -------
    labels : ndarray of shape (n_labels,)
        The sorted distinct places.
    centroids : ndarray of shape (n_labels, n_dims)
        ``centroids[i]`` is the mean position of the frames of ``labels[i]``; a
        classifier's answer ``labels[i]`` is located there.

    Examples
    --------
    >>> labels, centroids = place_centroids([[0, 0], [2, 0], [10, 4]], ["b", "b", "a"])
    >>> labels
    array(['a', 'b'], dtype='<U1')
    >>> centroids
    array([[10.,  4.],
           [ 1.,  0.]])
    """
    positions = _positions(positions, "positions")
    places = column_or_1d(places)
    check_consistent_length(positions, places)
    labels, inverse = np.unique(places, return_inverse=True)
    sums = np.zeros((labels.size, positions.shape[1]))
    np.add.at(sums, inverse, positions)
    return labels, sums / np.bincount(inverse)[:, None]
