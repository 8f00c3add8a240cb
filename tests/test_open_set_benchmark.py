"""Table V (``benchmarks.open_set``) on the small preset: its frame, its files, its rules."""

import json

import numpy as np
import pytest

from benchmarks import open_set
from benchmarks.protocol import stream_from_bunch
from benchmarks.registry import PROPOSED_ROW, REFERENCE_ROW, BuildContext
from sklearn_acil import datasets


@pytest.fixture(scope="module")
def table():
    stream = stream_from_bunch(datasets.make_lifelong_vpr(preset="small", random_state=0))
    context = BuildContext(random_state=0, quick=True, n_features=stream.X_train.shape[1])
    frame, info = open_set.evaluate(stream, context, checkpoints=(1,))
    return stream, frame, info


def test_every_method_kind_alignment_and_session_is_reported(table):
    stream, frame, _ = table
    kinds = frame.groupby("method")["kind"].unique()
    assert set(kinds[REFERENCE_ROW]) == set(kinds[PROPOSED_ROW]) == {
        "max-softmax", "max-logit", "energy", "variance", "mahalanobis", "relative-mahalanobis", "cosine",
    }
    assert list(kinds[open_set.RETRIEVAL_ROW]) == [open_set.NEAREST_FRAME]
    # The recommended configuration (an IncrementalPipeline whose final step has no
    # score_samples) gives the kinds of its probabilities and logits.
    assert set(kinds[open_set.RECOGNIZER_ROW]) == {"max-softmax", "max-logit", "energy"}
    assert set(frame["alignment"]) == set(open_set.ALIGNMENTS)
    assert set(frame["task"]) == {1}
    assert set(frame["session"]) == {"pooled", *stream.sessions}
    per_group = frame.groupby(["method", "alignment", "task", "kind"]).size()
    assert (per_group == len(stream.sessions) + 1).all()


def test_values_are_rates_and_match_their_definitions(table):
    stream, frame, _ = table
    for column in ("auroc", "fpr95", "recall_at_100p", "known_flagged_at_pooled", "unvisited_accepted_at_pooled"):
        values = frame[column].dropna()
        assert ((values >= 0) & (values <= 1)).all(), column
    pooled = frame[frame["session"] == "pooled"]
    assert pooled["known_flagged_at_pooled"].isna().all()
    # After task 1 of the small preset the later tasks' places are unvisited.
    first = pooled[pooled["task"] == 1].iloc[0]
    learned = stream.tasks[0]
    n_unvisited = sum(int((~np.isin(y, learned)).sum()) for _, y in stream.tests.values())
    assert first["n_unvisited"] == n_unvisited


def test_the_pooled_threshold_accepts_95_percent_of_learned_queries(table):
    _, frame, _ = table
    sessions = frame[frame["session"] != "pooled"]
    for _, part in sessions.groupby(["method", "alignment", "task", "kind"]):
        known = part["n_queries"] - part["n_unvisited"]
        accepted = ((1 - part["known_flagged_at_pooled"]) * known).sum() / known.sum()
        assert accepted >= 0.95 - 1e-9


def test_reports_are_written(table, tmp_path):
    _, frame, info = table
    paths = open_set.write(frame, info, "Data: the small preset.", tmp_path)
    assert {p.name for p in paths.values()} == {"table5.csv", "table5.md", "table5.png", "open_set.json"}
    text = paths["table5_md"].read_text()
    assert "Pooled AUROC" in text and "sessions beating retrieval" in text
    payload = json.loads(paths["json"].read_text())
    assert payload["table"] == "V" and len(payload["records"]) == len(frame)
    comparison = open_set.best_against_retrieval(frame)
    assert set(comparison["method"]) == {REFERENCE_ROW, PROPOSED_ROW, open_set.RECOGNIZER_ROW}
