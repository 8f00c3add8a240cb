"""Tables in the paper's layouts and the Markdown report, as functions of `BenchmarkResults`.

Table I: method rows (baselines, the ACIL reference, the eight variants without
domain alignment) x tasks, a Seen and an All line per method. Table II: each variant
in the three DA modes. Table III (ours, not the paper's): the same fitted learners
with each test session aligned at test time (``none`` / ``session`` / ``causal``).
Values are percentages. Rows come in registry order (the
registry is the one source of names and order). The paper's own numbers (NCLT) ship
in ``benchmarks/data/paper_tables.csv``; they are set beside ours only when the run
used the embedded lifelong-VPR data with the paper's 10 tasks (`paper_applies`),
labelled as NCLT numbers, and are absent on any other data.
"""

from importlib import resources

import numpy as np
import pandas as pd

from . import metric_columns
from .registry import DA_MODES, DDA_MODE, VARIANT_ROWS

__all__ = [
    "PAPER_LABEL",
    "PAPER_TASKS",
    "task_columns",
    "task_headers",
    "load_paper_tables",
    "paper_applies",
    "table1",
    "table2",
    "table3",
    "table3_final",
    "session_table",
    "summary_table",
    "format_table",
    "comparison_table",
    "table2_final",
    "markdown_report",
]

PAPER_LABEL = "paper, NCLT — different data"
#: Tasks of the paper's tables; its columns are shown only beside a run with as many.
PAPER_TASKS = 10
#: ``stream_info["dataset"]`` of the embedded generated data at its default size.
EMBEDDED_DATASET = "lifelong-vpr"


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
        labels = np.asarray(task).tolist()  # Python scalars, whatever the label type (strings have no .item())
        first, last = position[labels[0]], position[labels[-1]]
        headers.append(f"T{t + 1:02d} ({first:0{width}d}-{last:0{width}d})")
    return headers


def load_paper_tables():
    """The paper's Table I and II numbers (percent, NCLT), as one long DataFrame.

    Columns: ``table, da_mode, method, metric, T01 .. T10``.
    """
    with resources.files("benchmarks").joinpath("data/paper_tables.csv").open("r", encoding="utf-8") as handle:
        return pd.read_csv(handle)


def paper_applies(stream_info):
    """Whether the paper's NCLT numbers may stand beside this run's.

    Only on the embedded lifelong-VPR data at its default size, cut into the paper's
    10 tasks: the generated stand-in is built to follow the paper's protocol, task for
    task. A user's table, the digits, the small ``--quick`` preset or another number
    of tasks would set T05 against T10 or a different problem against NCLT.
    """
    return stream_info.get("dataset") == EMBEDDED_DATASET and stream_info.get("n_tasks") == PAPER_TASKS


def _long(results, row_ids, table, spread, keys=("table", "da_mode", "method", "metric")):
    """Long layout of ``paper_tables.csv`` for ``row_ids``: a Seen and an All line each, percent."""
    columns = task_columns(results.n_tasks)
    if not row_ids:
        return pd.DataFrame(columns=[*keys, *columns])
    rows = results.rows.set_index("row_id")
    curves = {metric: results.curve(metric.lower(), row_ids, spread=spread) for metric in ("Seen", "All")}
    records = []
    for row_id in row_ids:
        for metric in ("Seen", "All"):
            values = 100 * curves[metric].loc[row_id].to_numpy()
            record = {"table": table, "metric": metric} | rows.loc[row_id, ["da_mode", "method", "test_time"]].to_dict()
            records.append({key: record[key] for key in keys} | dict(zip(columns, values)))
    return pd.DataFrame.from_records(records, columns=[*keys, *columns])


def _untouched(results):
    """Ok rows evaluated without test-time alignment (the Table I / II evaluations)."""
    ok = results.ok_rows
    return ok[ok.test_time == "none"]


def table1(results, spread=False):
    """Table I: every No-DA row (baselines, ACIL reference, variants) x tasks, in registry order.

    Parameters
    ----------
    results : BenchmarkResults
    spread : bool, default=False
        The spread over seeds instead of the mean.

    Returns
    -------
    DataFrame
        ``table, da_mode, method, metric, T01..``, a Seen and an All line per method, percent.
    """
    chosen = _untouched(results)
    chosen = chosen[chosen.da_mode == "No DA"].sort_values("position")
    return _long(results, list(chosen.row_id), "table1", spread)


def table2(results, spread=False):
    """Table II: each analytic variant in each DA mode x tasks (same layout as `table1`)."""
    chosen = _untouched(results)
    chosen = chosen[(chosen.family == "variant") & chosen.da_mode.isin(DA_MODES)]
    variants = list(VARIANT_ROWS.values())
    chosen = chosen.assign(
        order=[(variants.index(m), DA_MODES.index(d)) for m, d in zip(chosen.method, chosen.da_mode)]
    ).sort_values("order")
    return _long(results, list(chosen.row_id), "table2", spread)


def _table3_rows(results):
    """Ok rows of the runs evaluated with test-time alignment, in registry order.

    Registry order puts the runs without training-time DA first (Table I's order),
    then SLAM in each training-time DA mode; each run's ``none``, ``session``,
    ``causal`` evaluations follow one another.
    """
    ok = results.ok_rows
    aligned = {(m, d) for m, d, t in zip(ok.method, ok.da_mode, ok.test_time) if t != "none"}
    # A boolean array: an empty list would select no column of an empty frame
    # (a run of streaming methods only, which Tables I-III do not hold).
    keep = np.array([(m, d) in aligned for m, d in zip(ok.method, ok.da_mode)], dtype=bool)
    return ok[keep].sort_values("position")


def table3(results, spread=False):
    """Table III: All accuracy after the last task of each run under each test-time mode.

    Every run evaluated with test-time alignment contributes its ``none``
    evaluation (the Table I / II row) and its ``session`` and ``causal`` ones, which
    are made after the last task only (where Seen equals All). The layout of
    `table1` with a ``test_time`` column, an All line per evaluation and the last
    task's column only.
    """
    rows = _table3_rows(results)
    last = task_columns(results.n_tasks)[-1]
    columns = ["table", "da_mode", "test_time", "method", "metric", last]
    if rows.empty:
        return pd.DataFrame(columns=columns)
    final = (100 * results.curve("all", list(rows.row_id), spread=spread)).iloc[:, -1]
    frame = rows[["da_mode", "test_time", "method"]].assign(table="table3", metric="All")
    frame[last] = final.loc[list(rows.row_id)].to_numpy()
    return frame[columns].reset_index(drop=True)


def _training_name(method, da_mode):
    return method if da_mode == "No DA" else f"{method} [{da_mode}]"


def table3_final(results, spread=False):
    """Table III as printed: All after the last task, one line per run, one column per test-time mode."""
    rows = _table3_rows(results)
    if rows.empty:
        return pd.DataFrame()
    last = task_columns(results.n_tasks)[-1]
    final = (100 * results.curve("all", list(rows.row_id), spread=spread)).iloc[:, -1]
    names = [_training_name(m, d) for m, d in zip(rows.method, rows.da_mode)]
    values = {(name, mode): final[row_id] for name, mode, row_id in zip(names, rows.test_time, rows.row_id)}
    names = list(dict.fromkeys(names))
    modes = list(dict.fromkeys(rows.test_time))
    frame = pd.DataFrame(
        {f"{mode}: All {last}": [values.get((name, mode), np.nan) for name in names] for mode in modes},
        index=pd.Index(names, name="Method (training-time DA)"),
    )
    return frame.round(2)


def session_table(results):
    """Seen and All per test session (mean over seeds), long layout with a ``session`` column."""
    columns = task_columns(results.n_tasks)
    records = []
    for row in results.ok_rows.itertuples(index=False):
        for metric in ("Seen", "All"):
            per_session = results.session_curve(metric.lower(), row.row_id)
            for session in per_session.columns:
                records.append(
                    {"da_mode": row.da_mode, "test_time": row.test_time, "method": row.method, "session": session, "metric": metric}
                    | dict(zip(columns, 100 * per_session[session].to_numpy()))
                )
    return pd.DataFrame.from_records(records, columns=["da_mode", "test_time", "method", "session", "metric", *columns])


def _summary_columns():
    return [
        "method",
        "da_mode",
        "test_time",
        "final_seen",
        "final_all",
        *(metric.column for metric in metric_columns.METRICS),
        "wall_time_s",
        "fit_time_s",
        "peak_memory_mb",
        "status",
        "note",
    ]


def summary_table(results):
    """One line per row: final accuracies, the `metric_columns.METRICS`, time, memory, status.

    Accuracies and forgetting are percentages (points for forgetting and transfer).
    """
    seen, every = results.curve("seen"), results.curve("all")
    records = []
    for row in results.rows.itertuples(index=False):
        record = {"method": row.method, "da_mode": row.da_mode, "test_time": row.test_time, "status": row.status}
        if row.status == "ok":
            scalars = results.scalar_metrics(row.row_id)
            record.update(
                {
                    "final_seen": 100 * seen.loc[row.row_id].iloc[-1],
                    "final_all": 100 * every.loc[row.row_id].iloc[-1],
                    **{metric.column: 100 * scalars[metric.name][0] for metric in metric_columns.METRICS},
                    "wall_time_s": scalars["wall_time_s"][0],
                    "fit_time_s": scalars["fit_time_s"][0],
                    "peak_memory_mb": scalars["peak_memory_mb"][0],
                }
            )
        else:
            record["note"] = row.error
        records.append(record)
    return pd.DataFrame.from_records(records, columns=_summary_columns())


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
    repeated = [keys.iloc[:, : depth + 1].apply(tuple, axis=1) for depth in range(len(index) - 1)]
    repeated = [group.eq(group.shift()) for group in repeated]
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


def _with_paper_column(shown, mean, paper):
    """``format_table`` output plus the paper's last-task value of the same row, labelled."""
    key = ["da_mode", "method", "metric"]
    last = [c for c in paper.columns if c.startswith("T") and c[1:].isdigit()][-1]
    lookup = paper.drop_duplicates(subset=key).set_index(key)[last]
    values = [lookup.get(tuple(row), np.nan) for row in mean[key].itertuples(index=False)]
    shown = shown.copy()
    shown[f"{last} ({PAPER_LABEL})"] = [("" if np.isnan(v) else f"{v:.2f}") for v in values]
    return shown


def table2_final(results, paper=None):
    """Table II condensed: All after the last task, variant x DA mode; the paper's beside ours if given."""
    ours = table2(results)
    if ours.empty:
        return pd.DataFrame()
    last = task_columns(results.n_tasks)[-1]
    mine = ours[ours.metric == "All"].pivot(index="method", columns="da_mode", values=last)
    variants = [v for v in VARIANT_ROWS.values() if v in mine.index]
    theirs = None
    if paper is not None:
        paper_last = [c for c in paper.columns if c.startswith("T")][-1]
        theirs = paper[(paper.table == "table2") & (paper.metric == "All")].pivot(
            index="method", columns="da_mode", values=paper_last
        )
    columns = {}
    for mode in DA_MODES:
        if mode in mine.columns:
            columns[f"{mode}: ours {last}"] = mine.loc[variants, mode].round(2)
            if theirs is not None:
                columns[f"{mode}: {PAPER_LABEL} {paper_last}"] = theirs.reindex(variants)[mode]
    frame = pd.DataFrame(columns)
    frame.index.name = "Method"
    return frame


def _paper_rows(paper, table_key, mean):
    """The paper's lines of one table for the rows we ran, or None when there are none."""
    reference = paper[paper.table == table_key]
    ours_keys = mean.set_index(["da_mode", "method"]).index
    reference = reference[reference.set_index(["da_mode", "method"]).index.isin(ours_keys)]
    return None if reference.empty else reference


def markdown_report(results, stream_info, paper=None):
    """The whole report as Markdown: Table I and II (the paper's beside them where it applies), Table III, the summary.

    Parameters
    ----------
    results : BenchmarkResults
    stream_info : dict
        ``headers`` (task column headers), ``samples`` (training rows per task),
        ``data`` (a sentence naming the data), ``dataset`` and ``n_tasks`` (for
        `paper_applies`).
    paper : DataFrame or None
        `load_paper_tables` output. Shown only when `paper_applies`; otherwise the
        report says why it is absent.
    """
    headers = stream_info["headers"]
    multi = len(results.seeds) > 1
    if paper is not None and not paper_applies(stream_info):
        paper = None
    lines = ["# Class-incremental benchmark", "", stream_info["data"], ""]
    lines += [
        f"Seeds: {', '.join(map(str, results.seeds))}" + (" (cells: mean ± sample standard deviation)." if multi else "."),
        "Accuracies in percent, averaged over the test sessions. Seen: test rows of the classes learned so far; "
        "All: every test row (classes not learned yet count as wrong).",
        "",
    ]
    if paper is None:
        lines += [
            "The paper's NCLT numbers are not shown: they stand beside ours only on the embedded lifelong-VPR "
            f"data at its default size with the paper's {PAPER_TASKS} tasks.",
            "",
        ]
    samples = pd.DataFrame([stream_info["samples"]], index=["Samples (training rows)"], columns=headers)
    for name, build, index, table_key in (
        ("Table I — methods (No DA)", table1, ("method", "metric"), "table1"),
        ("Table II — analytic variants x domain alignment", table2, ("method", "da_mode", "metric"), "table2"),
    ):
        mean = build(results)
        if mean.empty:
            continue
        spread = build(results, spread=True) if multi else None
        shown = format_table(mean, spread, headers, index)
        reference = None if paper is None else _paper_rows(paper, table_key, mean)
        if reference is not None:
            shown = _with_paper_column(shown, mean, reference)
        lines += [f"## {name}", "", "### Ours", ""]
        if reference is not None:
            lines += [f"The last column is the paper's value after its last task ({PAPER_LABEL}).", ""]
        lines += [_markdown(shown, len(index)), "", samples.to_markdown(), ""]
        if table_key == "table2":
            final = table2_final(results, paper)
            lines += ["### All accuracy after the last task, by DA mode", "", final.to_markdown(floatfmt=".2f"), ""]
        if reference is not None:
            lines += [
                f"### Reference: {PAPER_LABEL}",
                "",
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
    lines += _table3_section(results, multi)
    summary = summary_table(results)
    summary["note"] = summary["note"].astype(object).where(summary["note"].notna(), "")
    lines += ["## Summary metrics", "", _summary_note(), "", summary.to_markdown(index=False, floatfmt=".2f"), ""]
    return "\n".join(lines)


def _table3_section(results, multi):
    mean = table3_final(results)
    if mean.empty:
        return []
    shown = mean.map(lambda v: "" if np.isnan(v) else f"{v:.2f}")
    if multi:
        spread = table3_final(results, spread=True)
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
        "final_*: after the last task; "
        + "; ".join(metric.description for metric in metric_columns.METRICS)
        + ". wall_time_s: training plus evaluation after every task. "
        "peak_memory_mb: tracemalloc peak during the run (Python and numpy allocations; torch tensor storage "
        "is not traced, so neural rows are lower bounds). Timings come from a shared machine and are noisy."
    )
