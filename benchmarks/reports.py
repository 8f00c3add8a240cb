"""Write a run's reports: CSV tables, ``report.md``, PNG plots and ``results.json``.

What they say lives in three modules, each a function of the one results object
(`results.BenchmarkResults`, built once after the runs): `tables` (the paper's
layouts and the Markdown report), `plots` (the figures) and `record` (the JSON
record and the environment). This module only decides which files a run gets and
writes them.
"""

from pathlib import Path

from . import plots, record, tables
from .registry import PROPOSED_ROW

__all__ = ["heatmap_row", "write_reports"]


def heatmap_row(results, wanted=None):
    """The row id whose accuracy matrix is plotted: ``wanted`` if it ran, else SLAM, else the first row.

    ``wanted`` is a row id, as `registry.resolve_row` gives it from ``--heatmap``.
    Returns None when no row ran.
    """
    ok = list(results.ok_rows.row_id)
    for candidate in (wanted, PROPOSED_ROW):
        if candidate in ok:
            return candidate
    return ok[0] if ok else None


def write_reports(results, stream_info, config, out_dir, heatmap=None, extra=None):
    """Write CSV, Markdown, PNG and ``results.json`` files into ``out_dir``.

    Parameters
    ----------
    results : BenchmarkResults
    stream_info : dict
        The data description (``data``, ``dataset``, ``n_tasks``, ``headers``,
        ``samples``, ``sessions``, ...), copied into ``results.json``.
    config : dict
        The run's configuration, copied into ``results.json``.
    out_dir : path-like
    heatmap : str, default=None
        Row id of the accuracy-matrix plot (see `heatmap_row`).
    extra : (dict, dict, list of str), default=None
        Reports written by another module (`place.write_place_reports`): its files
        by kind, its ``results.json`` entries and the lines appended to ``report.md``.

    Returns
    -------
    dict of str -> pathlib.Path
        What was written, by kind.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    multi = len(results.seeds) > 1
    written = {}

    def save_csv(name, frame):
        frame.round(4).to_csv(out / f"{name}.csv", index=False)
        written[name] = out / f"{name}.csv"

    for name, build in (("table1", tables.table1), ("table2", tables.table2), ("table3", tables.table3)):
        mean = build(results)
        if mean.empty:
            continue
        save_csv(name, mean)
        if multi:
            save_csv(f"{name}_spread", build(results, spread=True))
    save_csv("sessions", tables.session_table(results))
    save_csv("summary", tables.summary_table(results))
    extra_files, extra_payload, extra_lines = extra if extra is not None else ({}, {}, [])
    report = tables.markdown_report(results, stream_info, tables.load_paper_tables())
    (out / "report.md").write_text("\n".join([report, *extra_lines]), encoding="utf-8")
    written["report"] = out / "report.md"
    for name, path in (
        ("all_accuracy_png", plots.plot_all_accuracy(results, out / "all_accuracy.png")),
        ("da_modes_png", plots.plot_da_modes(results, out / "da_modes.png")),
        ("test_time_png", plots.plot_test_time(results, out / "test_time.png")),
    ):
        if path is not None:
            written[name] = path
    chosen = heatmap_row(results, heatmap)
    if chosen is not None:
        written["accuracy_matrix_png"] = plots.plot_accuracy_matrix(results, chosen, out / "accuracy_matrix.png")
    written.update(extra_files)
    payload = record.results_payload(results, stream_info, config) | extra_payload
    payload["files"] = {k: v.name for k, v in written.items()}
    (out / "results.json").write_text(record.to_json(payload), encoding="utf-8")
    written["results"] = out / "results.json"
    return written
