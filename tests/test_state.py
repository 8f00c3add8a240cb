"""The snapshot's call records: appending is O(block), reading gives every call in order."""

import numpy as np

from sklearn_acil import AnalyticClassifier
from sklearn_acil import _state, _unlearning


def test_appended_records_equal_the_whole_table_and_keep_earlier_blocks():
    rng = np.random.default_rng(0)
    n_calls = 2 * _state.CALL_RECORD_BLOCK + 5
    etas = rng.uniform(0.5, 1.5, n_calls)
    fingerprints = rng.normal(size=(n_calls, _unlearning.FINGERPRINT_SIZE))
    records = ()
    first_block = None
    for eta, fingerprint in zip(etas, fingerprints):
        records = _state.appended_record(records, eta, fingerprint)
        if len(records) == 2 and first_block is None:
            first_block = records[0]
    # A full block is shared by every later snapshot, never copied again.
    assert records[0] is first_block
    assert [len(block) for block in records] == [_state.CALL_RECORD_BLOCK] * 2 + [5]
    assert all(not block.flags.writeable for block in records)
    table = np.vstack(records)
    np.testing.assert_array_equal(table[:, 0], etas)
    np.testing.assert_array_equal(table[:, 1:], fingerprints)
    rebuilt = _state.call_records(etas, fingerprints)
    assert [b.tobytes() for b in rebuilt] == [b.tobytes() for b in records]


def test_snapshot_reads_its_calls_in_order():
    rng = np.random.default_rng(1)
    X, y = rng.normal(size=(60, 5)), np.repeat([0, 1, 2], 20)
    est = AnalyticClassifier(gmm_scaling=True)
    for chunk in np.array_split(np.arange(60), 6):
        est.partial_fit(X[chunk], y[chunk], classes=[0, 1, 2])
    snapshot = est._snapshot
    assert snapshot.call_etas.shape == (6,)
    assert snapshot.call_fingerprints.shape == (6, _unlearning.FINGERPRINT_SIZE)
    # Each record's first sum is its call's total weight (10 rows of weight 1).
    np.testing.assert_allclose(snapshot.call_fingerprints[:, 0], 10.0)
    # Unchanged label set and partition: the next snapshot keeps the same arrays.
    previous = est._snapshot
    est.partial_fit(X[:10], y[:10])
    assert est._snapshot.classes is previous.classes
    assert est._snapshot.centers is previous.centers


def test_a_cache_entry_of_the_earlier_logit_weights_layout_is_not_read():
    # Snapshots saved before cached the scaled columns W / n under "logit_weights@...";
    # the logits now read (W, 1 / n) under another key, and ignore such an entry.
    rng = np.random.default_rng(1)
    X, y = rng.normal(size=(40, 6)), np.arange(40) % 4
    est = AnalyticClassifier().fit(X, y)
    expected = est.decision_function(X)
    fresh = AnalyticClassifier().fit(X, y)
    fresh._snapshot.solved["logit_weights@reg=0.1"] = (np.zeros((6, 4)),)
    np.testing.assert_array_equal(fresh.decision_function(X), expected)
