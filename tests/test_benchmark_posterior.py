"""``python -m benchmarks.posterior``: unlearning figures, novelty AUROC, post-hoc reg, on tiny streams."""

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from benchmarks.posterior import REG_CANDIDATES, main, novelty_auroc, posthoc_reg, unlearning_figures
from benchmarks.protocol import ClassIncrementalStream, split_tasks
from benchmarks.registry import BuildContext
from sklearn_acil import ACILClassifier


@pytest.fixture(scope="module")
def stream():
    rng = np.random.default_rng(0)
    centers = 2.0 * rng.normal(size=(8, 12))
    y_train, y_test = np.repeat(np.arange(8), 30), np.repeat(np.arange(8), 10)
    X_train = centers[y_train] + rng.normal(size=(len(y_train), 12))
    tests = {
        "a": (centers[y_test] + rng.normal(size=(len(y_test), 12)), y_test),
        "b": (centers[y_test] + 1.5 * rng.normal(size=(len(y_test), 12)), y_test),
    }
    return ClassIncrementalStream(X_train, y_train, tests, split_tasks(y_train, 4))


CONTEXT = BuildContext(random_state=0, n_features=12)


def test_exact_unlearning_matches_retraining(stream):
    frame = unlearning_figures(stream, ["acil", "uacil", "slam"], CONTEXT, task=1, repeats=1)
    exact = frame[frame["exact by construction"]]
    assert list(exact["method"]) == ["ACIL (original, one-hot)", "UACIL"]
    assert (exact["max rel. diff. W"] < 1e-9).all()
    assert (exact["prediction agreement"] == 1.0).all()
    assert (frame["test rows predicted as an unlearned class"] == 0).all()
    assert (frame["unlearn / retrain"] > 0).all()


def test_novelty_auroc_is_roc_auc_of_the_scores(stream):
    frame = novelty_auroc(stream, ["acil"], CONTEXT)
    assert sorted(frame["task"].unique()) == [1, 2, 3]
    assert set(frame["score"]) == {"novelty_score", "max-softmax", "energy"}
    est = ACILClassifier().partial_fit(
        stream.X_train[stream.task_rows(0)], stream.y_train[stream.task_rows(0)], classes=stream.classes
    )
    X = np.concatenate([stream.tests[s][0] for s in stream.sessions])
    y = np.concatenate([stream.tests[s][1] for s in stream.sessions])
    expected = roc_auc_score(~np.isin(y, stream.tasks[0]), est.novelty_score(X))
    row = frame[(frame["task"] == 1) & (frame["score"] == "novelty_score")]
    assert row["AUROC"].item() == pytest.approx(expected)


def test_posthoc_reg_chooses_among_the_candidates(stream):
    frame = posthoc_reg(stream, ["vanilla"], CONTEXT)
    assert frame["method"].nunique() == 3 and len(frame) == 3 * len(stream.tasks)
    chosen = frame[frame["method"].str.contains("chosen")]
    assert np.isin(chosen["reg"], REG_CANDIDATES).all()
    fixed = frame[frame["method"].str.contains("fixed")]
    assert (fixed["reg"] == 0.1).all()
    assert frame[["Seen", "All"]].apply(lambda c: c.between(0, 1)).all().all()


def test_command_writes_every_report(tmp_path):
    argv = ["--quick", "--out", str(tmp_path), "--repeats", "1", "--unlearn-methods", "acil", "--neural", "",
            "--novelty-methods", "acil", "--reg-methods", "vanilla"]
    assert main(argv) == 0
    for name in ("unlearning", "novelty_auroc", "posthoc_reg"):
        assert (tmp_path / f"{name}.csv").exists() and (tmp_path / f"{name}.md").exists()
    assert (tmp_path / "novelty_auroc.png").stat().st_size > 0
    assert "Unlearning task 3" in (tmp_path / "summary.md").read_text()


def test_neural_retraining_is_timed_when_the_baseline_runs(stream):
    pytest.importorskip("baselines")
    frame = unlearning_figures(stream, ["acil"], BuildContext(random_state=0, quick=True, n_features=12), task=1, repeats=1, neural="finetune")
    assert frame["Fine-tune retrain s"].item() > 0
    assert frame["unlearn / Fine-tune retrain"].item() > 0


def test_command_rejects_unknown_methods(tmp_path):
    with pytest.raises(SystemExit, match="unknown method"):
        main(["--quick", "--out", str(tmp_path), "--unlearn-methods", "nope"])
