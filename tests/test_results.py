"""The tidy results object and the views built from it: tables, the paper-column rule, plots, JSON."""

import json

import numpy as np
import pytest

from benchmarks import plots, results_json, tables
from benchmarks.experiment import MethodResult
from benchmarks.metrics import average_forgetting, average_incremental_accuracy, backward_transfer
from benchmarks.protocol import RunRecord
from benchmarks.registry import PROPOSED_ROW
from benchmarks.results_table import VALUE_COLUMNS, from_method_results

SESSIONS = ["a", "b"]


def _record(rng, n_tasks, fit_time=1.0):
    seen = rng.uniform(0.3, 1.0, size=(n_tasks, len(SESSIONS)))
    every = seen * np.linspace(0.2, 1.0, n_tasks)[:, None]
    matrix = rng.uniform(0.0, 1.0, size=(len(SESSIONS), n_tasks, n_tasks))
    return RunRecord(seen, every, matrix, SESSIONS, fit_time, 0.5, 3 * 2**20)


def _results(n_tasks=3, seeds=(0, 1), rows=None):
    """MethodResults with random records: a baseline, the reference, two variants, one unavailable row."""
    rng = np.random.default_rng(0)
    rows = rows or [
        ("Fine-tune", "Fine-tune", "No DA", "baseline"),
        ("ACIL (original, one-hot)", "ACIL (original, one-hot)", "No DA", "reference"),
        ("Vanilla", "Vanilla", "No DA", "variant"),
        (PROPOSED_ROW, PROPOSED_ROW, "No DA", "variant"),
        (PROPOSED_ROW, f"{PROPOSED_ROW} [Vanilla DA]", "Vanilla DA", "variant"),
    ]
    out = []
    for row, row_id, da_mode, family in rows:
        records = [_record(rng, n_tasks, fit_time=1.0 + seed) for seed in seeds]
        out.append(MethodResult(row, row_id, da_mode, family, records=records, seeds=list(seeds)))
    out.append(MethodResult("LwF", "LwF", "No DA", "baseline", status="unavailable", error="no torch", seeds=list(seeds)))
    return out


def test_frame_is_tidy_and_complete():
    method_results = _results()
    results = from_method_results(method_results, 3, SESSIONS, (0, 1))
    assert list(results.frame.columns) == VALUE_COLUMNS
    # per ok row and seed: 3 tasks x 2 sessions x (seen, all) + 3 x 2 x 3 matrix cells + 4 run values
    assert len(results.frame) == 5 * 2 * (12 + 18 + 4)
    # rows in registry order whatever the order given: baselines, the reference, the variants by DA mode
    assert results.rows.row_id.tolist() == [
        "Fine-tune", "LwF", "ACIL (original, one-hot)", "Vanilla", PROPOSED_ROW, f"{PROPOSED_ROW} [Vanilla DA]"
    ]
    assert results.rows.status.tolist() == ["ok", "unavailable", "ok", "ok", "ok", "ok"]
    assert results.rows.error.iloc[1] == "no torch"


def test_reductions_average_sessions_then_seeds():
    method_results = _results()
    results = from_method_results(method_results, 3, SESSIONS, (0, 1))
    slam = method_results[3]
    per_seed = np.array([r.seen.mean(axis=1) for r in slam.records])
    np.testing.assert_allclose(results.curve("seen").loc[PROPOSED_ROW], per_seed.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(results.curve("seen", spread=True).loc[PROPOSED_ROW], per_seed.std(axis=0, ddof=1), rtol=1e-12)
    matrices = np.array([r.matrix.mean(axis=0) for r in slam.records])
    np.testing.assert_allclose(results.matrix(PROPOSED_ROW), matrices.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(results.session_matrix(PROPOSED_ROW, 1, "b"), slam.records[1].matrix[1], rtol=1e-12)
    np.testing.assert_allclose(
        results.session_curve("all", PROPOSED_ROW).to_numpy(), np.mean([r.all for r in slam.records], axis=0), rtol=1e-12
    )
    # run-level metrics: per seed on the session-averaged curves and matrices, then mean and sd over seeds
    expected = {
        "average_incremental_accuracy": [average_incremental_accuracy(s) for s in per_seed],
        "average_forgetting": [average_forgetting(m) for m in matrices],
        "backward_transfer": [backward_transfer(m) for m in matrices],
        "fit_time_s": [1.0, 2.0],
        "wall_time_s": [1.5, 2.5],
        "peak_memory_mb": [3.0, 3.0],
    }
    scalars = results.scalar_metrics(PROPOSED_ROW)
    for name, values in expected.items():
        assert scalars[name] == pytest.approx((np.mean(values), np.std(values, ddof=1)), rel=1e-12, abs=1e-15), name


def test_one_seed_has_zero_spread():
    results = from_method_results(_results(seeds=(0,)), 3, SESSIONS, (0,))
    assert (results.curve("all", spread=True).to_numpy() == 0).all()


def test_tables_follow_registry_order_and_skip_rows_without_values():
    results = from_method_results(_results(), 3, SESSIONS, (0, 1))
    table1 = tables.table1(results)
    assert table1.method.unique().tolist() == ["Fine-tune", "ACIL (original, one-hot)", "Vanilla", PROPOSED_ROW]
    table2 = tables.table2(results)
    assert table2[["method", "da_mode"]].drop_duplicates().values.tolist() == [
        ["Vanilla", "No DA"],
        [PROPOSED_ROW, "No DA"],
        [PROPOSED_ROW, "Vanilla DA"],
    ]
    summary = tables.summary_table(results).set_index("method")
    assert summary.loc["LwF", "status"] == "unavailable" and summary.loc["LwF", "note"] == "no torch"
    assert summary.loc["Fine-tune", "fit_time_s"] == pytest.approx(1.5)


def _paper_run(n_tasks):
    rows = [("Fine-tune", "Fine-tune", "No DA", "baseline"), (PROPOSED_ROW, PROPOSED_ROW, "No DA", "variant")]
    return from_method_results(_results(n_tasks, rows=rows), n_tasks, SESSIONS, (0, 1))


def _info(dataset, n_tasks):
    return {
        "dataset": dataset,
        "n_tasks": n_tasks,
        "headers": [f"T{t + 1:02d}" for t in range(n_tasks)],
        "samples": [100] * n_tasks,
        "data": f"Data: {dataset}.",
    }


def test_paper_columns_on_the_embedded_data_with_ten_tasks():
    text = tables.markdown_report(_paper_run(10), _info("lifelong-vpr", 10), tables.load_paper_tables())
    assert f"T10 ({tables.PAPER_LABEL})" in text
    assert f"### Reference: {tables.PAPER_LABEL}" in text and "NCLT" in tables.PAPER_LABEL
    assert "numbers are not shown" not in text


@pytest.mark.parametrize(
    "dataset, n_tasks",
    [("lifelong-vpr", 5), ("lifelong-vpr-small", 10), ("lifelong-vpr-small", 5), ("digits", 10), ("features", 10)],
)
def test_paper_columns_absent_on_any_other_data(dataset, n_tasks):
    text = tables.markdown_report(_paper_run(n_tasks), _info(dataset, n_tasks), tables.load_paper_tables())
    assert tables.PAPER_LABEL not in text and "NCLT numbers are not shown" in text


def test_payload_is_strict_json_of_the_frame():
    method_results = _results()
    results = from_method_results(method_results, 3, SESSIONS, (0, 1))
    payload = json.loads(results_json.to_json(results_json.results_payload(results, {"n_tasks": 3}, {"seeds": [0, 1]})))
    ids = [m["id"] for m in payload["methods"]]
    assert ids == results.rows.row_id.tolist()
    slam = payload["methods"][4]
    assert slam["id"] == PROPOSED_ROW
    np.testing.assert_allclose(slam["runs"][1]["seen_per_session"], method_results[3].records[1].seen, rtol=1e-12)
    assert slam["runs"][0]["peak_memory_bytes"] == 3 * 2**20
    assert payload["methods"][1] == {
        "row": "LwF", "id": "LwF", "da_mode": "No DA", "test_time": "none", "family": "baseline",
        "status": "unavailable", "error": "no torch",
    }


def _lines(ax):
    return {line.get_label(): line for line in ax.get_lines()}


@pytest.mark.parametrize("seeds", [(0,), (0, 1, 2)])
def test_all_accuracy_plot_style(seeds):
    results = from_method_results(_results(n_tasks=5, seeds=seeds), 5, SESSIONS, seeds)
    fig = plots.all_accuracy_figure(results)
    ax = fig.axes[0]
    assert ax.get_xticks().tolist() == [1, 2, 3, 4, 5]  # whole tasks only
    lines = _lines(ax)
    assert list(lines) == ["Fine-tune", "ACIL (original, one-hot)", "Vanilla", PROPOSED_ROW]
    proposed = lines.pop(PROPOSED_ROW)
    assert all(proposed.get_linewidth() > line.get_linewidth() for line in lines.values())
    assert all(proposed.get_zorder() > line.get_zorder() for line in lines.values())
    fig.canvas.draw()
    legend_box = ax.get_legend().get_window_extent()
    assert legend_box.x0 >= ax.get_window_extent().x1  # outside the curves
    assert len(ax.collections) == (4 if len(seeds) > 1 else 0)  # one spread band per line
    fig.clf()


def test_plots_are_written_at_150_dpi(tmp_path):
    from PIL import Image

    results = from_method_results(_results(n_tasks=5), 5, SESSIONS, (0, 1))
    for path in (
        plots.plot_all_accuracy(results, tmp_path / "all.png"),
        plots.plot_da_modes(results, tmp_path / "da.png"),
        plots.plot_accuracy_matrix(results, PROPOSED_ROW, tmp_path / "matrix.png"),
    ):
        with Image.open(path) as image:
            assert image.info["dpi"] == pytest.approx((plots.DPI, plots.DPI), abs=0.5)
    assert plots.plot_all_accuracy(results, tmp_path / "none.png", da_mode="Analytic A-DDA") is None


def test_accuracy_matrix_title_clears_the_colour_bar():
    results = from_method_results(_results(n_tasks=5), 5, SESSIONS, (0, 1))
    fig = plots.accuracy_matrix_figure(results, f"{PROPOSED_ROW} [Vanilla DA]")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    title = fig._suptitle.get_window_extent(renderer)
    for ax in fig.axes:  # the matrix and the colour bar
        assert title.y0 >= ax.get_window_extent(renderer).y1 - 1
    fig.clf()


def test_a_new_metric_is_one_function_and_one_metric_columns_entry(monkeypatch, tmp_path):
    from benchmarks import metric_columns, metrics

    monkeypatch.setattr(metrics, "final_seen_drop", lambda seen: float(seen[0] - seen[-1]), raising=False)
    entry = metric_columns.Metric("final_seen_drop", "seen_drop", "seen", "final_seen_drop", "seen_drop: first minus last Seen")
    monkeypatch.setattr(metric_columns, "METRICS", (*metric_columns.METRICS, entry))
    method_results = _results()
    results = from_method_results(method_results, 3, SESSIONS, (0, 1))
    per_seed = np.array([r.seen.mean(axis=1) for r in method_results[3].records])
    drops = per_seed[:, 0] - per_seed[:, -1]
    summary = tables.summary_table(results)
    columns = list(summary.columns)
    assert columns.index("seen_drop") == columns.index("backward_transfer") + 1
    slam = summary[(summary.method == PROPOSED_ROW) & (summary.da_mode == "No DA")]
    assert slam.seen_drop.item() == pytest.approx(100 * drops.mean())
    payload = results_json.results_payload(results, {}, {})
    assert payload["methods"][4]["metrics"]["final_seen_drop"]["mean"] == pytest.approx(drops.mean())
    assert "seen_drop: first minus last Seen" in tables.markdown_report(results, _info("digits", 3))
