"""Write a run's reports: CSV tables, ``report.md``, PNG plots and ``results.json``.

What they say lives in three modules, each a function of the one results object
(`results_table.BenchmarkResults`, built once after the runs): `tables` (the paper's
layouts and the Markdown report), `plots` (the figures) and `results_json` (the JSON
record and the environment). This module only decides which files a run gets and
writes them, all at once: into a new folder beside the output folder, swapped in
when complete, so that the output folder holds one whole run (or the previous one).
"""

import contextlib
import json
import os
import secrets
import shutil
from pathlib import Path

from . import plots, results_json, tables
from .registry import PROPOSED_ROW

__all__ = ["REPORT_FILES", "heatmap_row", "write_reports"]

#: Every file name `write_reports` may write. They belong to a run: a new run's
#: folder never takes one of them over from the previous run's (a table the new
#: run has no rows for must not stay behind from the old one), while any other
#: entry of the output folder (``speed.md`` of ``python -m benchmarks speed``, the
#: user's own files) is carried over into it.
REPORT_FILES = frozenset(
    [f"{name}{suffix}.csv" for name in ("table1", "table2", "table3") for suffix in ("", "_spread")]
    + ["sessions.csv", "summary.csv", "report.md", "results.json"]
    + ["all_accuracy.png", "da_modes.png", "test_time.png", "accuracy_matrix.png"]
    # Table IV (benchmarks.place).
    + ["table4.csv", "table4_candidates.npz", "memory_vs_stream.csv", "memory_crossings.csv"]
    + ["recall_at_n.png", "precision_recall.png", "memory_vs_stream.png"]
)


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
    extra : callable, default=None
        ``extra(folder) -> (files, payload, lines)``: reports of another module
        (`place.write_place_reports`) written into the same new folder, so that they
        are swapped in with the rest: its files by kind, its ``results.json``
        entries and the lines appended to ``report.md``.

    Returns
    -------
    dict of str -> pathlib.Path
        What was written, by kind.

    Notes
    -----
    The files are written into a new folder beside ``out_dir`` (``.NAME.writing-*``),
    which takes over the other entries of ``out_dir`` (hard links where the file
    system allows, else copies), and then replaces ``out_dir`` by two renames: the
    old folder aside (``.NAME.previous-*``), the new one in its place; the old one
    is then deleted. A failure or a Ctrl-C before the swap leaves ``out_dir`` as it
    was; one between the two renames puts the old folder back. Only a crash of
    the process itself (a kill, a power cut) between them can leave the previous
    run as ``.NAME.previous-*`` beside a missing ``out_dir``. Two runs writing the
    same ``out_dir`` at once each replace the folder whole, the last one winning.
    """
    out = Path(out_dir)
    with _swapped_in(out) as staging:
        written = _write_files(staging, results, stream_info, config, heatmap, extra)
    return {kind: out / path.name for kind, path in written.items()}


def _write_files(out, results, stream_info, config, heatmap, extra=None):
    """Write the run's files into the folder ``out``; return them by kind."""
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
    extra_files, extra_payload, extra_lines = extra(out) if extra is not None else ({}, {}, [])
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
    payload = results_json.results_payload(results, stream_info, config) | extra_payload
    payload["files"] = {k: v.name for k, v in written.items()}
    (out / "results.json").write_text(results_json.to_json(payload), encoding="utf-8")
    written["results"] = out / "results.json"
    return written


@contextlib.contextmanager
def _swapped_in(out):
    """A new empty folder beside ``out`` that replaces ``out`` when the block succeeds.

    ``out`` may be missing (it is then made) or a symbolic link (the folder it
    points to is replaced). If the block raises, the new folder is deleted and
    ``out`` is untouched.
    """
    target = Path(os.path.abspath(out)).resolve()
    target.parent.mkdir(parents=True, exist_ok=True)
    # mkdir, not mkdtemp: the folder gets the umask's mode, as a folder made by
    # hand would (mkdtemp's is 0700); the suffix is random, so the name is ours.
    suffix = secrets.token_hex(6)
    staging = target.parent / f".{target.name}.writing-{suffix}"
    staging.mkdir()
    try:
        yield staging
        if target.exists():
            shutil.copymode(target, staging)
            _carry_over(target, staging)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if not target.exists():
        os.rename(staging, target)
        return
    previous = target.parent / f".{target.name}.previous-{suffix}"
    os.rename(target, previous)
    try:
        os.rename(staging, target)
    except BaseException:
        os.rename(previous, target)
        shutil.rmtree(staging, ignore_errors=True)
        raise
    # The new run is in place: a folder left behind here would only waste space.
    shutil.rmtree(previous, ignore_errors=True)


def _carry_over(old, new):
    """Put into ``new`` every entry of ``old`` that is not a file of a run.

    Entries named in ``REPORT_FILES`` or in the old run's ``results.json`` are the
    old run's own and stay behind; the others (and the insides of folders) are
    hard-linked, or copied where the file system has no hard links.
    """
    own = REPORT_FILES | _recorded_files(old / "results.json")
    for entry in old.iterdir():
        if entry.name in own or (new / entry.name).exists():
            continue
        if entry.is_symlink():
            os.symlink(os.readlink(entry), new / entry.name)
        elif entry.is_dir():
            shutil.copytree(entry, new / entry.name, symlinks=True, copy_function=_link_or_copy)
        else:
            _link_or_copy(entry, new / entry.name)


def _recorded_files(results_json):
    """File names a run's ``results.json`` lists as its own (none if it is unreadable)."""
    try:
        files = json.loads(results_json.read_text(encoding="utf-8")).get("files", {})
        return {name for name in files.values() if isinstance(name, str)}
    except (OSError, ValueError, AttributeError):
        return set()


def _link_or_copy(source, destination):
    try:
        os.link(source, destination)
    except OSError:
        shutil.copy2(source, destination)
    return destination
