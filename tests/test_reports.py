"""Tables, Markdown, plots and results.json from stand-in results (through `BenchmarkResults`)."""

import json

import numpy as np
import pandas as pd
import pytest

from benchmarks import tables
from benchmarks.experiment import MethodResult
from benchmarks.protocol import RunRecord
from benchmarks.report_files import write_reports
from benchmarks.results_table import from_method_results
from benchmarks.tables import (
    PAPER_LABEL,
    comparison_table,
    format_table,
    load_paper_tables,
    markdown_report,
    session_table,
    summary_table,
    table1,
    table2,
    table2_final,
    table3,
    table3_final,
    task_headers,
)

N_TASKS, SESSIONS = 3, ["s1", "s2"]


def _record(level, seed=0):
    """A run whose Seen accuracy after task t is ``level - 0.1 t`` in session s1 and
    ``level - 0.1 t - 0.2`` in s2, All a third of it per learned task."""
    seen = np.array([[level - 0.1 * t, level - 0.1 * t - 0.2] for t in range(N_TASKS)]) + 0.01 * seed
    every = seen * (np.arange(1, N_TASKS + 1) / N_TASKS)[:, None]
    matrix = np.zeros((2, N_TASKS, N_TASKS))
    for s in range(2):
        for t in range(N_TASKS):
            matrix[s, t, : t + 1] = seen[t, s]
    return RunRecord(seen, every, matrix, SESSIONS, fit_time=1.0, predict_time=0.5, peak_memory=3 * 2**20)


def _result(row, da_mode="No DA", family="variant", levels=(0.8,), test_time="none"):
    row_id = row if da_mode == "No DA" else f"{row} [{da_mode}]"
    if test_time != "none":
        row_id += f" [test-time {test_time}]"
    records = [_record(level, seed) for seed, level in enumerate(levels)]
    return MethodResult(row, row_id, da_mode, family, records=records, seeds=list(range(len(levels))), test_time=test_time)


def _method_results():
    # given out of order: every view puts the rows in registry order
    return [
        _result("SLAM (Full, Proposed)"),
        _result("SLAM (Full, Proposed)", "Vanilla DA"),
        _result("Vanilla", levels=(0.6, 0.7)),
        _result("LwF", family="baseline", levels=(0.4,)),
        _result("ACIL (original, one-hot)", family="reference"),
        MethodResult("HAT", "HAT", "No DA", "baseline", status="unavailable", error="torch missing"),
    ]


def _aligned_extra():
    """Test-time evaluations of SLAM (with and without Vanilla DA) and LwF."""
    return [
        _result("SLAM (Full, Proposed)", test_time="session", levels=(0.9,)),
        _result("SLAM (Full, Proposed)", test_time="causal", levels=(0.85,)),
        _result("LwF", family="baseline", test_time="causal", levels=(0.5,)),
        _result("LwF", family="baseline", test_time="session", levels=(0.45,)),
        _result("SLAM (Full, Proposed)", "Vanilla DA", test_time="session", levels=(0.7,)),
    ]


@pytest.fixture
def results():
    return from_method_results(_method_results(), N_TASKS, SESSIONS, [0, 1])


@pytest.fixture
def aligned_results():
    """``results`` plus test-time evaluations."""
    return from_method_results(_method_results() + _aligned_extra(), N_TASKS, SESSIONS, [0, 1])


@pytest.fixture
def info():
    return {
        "data": "Test data.",
        "n_tasks": N_TASKS,
        "headers": task_headers([np.array([0, 1]), np.array([2, 3]), np.array([4, 5])], np.arange(6)),
        "samples": [10, 20, 30],
        "sessions": SESSIONS,
        "seeds": [0, 1],
        "dataset": "lifelong-vpr",
    }


def test_task_headers_show_class_ranges():
    tasks = [np.arange(0, 10), np.arange(10, 20)]
    assert task_headers(tasks, np.arange(20)) == ["T01 (00-09)", "T02 (10-19)"]
    assert task_headers([np.array(["a", "b"]), np.array(["c"])], np.array(["a", "b", "c"])) == [
        "T01 (00-01)",
        "T02 (02-02)",
    ]


def test_table1_layout_order_and_values(results):
    frame = table1(results)
    assert list(frame.columns) == ["table", "da_mode", "method", "metric", "T01", "T02", "T03"]
    # baselines first, then the reference, then variants in paper order; no DA-mode rows, no unavailable rows
    assert frame.method.tolist()[::2] == ["LwF", "ACIL (original, one-hot)", "Vanilla", "SLAM (Full, Proposed)"]
    assert frame.metric.tolist()[:2] == ["Seen", "All"]
    slam = frame[(frame.method == "SLAM (Full, Proposed)") & (frame.metric == "Seen")]
    # mean over the two sessions: 0.8 - 0.1 t - 0.1, in percent
    np.testing.assert_allclose(slam[["T01", "T02", "T03"]].to_numpy()[0], [70.0, 60.0, 50.0])
    vanilla_all = frame[(frame.method == "Vanilla") & (frame.metric == "All")][["T03"]].to_numpy()[0, 0]
    # seeds 0.6 and 0.7 (+0.01 for seed 1) -> Seen T03 means 0.3 and 0.41, All = Seen at the last task
    assert vanilla_all == pytest.approx(100 * (0.3 + 0.41) / 2)


def test_table1_spread_over_seeds(results):
    spread = table1(results, spread=True)
    row = spread[(spread.method == "Vanilla") & (spread.metric == "Seen")][["T01"]].to_numpy()[0, 0]
    assert row == pytest.approx(100 * np.std([0.5, 0.61], ddof=1))
    single = spread[(spread.method == "LwF")][["T01"]].to_numpy()
    np.testing.assert_allclose(single, 0.0)


def test_table2_has_variants_by_da_mode(results):
    frame = table2(results)
    assert set(frame.method) == {"Vanilla", "SLAM (Full, Proposed)"}
    slam = frame[frame.method == "SLAM (Full, Proposed)"]
    assert slam.da_mode.tolist() == ["No DA", "No DA", "Vanilla DA", "Vanilla DA"]
    assert "LwF" not in set(frame.method)


def test_format_table_mean_and_spread(results, info):
    mean, spread = table1(results), table1(results, spread=True)
    shown = format_table(mean, spread, info["headers"])
    assert list(shown.columns) == ["Method", "Metric", *info["headers"]]
    vanilla = shown.index[shown.Method == "Vanilla"][0]
    assert shown.loc[vanilla, "T01 (00-01)"] == f"{100 * 0.555:.2f} ± {100 * np.std([0.5, 0.61], ddof=1):.2f}"
    # the method name is printed on its Seen line only, as the paper's multirow cells
    assert shown.loc[vanilla + 1, "Method"] == "" and shown.loc[vanilla + 1, "Metric"] == "All"


def test_paper_tables_are_packaged():
    paper = load_paper_tables()
    assert {"table1", "table2"} == set(paper.table)
    slam = paper[(paper.table == "table1") & (paper.method == "SLAM (Full, Proposed)") & (paper.metric == "All")]
    assert slam.T10.item() == pytest.approx(23.6)
    assert len(paper[paper.table == "table2"]) == 8 * 3 * 2


def test_comparison_puts_paper_beside_ours(results):
    ours = table1(results)
    paper = load_paper_tables()
    both = comparison_table(ours, paper[paper.table == "table1"])
    assert f"All T10 ({PAPER_LABEL})" in both.columns
    assert both.loc[("No DA", "SLAM (Full, Proposed)"), f"All T10 ({PAPER_LABEL})"] == pytest.approx(23.6)
    assert np.isnan(both.loc[("No DA", "ACIL (original, one-hot)"), f"All T10 ({PAPER_LABEL})"])


def test_summary_table_metrics_and_status(results):
    summary = summary_table(results).set_index("method")
    lwf = summary.loc["LwF"]
    # Seen per task 0.3, 0.2, 0.1 (session mean) -> average incremental accuracy 20%
    assert lwf.avg_incremental_acc == pytest.approx(20.0)
    # matrix: a[t, j] = session-mean Seen of task t for j <= t -> forgetting 0.3-0.1, 0.2-0.1
    assert lwf.avg_forgetting == pytest.approx(100 * (0.2 + 0.1) / 2)
    assert lwf.backward_transfer == pytest.approx(-100 * (0.2 + 0.1) / 2)
    assert lwf.peak_memory_mb == pytest.approx(3.0)
    assert summary.loc["HAT"].status == "unavailable" and summary.loc["HAT"].note == "torch missing"


def test_markdown_report_has_both_tables(results, info):
    text = markdown_report(results, info, load_paper_tables())
    assert "## Table I" in text and "## Table II" in text
    assert "T01 (00-01)" in text and "Samples (training rows)" in text
    assert "±" in text  # two seeds: mean ± spread
    # three tasks are not the paper's ten: its NCLT columns stay out
    assert PAPER_LABEL not in text and "NCLT numbers are not shown" in text


def test_write_reports_files(tmp_path, results, info):
    written = write_reports(results, info, {"quick": True}, tmp_path, heatmap="SLAM (Full, Proposed) [Vanilla DA]")
    for name in ("table1.csv", "table2.csv", "table1_spread.csv", "sessions.csv", "summary.csv", "report.md", "results.json"):
        assert (tmp_path / name).is_file(), name
    for png in ("all_accuracy.png", "da_modes.png", "accuracy_matrix.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = pd.read_csv(tmp_path / "table1.csv")
    assert list(table.columns[:4]) == ["table", "da_mode", "method", "metric"]
    payload = json.loads((tmp_path / "results.json").read_text())
    by_id = {m["id"]: m for m in payload["methods"]}
    assert by_id["HAT"]["status"] == "unavailable"
    vanilla = by_id["Vanilla"]
    assert len(vanilla["runs"]) == 2
    assert np.asarray(vanilla["runs"][0]["accuracy_matrix_per_session"]).shape == (2, N_TASKS, N_TASKS)
    assert vanilla["metrics"]["average_incremental_accuracy"]["mean"] == pytest.approx(np.mean([0.5, 0.4, 0.3, 0.61, 0.51, 0.41]))
    assert set(payload["files"]) >= {"table1", "report", "accuracy_matrix_png"}
    assert written["results"] == tmp_path / "results.json"


def test_results_json_is_strict_with_one_task(tmp_path, info):
    record = RunRecord(np.array([[0.5, 0.5]]), np.array([[0.5, 0.5]]), np.full((2, 1, 1), 0.5), SESSIONS, 0.1, 0.1, 0)
    result = MethodResult("Vanilla", "Vanilla", "No DA", "variant", records=[record], seeds=[0])
    one = {**info, "n_tasks": 1, "headers": ["T01 (00-05)"], "samples": [60], "seeds": [0]}
    write_reports(from_method_results([result], 1, SESSIONS, [0]), one, {}, tmp_path)
    payload = json.loads((tmp_path / "results.json").read_text())  # forgetting is NaN -> null
    assert payload["methods"][0]["metrics"]["average_forgetting"]["mean"] is None


def test_paper_column_beside_our_rows(results, info):
    mean = table1(results)
    paper = load_paper_tables()
    shown = tables._with_paper_column(format_table(mean, None, info["headers"]), mean, paper[paper.table == "table1"])
    column = f"T10 ({PAPER_LABEL})"
    lwf_all = shown.index[(shown.Metric == "All")][0]  # LwF comes first, its All line second
    assert shown.loc[lwf_all, column] == "7.80"
    acil = shown.index[shown.Method == "ACIL (original, one-hot)"][0]
    assert shown.loc[acil, column] == ""  # no paper row for the reference


def test_table2_final_has_ours_and_paper_per_da_mode(results):
    frame = table2_final(results, load_paper_tables())
    assert list(frame.index) == ["Vanilla", "SLAM (Full, Proposed)"]
    assert frame.loc["SLAM (Full, Proposed)", f"Vanilla DA: {PAPER_LABEL} T10"] == pytest.approx(27.4)
    assert frame.loc["SLAM (Full, Proposed)", "No DA: ours T03"] == pytest.approx(50.0)
    assert np.isnan(frame.loc["Vanilla", "Vanilla DA: ours T03"])  # Vanilla ran without DA only


def test_session_table_keeps_each_session(results):
    frame = session_table(results)
    slam = frame[(frame.method == "SLAM (Full, Proposed)") & (frame.da_mode == "No DA") & (frame.metric == "Seen")]
    assert slam.session.tolist() == SESSIONS
    # session s1: 0.8 - 0.1 t, session s2: 0.2 lower
    np.testing.assert_allclose(slam[["T01", "T02", "T03"]].to_numpy(), [[80, 70, 60], [60, 50, 40]])


def test_tables_one_and_two_ignore_test_time_evaluations(results, aligned_results):
    for build in (table1, table2):
        pd.testing.assert_frame_equal(build(aligned_results), build(results))


def test_table3_rows_modes_and_values(aligned_results):
    frame = table3(aligned_results)
    assert list(frame.columns) == ["table", "da_mode", "test_time", "method", "metric", "T03"]
    assert set(frame.metric) == {"All"}
    lines = frame[["method", "da_mode", "test_time"]].values.tolist()
    # runs without training-time DA first, in Table I order; each run's test-time modes in order;
    # Vanilla and ACIL have no test-time evaluation here, so they are not in Table III
    assert lines == [
        ["LwF", "No DA", "none"],
        ["LwF", "No DA", "session"],
        ["LwF", "No DA", "causal"],
        ["SLAM (Full, Proposed)", "No DA", "none"],
        ["SLAM (Full, Proposed)", "No DA", "session"],
        ["SLAM (Full, Proposed)", "No DA", "causal"],
        ["SLAM (Full, Proposed)", "Vanilla DA", "none"],
        ["SLAM (Full, Proposed)", "Vanilla DA", "session"],
    ]
    # All after the last task = session-mean Seen there: level - 0.2 - 0.1 (the levels of the fixture)
    np.testing.assert_allclose(frame.T03.to_numpy(), [10, 15, 20, 50, 60, 55, 50, 40])
    table1_lwf = table1(aligned_results).query("method == 'LwF' and metric == 'All'")
    assert frame.T03.iloc[0] == pytest.approx(table1_lwf.T03.item())


def test_table3_final_has_one_column_per_test_time_mode(aligned_results):
    frame = table3_final(aligned_results)
    assert list(frame.columns) == ["none: All T03", "session: All T03", "causal: All T03"]
    assert list(frame.index) == ["LwF", "SLAM (Full, Proposed)", "SLAM (Full, Proposed) [Vanilla DA]"]
    # All after the last task = session-mean Seen there: level - 0.3
    assert frame.loc["SLAM (Full, Proposed)"].tolist() == pytest.approx([50.0, 60.0, 55.0])
    assert frame.loc["SLAM (Full, Proposed) [Vanilla DA]", "session: All T03"] == pytest.approx(40.0)
    assert np.isnan(frame.loc["SLAM (Full, Proposed) [Vanilla DA]", "causal: All T03"])
    assert table3_final(from_method_results(_method_results(), N_TASKS, SESSIONS, [0, 1])).empty


def test_reports_carry_table3(tmp_path, aligned_results, info):
    text = markdown_report(aligned_results, info, load_paper_tables())
    assert "## Table III — test-time alignment" in text and "session: All T03" in text
    assert "60.00 ± 0.00" in text  # two seeds in info: mean ± spread
    write_reports(aligned_results, info, {}, tmp_path)
    table = pd.read_csv(tmp_path / "table3.csv")
    assert len(table) == 8 and set(table.test_time) == {"none", "session", "causal"}
    assert (tmp_path / "table3_spread.csv").is_file()
    assert (tmp_path / "test_time.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    payload = json.loads((tmp_path / "results.json").read_text())
    by_id = {m["id"]: m for m in payload["methods"]}
    assert by_id["SLAM (Full, Proposed) [test-time causal]"]["test_time"] == "causal"
    assert by_id["SLAM (Full, Proposed)"]["test_time"] == "none"
    assert {"table3", "test_time_png"} <= set(payload["files"])
    sessions = pd.read_csv(tmp_path / "sessions.csv")
    assert set(sessions.test_time) == {"none", "session", "causal"}


def test_format_table_names_each_group_once(results):
    shown = format_table(table2(results), index=("method", "da_mode", "metric"))
    slam = shown.iloc[2:6]  # Vanilla's two lines come first
    # the DA mode is printed on the first line of its group only, as the method name
    assert slam["DA mode"].tolist() == ["No DA", "", "Vanilla DA", ""]
    assert slam["Method"].tolist() == ["SLAM (Full, Proposed)", "", "", ""]
