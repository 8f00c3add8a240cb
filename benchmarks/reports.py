"""Tables in the paper's two layouts and Table III, plots, the Markdown report and ``results.json``.

Table I: method rows (baselines, the ACIL reference, the eight variants without
domain alignment) x tasks, a Seen and an All line per method. Table II: each variant
in the three DA modes. Table III (ours, not the paper's): the same fitted learners
with each test session aligned at test time (``none`` / ``session`` / ``causal``).
Values are percentages. The paper's own numbers (NCLT) ship in
``benchmarks/data/paper_tables.csv`` and are printed beside Table I and II, labelled
as results on different data.
"""

import json
import platform
from importlib import resources

import numpy as np
import pandas as pd

from .registry import DA_MODES, DDA_MODE, TEST_TIME_MODES, VARIANT_ROWS

__all__ = [
    "PAPER_LABEL",
    "task_columns",
    "task_headers",
    "load_paper_tables",
    "table1",
    "table2",
    "table3",
    "table3_final",
    "session_table",
    "summary_table",
    "format_table",
    "comparison_table",
    "markdown_report",
    "plot_all_accuracy",
    "plot_accuracy_matrix",
    "plot_test_time",
    "results_payload",
    "write_reports",
]

PAPER_LABEL = "paper, NCLT — different data"
_METRICS = ("Seen", "All")
_BASELINE_ORDER = (
    "Fine-tune",
    "CL-SLAM (Expert)",
    "CL-SLAM (Generalizer)",
    "CLEAR",
    "DER/ER++",
    "HAT",
    "LwF",
    "PROL",
    "DualLoRA",
)


def task_columns(n_tasks):
    """Column names ``T01 .. Tnn`` (the paper's CSV columns)."""
    return [f"T{t + 1:02d}" for t in range(n_tasks)]


def task_headers(tasks, classes):
    """Column headers with class ranges, as the paper prints them: ``T01 (00-09)``.

    Ranges are positions in the sorted class list, so that labels of any type
    (strings from a user's table) give the same header.
    """
    position = {c: i for i, c in enumerate(np.asarray(classes).tolist())}
    width = max(2, len(str(len(position) - 1)))
    headers = []
    for t, task in enumerate(tasks):
        first, last = position[np.asarray(task)[0].item()], position[np.asarray(task)[-1].item()]
        headers.append(f"T{t + 1:02d} ({first:0{width}d}-{last:0{width}d})")
    return headers


def load_paper_tables():
    """The paper's Table I and II numbers (percent, NCLT), as one long DataFrame.

    Columns: ``table, da_mode, method, metric, T01 .. T10``.
    """
    with resources.files("benchmarks").joinpath("data/paper_tables.csv").open("r", encoding="utf-8") as handle:
        return pd.read_csv(handle)


def _ok(results):
    return [r for r in results if r.ok]


def _untouched(results):
    """The Table I / II evaluations: ok results without test-time alignment."""
    return [r for r in _ok(results) if r.test_time == "none"]


def _long_rows(result, table, spread):
    seen, all_ = result.seen(), result.all()
    pick = 1 if spread else 0
    return [
        {"table": table, "da_mode": result.da_mode, "method": result.row, "metric": "Seen", "values": 100 * seen[pick]},
        {"table": table, "da_mode": result.da_mode, "method": result.row, "metric": "All", "values": 100 * all_[pick]},
    ]


def _to_frame(rows, n_tasks):
    columns = task_columns(n_tasks)
    records = [{**{k: v for k, v in r.items() if k != "values"}, **dict(zip(columns, r["values"]))} for r in rows]
    return pd.DataFrame.from_records(records, columns=["table", "da_mode", "method", "metric", *columns])


def _table1_order(result):
    if result.family == "baseline":
        rank = _BASELINE_ORDER.index(result.row) if result.row in _BASELINE_ORDER else len(_BASELINE_ORDER)
        return (0, rank, result.row)
    if result.family == "reference":
        return (1, 0, result.row)
    rows = list(VARIANT_ROWS.values())
    return (2, rows.index(result.row) if result.row in rows else len(rows), result.row)


def table1(results, n_tasks, spread=False):
    """Table I: every No-DA row (baselines, ACIL reference, variants) x tasks.

    Parameters
    ----------
    results : list of MethodResult
    n_tasks : int
    spread : bool, default=False
        Return the spread over seeds instead of the mean.

    Returns
    -------
    DataFrame
        Long layout of ``paper_tables.csv``: ``table, da_mode, method, metric, T01..``,
        a Seen and an All line per method, in percent.
    """
    chosen = sorted((r for r in _untouched(results) if r.da_mode == "No DA"), key=_table1_order)
    return _to_frame([row for r in chosen for row in _long_rows(r, "table1", spread)], n_tasks)


def table2(results, n_tasks, spread=False):
    """Table II: each analytic variant in each DA mode x tasks (same layout as `table1`)."""
    variants = list(VARIANT_ROWS.values())
    chosen = sorted(
        (r for r in _untouched(results) if r.family == "variant" and r.da_mode in DA_MODES),
        key=lambda r: (variants.index(r.row), DA_MODES.index(r.da_mode)),
    )
    return _to_frame([row for r in chosen for row in _long_rows(r, "table2", spread)], n_tasks)


_TRAINING_DA_ORDER = (*DA_MODES, DDA_MODE)


def _table3_rows(results):
    """Ok results of the runs evaluated with test-time alignment, in Table III order.

    Runs without training-time DA first (in Table I's order), then those with it
    (SLAM in each DA mode); within a run, the test-time modes in `TEST_TIME_MODES` order.
    """
    ok = _ok(results)
    aligned_runs = {(r.row, r.da_mode) for r in ok if r.test_time != "none"}
    chosen = [r for r in ok if (r.row, r.da_mode) in aligned_runs]

    def order(r):
        da = _TRAINING_DA_ORDER.index(r.da_mode) if r.da_mode in _TRAINING_DA_ORDER else len(_TRAINING_DA_ORDER)
        return (da > 0, _table1_order(r), da, TEST_TIME_MODES.index(r.test_time))

    return sorted(chosen, key=order)


def table3(results, n_tasks, spread=False):
    """Table III: All accuracy after the last task of each run under each test-time mode.

    Every run that was evaluated with test-time alignment contributes its
    ``none`` evaluation (the Table I / II row) and its ``session`` and ``causal``
    ones, which are made after the last task only (where Seen equals All). The
    layout of `table1` with a ``test_time`` column, an All line per evaluation
    and the last task's column only.
    """
    last = task_columns(n_tasks)[-1]
    pick = 1 if spread else 0
    records = [
        {"table": "table3", "da_mode": r.da_mode, "test_time": r.test_time, "method": r.row, "metric": "All",
         last: 100 * r.all()[pick][-1]}
        for r in _table3_rows(results)
    ]
    return pd.DataFrame.from_records(records, columns=["table", "da_mode", "test_time", "method", "metric", last])


def _training_name(result):
    return result.row if result.da_mode == "No DA" else f"{result.row} [{result.da_mode}]"


def table3_final(results, n_tasks, spread=False):
    """Table III as printed: All after the last task, one line per run, one column per test-time mode."""
    chosen = _table3_rows(results)
    if not chosen:
        return pd.DataFrame()
    last = task_columns(n_tasks)[-1]
    pick = 1 if spread else 0
    names = list(dict.fromkeys(_training_name(r) for r in chosen))
    values = {(_training_name(r), r.test_time): 100 * r.all()[pick][-1] for r in chosen}
    modes = [m for m in TEST_TIME_MODES if any(r.test_time == m for r in chosen)]
    frame = pd.DataFrame(
        {f"{mode}: All {last}": [values.get((name, mode), np.nan) for name in names] for mode in modes},
        index=pd.Index(names, name="Method (training-time DA)"),
    )
    return frame.round(2)


def session_table(results, n_tasks):
    """Seen and All per test session (mean over seeds), long layout with a ``session`` column.

    Every evaluation has its lines, ``test_time`` telling Table III's apart.
    """
    columns = task_columns(n_tasks)
    records = []
    for r in _ok(results):
        for metric, values in (("Seen", r.session_seen()), ("All", r.session_all())):
            for s, session in enumerate(r.records[0].sessions):
                records.append(
                    {"da_mode": r.da_mode, "test_time": r.test_time, "method": r.row, "session": session, "metric": metric}
                    | dict(zip(columns, 100 * values[:, s]))
                )
    return pd.DataFrame.from_records(records, columns=["da_mode", "test_time", "method", "session", "metric", *columns])


def summary_table(results):
    """One line per row: final accuracies, the scalar metrics, time, memory, status.

    Accuracies and forgetting are percentages (points for forgetting and transfer).
    """
    records = []
    for r in results:
        record = {"method": r.row, "da_mode": r.da_mode, "test_time": r.test_time, "status": r.status}
        if r.ok:
            scalars = r.scalar_metrics()
            record.update(
                {
                    "final_seen": 100 * r.seen()[0][-1],
                    "final_all": 100 * r.all()[0][-1],
                    "avg_incremental_acc": 100 * scalars["average_incremental_accuracy"][0],
                    "avg_forgetting": 100 * scalars["average_forgetting"][0],
                    "backward_transfer": 100 * scalars["backward_transfer"][0],
                    "wall_time_s": scalars["wall_time_s"][0],
                    "fit_time_s": scalars["fit_time_s"][0],
                    "peak_memory_mb": scalars["peak_memory_mb"][0],
                }
            )
        else:
            record["note"] = r.error
        records.append(record)
    columns = [
        "method",
        "da_mode",
        "test_time",
        "final_seen",
        "final_all",
        "avg_incremental_acc",
        "avg_forgetting",
        "backward_transfer",
        "wall_time_s",
        "fit_time_s",
        "peak_memory_mb",
        "status",
        "note",
    ]
    return pd.DataFrame.from_records(records, columns=columns)


_DISPLAY_NAMES = {"method": "Method", "da_mode": "DA mode", "test_time": "Test-time alignment", "metric": "Metric"}


def format_table(mean, spread=None, headers=None, index=("method", "metric"), decimals=2):
    """Display form of a long table, in the paper's layout.

    One line per ``index`` tuple, with the index as leading columns and a name
    printed only on the first line of its group (the paper's multirow cells); cells
    are ``mean`` or ``mean ± spread``; ``headers`` renames the task columns.
    """
    columns = [c for c in mean.columns if c.startswith("T") and c[1:].isdigit()]
    shown = mean[columns].map(lambda v: f"{v:.{decimals}f}")
    if spread is not None:
        shown = shown + spread[columns].map(lambda v: f" ± {v:.{decimals}f}")
    if headers is not None:
        shown.columns = list(headers)
    keys = mean[list(index)].astype(str).reset_index(drop=True)
    # Decide every blank from the full names before blanking any: a blanked outer
    # name would make the inner group look new.
    repeated = []
    for depth in range(len(index) - 1):
        group = keys.iloc[:, : depth + 1].apply(tuple, axis=1)
        repeated.append(group.eq(group.shift()))
    for depth, mask in enumerate(repeated):
        keys.iloc[:, depth] = keys.iloc[:, depth].where(~mask, "")
    keys.columns = [_DISPLAY_NAMES.get(name, name) for name in index]
    return pd.concat([keys, shown.reset_index(drop=True)], axis=1)


def comparison_table(ours, paper):
    """Our T-last Seen/All and average incremental accuracy beside the paper's (percent).

    Rows of ours with no paper counterpart (the ACIL reference) get empty paper cells.
    """
    key = ["da_mode", "method"]
    columns = [c for c in ours.columns if c.startswith("T") and c[1:].isdigit()]
    paper_columns = [c for c in paper.columns if c.startswith("T") and c[1:].isdigit()]

    def condense(frame, cols, label):
        seen = frame[frame.metric == "Seen"].set_index(key)[cols]
        every = frame[frame.metric == "All"].set_index(key)[cols]
        return pd.DataFrame(
            {
                f"Seen {cols[-1]} ({label})": seen[cols[-1]],
                f"All {cols[-1]} ({label})": every[cols[-1]],
                f"avg incremental Seen ({label})": seen.mean(axis=1),
            }
        )

    paper = paper.drop_duplicates(subset=key + ["metric"])
    mine = condense(ours, columns, "ours")
    theirs = condense(paper, paper_columns, PAPER_LABEL)
    joined = mine.join(theirs, how="left")
    order = [c for pair in zip(mine.columns, theirs.columns) for c in pair]
    return joined[order].round(2)


def with_paper_column(shown, mean, paper, index=("method", "metric")):
    """``format_table`` output plus the paper's last-task value of the same row, labelled."""
    key = ["da_mode", "method", "metric"]
    last = [c for c in paper.columns if c.startswith("T") and c[1:].isdigit()][-1]
    lookup = paper.drop_duplicates(subset=key).set_index(key)[last]
    values = [lookup.get(tuple(row), np.nan) for row in mean[key].itertuples(index=False)]
    shown = shown.copy()
    shown[f"{last} ({PAPER_LABEL})"] = [("" if np.isnan(v) else f"{v:.2f}") for v in values]
    return shown


def table2_final(results, paper, n_tasks):
    """Table II condensed: All accuracy after the last task, variant x DA mode, ours beside the paper's."""
    ours = table2(results, n_tasks)
    if ours.empty:
        return pd.DataFrame()
    last, paper_last = task_columns(n_tasks)[-1], [c for c in paper.columns if c.startswith("T")][-1]
    mine = ours[ours.metric == "All"].pivot(index="method", columns="da_mode", values=last)
    theirs = paper[(paper.table == "table2") & (paper.metric == "All")].pivot(index="method", columns="da_mode", values=paper_last)
    variants = [v for v in VARIANT_ROWS.values() if v in mine.index]
    columns = {}
    for mode in DA_MODES:
        if mode in mine.columns:
            columns[f"{mode}: ours {last}"] = mine.loc[variants, mode].round(2)
            columns[f"{mode}: {PAPER_LABEL} {paper_last}"] = theirs.reindex(variants)[mode]
    frame = pd.DataFrame(columns)
    frame.index.name = "Method"
    return frame


def markdown_report(results, stream_info, paper=None):
    """The whole report as Markdown: Table I and II, ours and the paper's, Table III and the summary.

    Parameters
    ----------
    results : list of MethodResult
    stream_info : dict
        ``n_tasks``, ``headers`` (task column headers), ``samples`` (training rows
        per task), ``data`` (a sentence naming the data), ``seeds``.
    paper : DataFrame or None
        `load_paper_tables` output (None to leave the paper out).
    """
    n_tasks, headers = stream_info["n_tasks"], stream_info["headers"]
    seeds = stream_info["seeds"]
    multi = len(seeds) > 1
    lines = ["# Class-incremental benchmark", "", stream_info["data"], ""]
    lines += [
        f"Seeds: {', '.join(map(str, seeds))}" + (" (cells: mean ± sample standard deviation)." if multi else "."),
        "Accuracies in percent, averaged over the test sessions. Seen: test rows of the classes learned so far; "
        "All: every test row (classes not learned yet count as wrong).",
        "",
    ]
    samples = pd.DataFrame([stream_info["samples"]], index=["Samples (training rows)"], columns=headers)
    for name, build, index in (
        ("Table I — methods (No DA)", table1, ("method", "metric")),
        ("Table II — analytic variants x domain alignment", table2, ("method", "da_mode", "metric")),
    ):
        mean = build(results, n_tasks)
        if mean.empty:
            continue
        spread = build(results, n_tasks, spread=True) if multi else None
        shown = format_table(mean, spread, headers, index)
        reference = None
        if paper is not None:
            table_key = "table1" if build is table1 else "table2"
            reference = paper[paper.table == table_key]
            ours_keys = mean.set_index(["da_mode", "method"]).index
            reference = reference[reference.set_index(["da_mode", "method"]).index.isin(ours_keys)]
            if reference.empty:
                reference = None
            else:
                shown = with_paper_column(shown, mean, reference, index)
        lines += [f"## {name}", "", "### Ours", ""]
        if reference is not None:
            lines += [f"The last column is the paper's value after its last task ({PAPER_LABEL}).", ""]
        lines += [_markdown(shown, len(index)), "", samples.to_markdown(), ""]
        if build is table2 and paper is not None:
            final = table2_final(results, paper, n_tasks)
            lines += ["### All accuracy after the last task, by DA mode", "", final.to_markdown(floatfmt=".2f"), ""]
        if reference is not None:
            lines += [f"### Reference: {PAPER_LABEL}", ""]
            lines += [
                "The paper's own numbers on NCLT, for the shape of the curves and the ranking; "
                "they are not comparable number for number with ours.",
                "",
                _markdown(format_table(reference, None, None, index), len(index)),
                "",
                "### Side by side (last task)",
                "",
                comparison_table(mean, reference).reset_index().to_markdown(index=False, floatfmt=".2f"),
                "",
            ]
    lines += _table3_section(results, stream_info, multi)
    summary = summary_table(results)
    summary["note"] = summary["note"].astype(object).where(summary["note"].notna(), "")
    lines += ["## Summary metrics", "", _summary_note(), "", summary.to_markdown(index=False, floatfmt=".2f"), ""]
    return "\n".join(lines)


def _table3_section(results, stream_info, multi):
    n_tasks = stream_info["n_tasks"]
    mean = table3_final(results, n_tasks)
    if mean.empty:
        return []
    shown = mean.map(lambda v: "" if np.isnan(v) else f"{v:.2f}")
    if multi:
        spread = table3_final(results, n_tasks, spread=True)
        shown = shown + spread.map(lambda v: "" if np.isnan(v) else f" ± {v:.2f}")
    return [
        "## Table III — test-time alignment",
        "",
        "Not in the paper. The same fitted learners as above (one training run each), evaluated three ways: "
        "`none` gives each test session to the learner as it is (the Table I / II evaluation); `session` first "
        "standardizes the session with its own per-feature mean and variance and maps it onto those of every "
        "training row (`SessionAligner(mode=\"session\")`, the first pipeline step, before the projection); "
        "`causal` does the same frame by frame with the moments of the session's frames so far, as a robot can "
        "online (`mode=\"causal\"`; the first frames of a session, fewer than its `warm_up`, pass unchanged). "
        "Each predict call is one test session, its frames in time order; the neural baselines get the same "
        "aligned, projected rows. `session` and `causal` are evaluated after the last task only (their "
        "lines in `sessions.csv` are empty before it). "
        f"`{DDA_MODE}`: SLAM trained behind D-DA, whose style-truncated output is also used at inference.",
        "",
        "All accuracy after the last task:",
        "",
        shown.to_markdown(disable_numparse=True, colalign=("left",) + ("right",) * shown.shape[1]),
        "",
    ]


def _markdown(shown, n_keys):
    """A `format_table` frame as Markdown: text cells kept as formatted, numbers right-aligned."""
    align = ("left",) * n_keys + ("right",) * (shown.shape[1] - n_keys)
    return shown.to_markdown(index=False, disable_numparse=True, colalign=align)


def _summary_note():
    return (
        "final_*: after the last task; avg_incremental_acc: mean Seen over tasks (step 1 included); "
        "avg_forgetting: Chaudhry et al.; backward_transfer: mean of a[T, j] - a[j, j]; both on the "
        "session-averaged accuracy matrix, in points. wall_time_s: training plus evaluation after every task. "
        "peak_memory_mb: tracemalloc peak during the run (Python and numpy allocations; torch tensor storage "
        "is not traced, so neural rows are lower bounds). Timings come from a shared machine and are noisy."
    )


def _matplotlib():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_all_accuracy(results, path, da_mode="No DA", title=None):
    """All accuracy (percent) versus task, one line per method of ``da_mode``."""
    plt = _matplotlib()
    chosen = [r for r in _untouched(results) if r.da_mode == da_mode]
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.set_prop_cycle(color=plt.get_cmap("tab20").colors)
    for r in sorted(chosen, key=_table1_order):
        mean, spread = r.all()
        tasks = np.arange(1, mean.size + 1)
        style = "-" if r.family == "variant" else ("--" if r.family == "reference" else ":")
        ax.plot(tasks, 100 * mean, style, marker="o", markersize=3, label=r.row)
        if len(r.records) > 1:
            ax.fill_between(tasks, 100 * (mean - spread), 100 * (mean + spread), alpha=0.15)
    ax.set_xlabel("after task")
    ax.set_ylabel("All accuracy (%)")
    ax.set_title(title or f"All accuracy versus task ({da_mode})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_da_modes(results, path):
    """All accuracy versus task for each variant, one panel per variant, one line per DA mode."""
    plt = _matplotlib()
    shown = [r for r in _untouched(results) if r.family == "variant" and r.da_mode in DA_MODES]
    variants = [v for v in VARIANT_ROWS.values() if any(r.row == v for r in shown)]
    if not variants:
        return None
    cols = min(4, len(variants))
    rows = int(np.ceil(len(variants) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False, sharey=True)
    for ax, variant in zip(axes.flat, variants):
        for r in shown:
            if r.row == variant:
                mean = 100 * r.all()[0]
                ax.plot(np.arange(1, mean.size + 1), mean, marker="o", markersize=2, label=r.da_mode)
        ax.set_title(variant, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(variants) :]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=7)
    fig.supxlabel("after task")
    fig.supylabel("All accuracy (%)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_test_time(results, path):
    """All accuracy after the last task for each Table III run, one bar per test-time mode."""
    plt = _matplotlib()
    chosen = _table3_rows(results)
    if not chosen:
        return None
    names = list(dict.fromkeys(_training_name(r) for r in chosen))
    modes = [m for m in TEST_TIME_MODES if any(r.test_time == m for r in chosen)]
    final = {(_training_name(r), r.test_time): 100 * r.all()[0][-1] for r in chosen}
    height = 0.8 / len(modes)
    fig, ax = plt.subplots(figsize=(8, 0.9 + 0.32 * len(names) * len(modes) / 2))
    positions = np.arange(len(names))
    for k, mode in enumerate(modes):
        values = [final.get((name, mode), np.nan) for name in names]
        ax.barh(positions + (k - (len(modes) - 1) / 2) * height, values, height, label=mode)
    ax.set_yticks(positions, names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("All accuracy after the last task (%)")
    ax.set_title("Test-time alignment of each test session", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(title="test time", fontsize=7, title_fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_accuracy_matrix(result, path, headers=None):
    """Heatmap of the accuracy matrix a[t, j] (percent) of one method."""
    plt = _matplotlib()
    matrix = 100 * result.matrix()
    n = matrix.shape[0]
    # Tasks not learned yet (j > t) are blank: their classes are never predicted.
    shown = np.where(np.tril(np.ones((n, n), dtype=bool)), matrix, np.nan)
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * n, 0.8 + 0.5 * n))
    image = ax.imshow(shown, cmap="viridis", vmin=0, vmax=max(1.0, np.nanmax(shown)))
    for t in range(n):
        for j in range(n):
            if j <= t:
                ax.text(j, t, f"{matrix[t, j]:.0f}", ha="center", va="center", fontsize=7, color="w")
    labels = [f"T{t + 1:02d}" for t in range(n)]
    ax.set_xticks(range(n), labels, rotation=90, fontsize=7)
    ax.set_yticks(range(n), labels, fontsize=7)
    ax.set_xlabel("classes of task j")
    ax.set_ylabel("after task t")
    ax.set_title(f"Accuracy matrix: {result.row_id}", fontsize=9)
    fig.colorbar(image, ax=ax, label="accuracy (%)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _environment():
    import numpy
    import sklearn

    versions = {"python": platform.python_version(), "numpy": numpy.__version__, "scikit-learn": sklearn.__version__}
    try:
        import torch

        versions["torch"] = torch.__version__
    except ImportError:
        pass
    import os

    return {"versions": versions, "machine": platform.machine(), "cpu_count": os.cpu_count()}


def results_payload(results, stream_info, config):
    """Everything of a run as JSON-ready data (per seed, per session, per task)."""

    def clean(array):
        return np.asarray(array, dtype=float).tolist()

    methods = []
    for r in results:
        entry = {
            "row": r.row,
            "id": r.row_id,
            "da_mode": r.da_mode,
            "test_time": r.test_time,
            "family": r.family,
            "status": r.status,
        }
        if not r.ok:
            entry["error"] = r.error
            methods.append(entry)
            continue
        seen_mean, seen_spread = r.seen()
        all_mean, all_spread = r.all()
        entry.update(
            {
                "seen": {"mean": clean(seen_mean), "spread": clean(seen_spread)},
                "all": {"mean": clean(all_mean), "spread": clean(all_spread)},
                "accuracy_matrix": clean(r.matrix()),
                "metrics": {k: {"mean": v[0], "spread": v[1]} for k, v in r.scalar_metrics().items()},
                "runs": [
                    {
                        "seed": seed,
                        "seen_per_session": clean(rec.seen),
                        "all_per_session": clean(rec.all),
                        "accuracy_matrix_per_session": clean(rec.matrix),
                        "fit_time_s": rec.fit_time,
                        "predict_time_s": rec.predict_time,
                        "peak_memory_bytes": rec.peak_memory,
                    }
                    for seed, rec in zip(r.seeds, r.records)
                ],
            }
        )
        methods.append(entry)
    return {
        "config": config,
        "data": stream_info,
        "environment": _environment(),
        "memory_measure": "tracemalloc peak over the run (Python and numpy allocations; torch storage not traced)",
        "methods": methods,
    }


def _finite(value):
    """Replace NaN and infinities by None: strict JSON has no NaN (forgetting with one task is NaN)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


def write_reports(results, stream_info, config, out_dir, heatmap=None):
    """Write CSV, Markdown, PNG and ``results.json`` files into ``out_dir``.

    Returns
    -------
    dict of str -> pathlib.Path
        What was written, by kind.
    """
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_tasks = stream_info["n_tasks"]
    multi = len(stream_info["seeds"]) > 1
    written = {}
    for name, build in (("table1", table1), ("table2", table2), ("table3", table3)):
        mean = build(results, n_tasks)
        if mean.empty:
            continue
        mean.round(4).to_csv(out / f"{name}.csv", index=False)
        written[name] = out / f"{name}.csv"
        if multi:
            build(results, n_tasks, spread=True).round(4).to_csv(out / f"{name}_spread.csv", index=False)
            written[f"{name}_spread"] = out / f"{name}_spread.csv"
    session_table(results, n_tasks).round(4).to_csv(out / "sessions.csv", index=False)
    written["sessions"] = out / "sessions.csv"
    summary_table(results).round(4).to_csv(out / "summary.csv", index=False)
    written["summary"] = out / "summary.csv"
    (out / "report.md").write_text(markdown_report(results, stream_info, load_paper_tables()), encoding="utf-8")
    written["report"] = out / "report.md"
    if any(r.ok and r.da_mode == "No DA" for r in results):
        written["all_accuracy_png"] = plot_all_accuracy(results, out / "all_accuracy.png")
    if plot_da_modes(results, out / "da_modes.png") is not None:
        written["da_modes_png"] = out / "da_modes.png"
    if plot_test_time(results, out / "test_time.png") is not None:
        written["test_time_png"] = out / "test_time.png"
    chosen = _heatmap_result(results, heatmap)
    if chosen is not None:
        written["accuracy_matrix_png"] = plot_accuracy_matrix(chosen, out / "accuracy_matrix.png")
    payload = results_payload(results, stream_info, config)
    payload["files"] = {k: v.name for k, v in written.items()}
    text = json.dumps(_finite(payload), indent=1, default=_json_default, allow_nan=False)
    (out / "results.json").write_text(text, encoding="utf-8")
    written["results"] = out / "results.json"
    return written


def _heatmap_result(results, wanted):
    from .registry import normalize_name

    ok = _ok(results)
    if not ok:
        return None
    if wanted is not None:
        for r in ok:
            if normalize_name(wanted) in (normalize_name(r.row_id), normalize_name(r.row)):
                return r
    for r in ok:
        if r.row_id == VARIANT_ROWS["slam"]:
            return r
    return ok[0]
