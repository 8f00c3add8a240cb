"""Reservoir sampling's inclusion probability, with a binomial test powered against off-by-ones.

Algorithm R keeps the n-th offered row with probability ``capacity / n`` and, at the
end of a stream of ``n`` rows, holds each of them with probability ``capacity / n``.
A chi-square over many items (``test_buffer.py``) cannot see an off-by-one in the
acceptance draw: ``integers(n_seen)`` instead of ``integers(n_seen + 1)`` moves the
inclusion probabilities of a long stream by a fraction of a percent. A short stream
magnifies it. With capacity 2 and 5 rows every row should be kept with probability
0.4; each off-by-one in the draw or the comparison keeps some row with probability
1/3, 1/2, 3/5, 2/3 or 1. The tests below compute their power against the nearest
two (at least 0.999 with 4,000 seeded runs) before they look at the data.
"""

import numpy as np
import pytest
from scipy import stats

from baselines import ReplayBuffer

CAPACITY, N_ROWS, N_RUNS = 2, 5, 4000
# Per-row two-sided level; with Bonferroni over the rows a correct buffer fails with
# probability below N_ROWS * ALPHA = 5e-6 (and, seeded, it either always passes or never).
ALPHA = 1e-6
# The nearest alternatives an off-by-one produces for some row of this stream.
ALTERNATIVES = (1 / 3, 1 / 2)


def _acceptance_interval(p, n=N_RUNS, alpha=ALPHA):
    """Counts a binomial(n, p) lands in with probability at least 1 - alpha (equal tails)."""
    return stats.binom.ppf(alpha / 2, n, p), stats.binom.isf(alpha / 2, n, p)


def _inclusion_counts(policy):
    counts = np.zeros(N_ROWS)
    for seed in range(N_RUNS):
        buffer = ReplayBuffer(CAPACITY, policy, random_state=seed)
        buffer.add(np.arange(N_ROWS, dtype=np.float32)[:, None], np.zeros(N_ROWS, dtype=int))
        counts[buffer.X[:, 0].astype(int)] += 1
    return counts


def test_the_test_has_power_against_off_by_one_alternatives():
    low, high = _acceptance_interval(CAPACITY / N_ROWS)
    for p in ALTERNATIVES:
        # Probability that a binomial(N_RUNS, p) count falls outside the acceptance interval.
        power = stats.binom.cdf(low - 1, N_RUNS, p) + stats.binom.sf(high, N_RUNS, p)
        assert power > 0.999, p


@pytest.mark.parametrize("policy", ["reservoir", "hybrid"])
def test_every_row_of_a_short_stream_is_kept_with_probability_capacity_over_n(policy):
    # With one class and no scores the hybrid score is flat, so its victim is uniform
    # among the slots as the reservoir's is, and it must keep a uniform sample too.
    counts = _inclusion_counts(policy)
    assert counts.sum() == CAPACITY * N_RUNS
    low, high = _acceptance_interval(CAPACITY / N_ROWS)
    for row, count in enumerate(counts):
        assert low <= count <= high, (row, count / N_RUNS)


def test_second_row_of_two_enters_a_one_slot_buffer_half_the_time():
    # The smallest case: n_seen is 1 when the second row is offered, so the acceptance
    # draw is integers(2) < 1. An off-by-one (integers(1), or <=) always accepts it.
    kept_second = 0
    for seed in range(N_RUNS):
        buffer = ReplayBuffer(1, random_state=seed)
        buffer.add(np.array([[0.0], [1.0]]), np.zeros(2, dtype=int))
        kept_second += int(buffer.X[0, 0] == 1.0)
    result = stats.binomtest(kept_second, N_RUNS, 0.5)
    assert result.pvalue > ALPHA
