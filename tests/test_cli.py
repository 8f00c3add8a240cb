"""``python -m benchmarks`` end to end on the small preset, and its failure modes."""

import json
import logging
import re
import subprocess
import sys
import types

import numpy as np
import pandas as pd
import pytest
from sklearn.base import BaseEstimator, ClassifierMixin

from benchmarks import registry
from benchmarks.__main__ import main

QUICK = ["--quick", "--no-progress", "--projection-dim", "48"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick")
    status = main([*QUICK, "--methods", "acil, SLAM (Full, Proposed), slam[a-dda]", "--out", str(out)])
    return status, out


def test_quick_run_succeeds_and_writes_every_file(quick_run):
    status, out = quick_run
    assert status == 0
    for name in ("table1.csv", "table2.csv", "sessions.csv", "summary.csv", "report.md", "results.json"):
        assert (out / name).stat().st_size > 0, name
    for png in ("all_accuracy.png", "da_modes.png", "accuracy_matrix.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG", png


def test_quick_run_tables_hold_the_selected_rows(quick_run):
    _, out = quick_run
    table1 = pd.read_csv(out / "table1.csv")
    assert table1.method.unique().tolist() == ["ACIL (original, one-hot)", "SLAM (Full, Proposed)"]
    task_columns = [c for c in table1.columns if c.startswith("T")]
    assert task_columns == ["T01", "T02", "T03", "T04", "T05"]  # the small preset's 5 tasks
    values = table1[task_columns].to_numpy()
    assert np.all((values >= 0) & (values <= 100))
    seen, every = table1[table1.metric == "Seen"], table1[table1.metric == "All"]
    # after the last task every class is learned: Seen equals All
    np.testing.assert_allclose(seen.T05.to_numpy(), every.T05.to_numpy())
    assert np.all(seen.T01.to_numpy() >= every.T01.to_numpy())
    table2 = pd.read_csv(out / "table2.csv")
    assert table2[["da_mode", "method"]].drop_duplicates().values.tolist() == [
        ["No DA", "SLAM (Full, Proposed)"],
        ["Analytic A-DDA", "SLAM (Full, Proposed)"],
    ]


def test_quick_run_results_json(quick_run):
    _, out = quick_run
    payload = json.loads((out / "results.json").read_text())
    assert payload["config"]["quick"] is True
    assert payload["data"]["n_tasks"] == 5 and len(payload["data"]["sessions"]) == 9
    ids = [m["id"] for m in payload["methods"] if m["test_time"] == "none"]
    assert ids == ["ACIL (original, one-hot)", "SLAM (Full, Proposed)", "SLAM (Full, Proposed) [Analytic A-DDA]"]
    slam = payload["methods"][3]
    assert slam["id"] == "SLAM (Full, Proposed)"
    assert slam["status"] == "ok"
    matrix = np.asarray(slam["accuracy_matrix"])
    assert matrix.shape == (5, 5)
    assert np.asarray(slam["runs"][0]["seen_per_session"]).shape == (5, 9)
    assert slam["metrics"]["wall_time_s"]["mean"] > 0
    assert slam["metrics"]["peak_memory_mb"]["mean"] > 0


def test_quick_run_table3_has_every_run_under_every_test_time_mode(quick_run):
    _, out = quick_run
    table3 = pd.read_csv(out / "table3.csv")
    assert list(table3.columns) == ["table", "da_mode", "test_time", "method", "metric", "T05"]
    runs = [["No DA", "ACIL (original, one-hot)"], ["No DA", "SLAM (Full, Proposed)"], ["Analytic A-DDA", "SLAM (Full, Proposed)"]]
    assert table3[["da_mode", "method"]].drop_duplicates().values.tolist() == runs
    assert len(table3) == len(runs) * 3
    for _, lines in table3.groupby(["da_mode", "method"], sort=False):
        assert lines.test_time.tolist() == ["none", "session", "causal"]
    assert np.all((table3.T05 >= 0) & (table3.T05 <= 100))
    # "none" is the Table I / II evaluation of the same run
    none = table3[table3.test_time == "none"].set_index(["da_mode", "method"]).T05
    earlier = pd.concat([pd.read_csv(out / "table1.csv"), pd.read_csv(out / "table2.csv")]).query("metric == 'All'")
    earlier = earlier.drop_duplicates(["da_mode", "method"]).set_index(["da_mode", "method"]).T05
    np.testing.assert_allclose(none.to_numpy(), earlier.loc[none.index].to_numpy())
    assert (out / "test_time.png").read_bytes()[:4] == b"\x89PNG"
    text = (out / "report.md").read_text()
    assert "## Table III — test-time alignment" in text and "causal: All T05" in text
    payload = json.loads((out / "results.json").read_text())
    slam = [m for m in payload["methods"] if m["row"] == "SLAM (Full, Proposed)" and m["da_mode"] == "No DA"]
    assert [(m["id"], m["test_time"]) for m in slam] == [
        ("SLAM (Full, Proposed)", "none"),
        ("SLAM (Full, Proposed) [test-time session]", "session"),
        ("SLAM (Full, Proposed) [test-time causal]", "causal"),
    ]
    # the aligned evaluations are made after the last task only
    session = np.asarray(slam[1]["runs"][0]["all_per_session"], dtype=float)
    assert np.isnan(session[:-1]).all() and not np.isnan(session[-1]).any()
    assert payload["files"]["table3"] == "table3.csv"


def test_quick_run_report_leaves_the_paper_out(quick_run):
    """The small preset has 5 tasks: the paper's T10 NCLT numbers do not stand beside them."""
    _, out = quick_run
    text = (out / "report.md").read_text()
    assert "paper, NCLT" not in text and "NCLT numbers are not shown" in text
    assert "not NCLT" in text


def test_seeds_give_mean_and_spread(tmp_path):
    assert main([*QUICK, "--methods", "slam", "--seeds", "2", "--out", str(tmp_path)]) == 0
    spread = pd.read_csv(tmp_path / "table1_spread.csv")
    assert (spread.filter(like="T0").to_numpy() >= 0).all()
    payload = json.loads((tmp_path / "results.json").read_text())
    assert [run["seed"] for run in payload["methods"][0]["runs"]] == [0, 1]


def test_unknown_method_is_a_usage_error(tmp_path, caplog):
    with caplog.at_level(logging.ERROR):
        assert main([*QUICK, "--methods", "no-such-method", "--out", str(tmp_path)]) == 2
    # no close name: point to --list rather than print ~80 names
    assert "unknown method 'no-such-method'. 'python -m benchmarks --list' shows every name." in caplog.text


def test_unavailable_baseline_asked_for_fails_loudly(tmp_path, caplog, monkeypatch):
    monkeypatch.setattr(registry, "_baselines_status", lambda name: "the baselines package cannot be imported (no torch)")
    with caplog.at_level(logging.WARNING):
        status = main([*QUICK, "--methods", "acil,lwf", "--out", str(tmp_path)])
    assert status == 1
    assert "LwF" in caplog.text and "no torch" in caplog.text
    payload = json.loads((tmp_path / "results.json").read_text())
    untouched = {m["id"]: m["status"] for m in payload["methods"] if m["test_time"] == "none"}
    assert untouched == {"LwF": "unavailable", "ACIL (original, one-hot)": "ok"}


def test_unavailable_baseline_skipped_with_warning_by_default(tmp_path, caplog, monkeypatch):
    full = registry.default_registry

    def reduced():
        keep = {"ACIL (original, one-hot)", "HAT"}
        return [m for m in full() if set(m.rows) & keep]

    monkeypatch.setattr(registry, "_baselines_status", lambda name: "torch missing")
    monkeypatch.setattr(registry, "default_registry", reduced)
    with caplog.at_level(logging.WARNING):
        assert main([*QUICK, "--out", str(tmp_path)]) == 0
    assert "Skipping HAT: torch missing" in caplog.text


class _Broken(ClassifierMixin, BaseEstimator):
    def partial_fit(self, X, y, classes=None):
        raise RuntimeError("this learner is broken")


def test_failing_method_gives_nonzero_exit_and_keeps_others(tmp_path, monkeypatch):
    full = registry.default_registry

    def with_broken():
        broken = registry.Method(rows=("Broken",), da_mode="No DA", family="baseline", build=lambda ctx: _Broken())
        return [broken] + [m for m in full() if m.family == "reference"]

    monkeypatch.setattr(registry, "default_registry", with_broken)
    assert main([*QUICK, "--out", str(tmp_path)]) == 1
    summary = pd.read_csv(tmp_path / "summary.csv").query("test_time == 'none'").set_index("method")
    assert summary.loc["Broken", "status"] == "failed"
    assert "this learner is broken" in summary.loc["Broken", "note"]
    assert summary.loc["ACIL (original, one-hot)", "status"] == "ok"


def test_own_feature_table(tmp_path):
    from sklearn_acil.datasets import make_lifelong_vpr, save_feature_table

    frame = make_lifelong_vpr(preset="small", n_features=16, random_state=1).frame
    path = tmp_path / "features.csv"
    save_feature_table(frame, path)
    out = tmp_path / "out"
    assert main(["--no-progress", "--features", str(path), "--tasks", "4", "--methods", "acil", "--out", str(out)]) == 0
    payload = json.loads((out / "results.json").read_text())
    assert payload["data"]["n_tasks"] == 4 and payload["data"]["n_features"] == 16
    assert "features.csv" in payload["data"]["data"]


def test_malformed_feature_table_is_reported(tmp_path, caplog):
    path = tmp_path / "bad.csv"
    pd.DataFrame({"session": ["a"], "split": ["train"]}).to_csv(path, index=False)
    with caplog.at_level(logging.ERROR):
        assert main(["--no-progress", "--features", str(path), "--methods", "acil", "--out", str(tmp_path)]) == 2
    assert f"Cannot load the data: {path}: missing required columns ['timestamp', 'x', 'y', 'heading']" in caplog.text


def test_own_table_with_string_places_sessions_and_no_positions(tmp_path, caplog):
    from sklearn_acil.datasets import make_lifelong_vpr, save_feature_table

    frame = make_lifelong_vpr(preset="small", n_features=16, random_state=1).frame
    frame = frame.drop(columns=["x", "y", "heading"]).assign(place="place-" + frame["place"].astype(str))
    path = tmp_path / "named.parquet"
    save_feature_table(frame, path)
    out = tmp_path / "out"
    args = ["--no-progress", "--features", str(path), "--tasks", "2", "--methods", "acil", "--out", str(out)]
    with caplog.at_level(logging.INFO):
        assert main([*args, "--train-session", "20120331", "--test-sessions", "20130405, 20120115"]) == 0
    assert "has no x, y positions" in caplog.text and "distances between positions are skipped" in caplog.text
    payload = json.loads((out / "results.json").read_text())
    assert payload["data"]["has_positions"] is False
    assert [s for s in payload["data"]["sessions"]] == ["20130405", "20120115"]


def test_own_table_quantized_into_n_places(tmp_path):
    from sklearn_acil.datasets import make_lifelong_vpr, save_feature_table

    frame = make_lifelong_vpr(preset="small", n_features=16, random_state=1).frame.drop(columns="place")
    save_feature_table(frame, tmp_path / "unlabelled.csv")
    out = tmp_path / "out"
    args = ["--no-progress", "--features", str(tmp_path / "unlabelled.csv"), "--tasks", "3", "--methods", "acil"]
    assert main([*args, "--n-places", "12", "--out", str(out)]) == 0
    assert json.loads((out / "results.json").read_text())["data"]["n_classes"] == 12


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--train-session", "19990101"], "unknown session '19990101'"),
        (["--test-sessions", "20120115,19990101"], r"unknown session\(s\) \['19990101'\]"),
        (["--tasks", "500"], "n_tasks must be between 1 and the number of training classes"),
    ],
    ids=["train-session", "test-session", "too-many-tasks"],
)
def test_own_table_bad_choices_exit_2_naming_the_file(tmp_path, caplog, extra, message):
    from sklearn_acil.datasets import make_lifelong_vpr, save_feature_table

    path = tmp_path / "features.npz"
    save_feature_table(make_lifelong_vpr(preset="small", n_features=16, random_state=1), path)
    with caplog.at_level(logging.ERROR):
        assert main(["--no-progress", "--features", str(path), "--methods", "acil", *extra, "--out", str(tmp_path)]) == 2
    assert re.search(f"Cannot load the data: {re.escape(str(path))}: {message}", caplog.text)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--train-session", "a"], "apply to --features PATH"),
        (["--n-places", "1"], "--n-places must be at least 2"),
    ],
)
def test_own_data_flags_are_checked_before_any_run(tmp_path, caplog, extra, message):
    with caplog.at_level(logging.ERROR):
        assert main([*QUICK, "--methods", "acil", *extra, "--out", str(tmp_path)]) == 2
    assert message in caplog.text


def test_list_names(capsys):
    assert main(["--list"]) == 0
    printed = capsys.readouterr().out
    assert "SLAM (Full, Proposed) [Analytic A-DDA]  [slam[a-dda]]" in printed
    assert "CL-SLAM (Expert)" in printed


def test_split_method_list_keeps_commas_inside_names():
    assert registry.split_method_list("SLAM (Full, Proposed),hacil [Vanilla DA], lwf") == [
        "SLAM (Full, Proposed)",
        "hacil [Vanilla DA]",
        "lwf",
    ]


def test_selection_by_group_alias_and_qualified_name():
    methods = registry.default_registry()
    picked = registry.select_rows(methods, ["table2"])
    assert len(picked) == 24 and all(m.family == "variant" for m, _ in picked)
    (method, rows), = registry.select_rows(methods, ["HACIL [Vanilla DA]"])
    assert method.da_mode == "Vanilla DA" and rows == ("HACIL",)
    (method, rows), = registry.select_rows(methods, ["clslam-generalizer"])
    assert rows == ("CL-SLAM (Generalizer)",)
    table1 = [rid for m, rows in registry.select_rows(methods, ["table1"]) for rid in map(m.row_id, rows)]
    assert table1 == [rid for m in methods if m.da_mode == "No DA" and m.in_paper_tables for rid in m.row_ids]


def test_registry_order_is_the_papers():
    """The registry is the one source of order; it follows the paper's tables (its shipped CSV)."""
    from benchmarks.tables import load_paper_tables

    paper = load_paper_tables()
    ranks = registry.row_ranks()
    for table, key in (("table1", "method"), ("table2", "da_mode")):
        rows = paper[paper.table == table].drop_duplicates(["da_mode", "method"])
        ids = [m if d == "No DA" else f"{m} [{d}]" for d, m in zip(rows.da_mode, rows.method)]
        assert all(i in ranks for i in ids), [i for i in ids if i not in ranks]
        if table == "table1":
            assert sorted(ids, key=ranks.get) == ids


def test_module_entry_point_exit_status(tmp_path):
    completed = subprocess.run(
        [sys.executable, "-m", "benchmarks", *QUICK, "--methods", "nonexistent", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert completed.returncode == 2
    assert "unknown method 'nonexistent'" in completed.stderr


def test_conformance_command_on_one_estimator(tmp_path, capsys):
    from benchmarks.conformance import main as conformance_main

    assert conformance_main(["--estimators", "ACILClassifier", "--packages", "sklearn_acil", "--out", str(tmp_path)]) == 0
    assert "ACILClassifier" in capsys.readouterr().out
    rows = json.loads((tmp_path / "conformance.json").read_text())["estimators"]
    assert rows[0]["status"] == "ok" and rows[0]["failed"] == 0 and rows[0]["passed"] > 20


class NoInputValidation(ClassifierMixin, BaseEstimator):
    """Accepts NaN and never sets n_features_in_: several common checks fail."""

    def fit(self, X, y):
        self.classes_ = np.unique(y)
        return self

    def predict(self, X):
        return np.full(len(X), self.classes_[0])


def test_conformance_failure_gives_nonzero_exit(tmp_path, monkeypatch):
    from benchmarks.conformance import main as conformance_main

    fake = types.ModuleType("fake_estimators")
    fake.NoInputValidation = NoInputValidation
    fake.__all__ = ["NoInputValidation"]
    monkeypatch.setitem(sys.modules, "fake_estimators", fake)
    assert conformance_main(["--packages", "fake_estimators", "--out", str(tmp_path)]) == 1
    payload = json.loads((tmp_path / "conformance.json").read_text())
    assert payload["estimators"][0]["status"] == "FAILED" and payload["failures"]
