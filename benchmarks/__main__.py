"""``python -m benchmarks``: the paper's class-incremental experiment, and its sub-commands.

Usage::

    python -m benchmarks [run] [--quick] [--methods a,b] [--data digits | --features PATH] [--seeds N] [--out DIR]
        [--train-session S] [--test-sessions A,B] [--n-places N]
    python -m benchmarks speed [...]
    python -m benchmarks dask-speed [...]
    python -m benchmarks conformance [...]
    python -m benchmarks extract IMAGES_DIR OUT [...]
    python -m benchmarks posterior [...]
    python -m benchmarks open-set [...]
    python -m benchmarks place-cost [...]

``run`` is the default command. Each command has its own ``--help``; the commands
other than ``run`` live in their own modules (``benchmarks.speed``,
``benchmarks.dask_speed``, ``benchmarks.conformance``, ``benchmarks.extract``,
``benchmarks.posterior``, ``benchmarks.open_set``, ``benchmarks.place_cost``), which
also run as ``python -m benchmarks.<module>``.

The exit status of ``run`` is 0 when everything asked for ran, 1 when a method
failed, a method named in ``--methods`` could not run here or the built-in data could
not be made, 2 on bad input, found before any training: unknown names, an empty
``--methods``, an unwritable ``--out``, a ``--features`` table that is missing or that
the loader refuses (the message names the file and the problem), sessions it does not
have.

This module imports only the standard library and the registry until the run
starts, so that ``--help`` and ``--list`` answer at once; torch is imported only
when a neural method runs.
"""

import argparse
import importlib
import importlib.util
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

from . import registry

logger = logging.getLogger("benchmarks")

DEFAULT_DATA_SEED = 0
DATASETS = ("lifelong-vpr", "digits")

#: Command -> (one-line help, module whose ``main(argv)`` runs it); ``run`` is this module's.
COMMANDS = {
    "run": ("rerun the paper's class-incremental protocol (Tables I, II; test-time Table III); the default", None),
    "speed": ("streaming throughput and memory of the analytic update", "benchmarks.speed"),
    "dask-speed": ("rows/s of dask_partial_fit against in-memory partial_fit", "benchmarks.dask_speed"),
    "conformance": ("sklearn's check_estimator on every public estimator", "benchmarks.conformance"),
    "extract": ("a feature table from an image folder and a torch backbone", "benchmarks.extract"),
    "posterior": ("unlearning, novelty scores and reg chosen after the stream", "benchmarks.posterior"),
    "open-set": ("Table V: open-set scores on queries of places not visited yet", "benchmarks.open_set"),
    "place-cost": ("update rows/s, query time and memory of place recognizers as the map grows", "benchmarks.place_cost"),
}


def _add_run_arguments(parser):
    parser.add_argument("--quick", action="store_true", help="small data preset and few epochs (a first look, tests)")
    parser.add_argument(
        "--methods",
        help=(
            "comma-separated rows to run, as named in the tables ('SLAM (Full, Proposed)', "
            "'HACIL [Vanilla DA]'), by alias ('slam', 'slam[a-dda]', 'lwf', 'acil') or by group "
            "('analytic', 'baselines', 'table1', 'table2', 'table3', 'all'); default: all. --list shows every name"
        ),
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--data",
        choices=DATASETS,
        default="lifelong-vpr",
        help=(
            "built-in data: the generated lifelong-VPR stand-in (default; --quick: its small preset) or "
            "scikit-learn's real digits images in four shifted test sessions (load_digits_stream, 5 tasks)"
        ),
    )
    source.add_argument(
        "--features",
        metavar="PATH",
        help=(
            "your own feature table (Parquet, CSV or NPZ) instead of built-in data: columns session, split "
            "(train/test), timestamp, f0000 ... and place (integer or string labels) or the positions x, y, heading"
        ),
    )
    parser.add_argument(
        "--train-session",
        metavar="NAME",
        help="with --features: the session whose split == train rows are learned (default: the only one that has any)",
    )
    parser.add_argument(
        "--test-sessions",
        metavar="A,B,...",
        help="with --features: comma-separated sessions evaluated, in report order (default: every one with test rows)",
    )
    parser.add_argument(
        "--n-places",
        type=int,
        metavar="N",
        help="with --features and no place column: places quantized from the training positions (default: 100)",
    )
    parser.add_argument("--seeds", type=int, default=1, metavar="N", help="run seeds 0..N-1 and report mean and spread")
    parser.add_argument("--out", default="results", metavar="DIR", help="output directory (default: results)")
    parser.add_argument(
        "--tasks", type=int, metavar="T", help="number of tasks (default: the data's own, 10 for the default data)"
    )
    parser.add_argument(
        "--projection-dim",
        type=int,
        metavar="D",
        help="JL projection width (default: 384, the paper's d); data at most D wide is not projected",
    )
    parser.add_argument("--data-seed", type=int, default=DEFAULT_DATA_SEED, help="random_state of the built-in data")
    parser.add_argument(
        "--heatmap",
        metavar="METHOD",
        help="row whose accuracy matrix is plotted, a name or alias as --methods takes them (default: SLAM)",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="N",
        help="threads for BLAS, OpenMP and torch (default 1: fastest on a shared machine; 0: library defaults)",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="runs spread over N processes (default: the number of CPUs, %(default)s here); results do not depend on it",
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bars (they are shown only when stderr is a terminal; otherwise one log line per run)",
    )
    parser.add_argument("--list", action="store_true", help="list the available method names and exit")
    return parser


def build_parser():
    """The parser of ``python -m benchmarks`` with one sub-parser per command.

    The commands other than ``run`` take their arguments from their own module's
    parser: their sub-parsers here carry only the name and the one-line help, and
    everything after the command name is passed on (``parse_known_args``).
    """
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks",
        description="The benchmark of sklearn-acil. Without a command, 'run' is assumed.",
        epilog=(
            "'python -m benchmarks --quick' is 'python -m benchmarks run --quick'. "
            "Each command has its own --help: python -m benchmarks run --help, python -m benchmarks speed --help, ..."
        ),
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for name, (text, module) in COMMANDS.items():
        if module is None:
            _add_run_arguments(
                commands.add_parser(
                    name,
                    help=text,
                    description=(
                        "Rerun the paper's class-incremental protocol (Table I and II, and Table III: the same runs "
                        "with each test session aligned at test time) on built-in data or on your own feature table; "
                        "write tables, plots, report.md and results.json to --out."
                    ),
                )
            )
        else:
            commands.add_parser(name, help=text, add_help=False)
    return parser


def _with_default_command(argv):
    if argv and (argv[0] in COMMANDS or argv[0] in ("-h", "--help")):
        return argv
    return ["run", *argv]


def _load_bunch(args):
    from sklearn_acil import datasets

    if args.features:
        test_sessions = None if args.test_sessions is None else [s.strip() for s in args.test_sessions.split(",")]
        params = {"n_tasks": args.tasks or 10, "train_session": args.train_session, "test_sessions": test_sessions}
        if args.n_places is not None:
            params["n_places"] = args.n_places
        bunch = datasets.load_feature_table(args.features, **params)
        if args.n_places is not None and bunch.quantizer is None:
            logger.warning("--n-places %d is not used: %s has a place column.", args.n_places, args.features)
        if not bunch.has_positions:
            logger.info(
                "%s has no x, y positions: places come from its place column, and the metrics that measure "
                "distances between positions are skipped.",
                args.features,
            )
        return bunch, f"Features from `{args.features}`."
    if args.data == "digits":
        params = {"n_tasks": args.tasks or 5, "random_state": args.data_seed}
        bunch = datasets.load_digits_stream(**params)
        call = ", ".join(f"{k}={v!r}" for k, v in params.items())
        return bunch, (
            f"Data: scikit-learn's digits, `sklearn_acil.datasets.load_digits_stream({call})` — real 8x8 images "
            "(64 features, 10 classes) with four shifted test sessions; not NCLT."
        )
    params = {"random_state": args.data_seed}
    if args.quick:
        params["preset"] = "small"
    bunch = datasets.make_lifelong_vpr(**params)
    call = ", ".join(f"{k}={v!r}" for k, v in params.items())
    return bunch, (
        f"Data: generated lifelong-VPR stand-in, `sklearn_acil.datasets.make_lifelong_vpr({call})` — "
        "not NCLT (the NCLT images and DINOv2 weights are not available here)."
    )


def _print_tables(results, stream_info):
    from . import tables

    headers = stream_info["headers"]
    for title, build, index in (
        ("Table I (No DA)", tables.table1, ("method", "metric")),
        ("Table II (variant x DA mode)", tables.table2, ("method", "da_mode", "metric")),
    ):
        mean = build(results)
        if mean.empty:
            continue
        spread = build(results, spread=True) if len(results.seeds) > 1 else None
        print(f"\n{title}, accuracy (%) averaged over {len(results.sessions)} test sessions")
        print(tables.format_table(mean, spread, headers, index).to_string(index=False))
    final = tables.table3_final(results)
    if not final.empty:
        print("\nTable III (test-time alignment), All accuracy (%) after the last task")
        print(final.to_string())
    summary = tables.summary_table(results)
    print("\nSummary")
    print(summary.drop(columns=["note"]).round(2).to_string(index=False))


def _list_methods(methods):
    for method in methods:
        missing = registry.missing_modules(method)
        state = f"  (unavailable: {', '.join(missing)} not installed)" if missing else ""
        for row in method.rows:
            aliases = ", ".join(method.aliases.get(row, ()))
            print(f"{method.row_id(row)}  [{aliases}]{state}")
    print(f"groups: {', '.join(registry.group_names())}")


class UsageError(Exception):
    """A bad command line, found before any training (exit status 2)."""


def _check_numbers(args):
    if args.seeds < 1 or (args.tasks is not None and args.tasks < 1) or args.threads < 0 or args.jobs < 1:
        raise UsageError("--seeds, --tasks and --jobs must be positive, --threads at least 0.")
    if args.projection_dim is not None and args.projection_dim < 1:
        raise UsageError("--projection-dim must be positive.")
    if args.n_places is not None and args.n_places < 2:
        raise UsageError("--n-places must be at least 2.")
    given = [flag for flag, value in (("--train-session", args.train_session), ("--test-sessions", args.test_sessions),
                                      ("--n-places", args.n_places)) if value is not None]
    if given and not args.features:
        raise UsageError(f"{', '.join(given)} apply to --features PATH (your own table), not to built-in data.")
    if args.test_sessions is not None and not all(s.strip() for s in args.test_sessions.split(",")):
        raise UsageError(f"--test-sessions {args.test_sessions!r}: an empty session name.")


def _check_output_directory(out):
    """Create ``out`` and write a file into it now, rather than find it unwritable after the training.

    The reports replace ``out`` as a whole folder (see `report_files.write_reports`), so
    it may not be the working directory or a folder that holds it.
    """
    target = Path(out).resolve()
    if Path.cwd() == target or target in Path.cwd().parents:
        raise UsageError(
            f"--out {out}: the reports replace that folder whole, and it holds the working "
            "directory; name a folder of its own (the default is results)."
        )
    try:
        Path(out).mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc}).") from exc


def _check_features_file(path):
    if path is None:
        return
    if not Path(path).exists():
        raise UsageError(f"--features {path}: file not found.")
    if not Path(path).is_file():
        raise UsageError(f"--features {path}: not a file.")


def _selection(args, methods):
    """``(selection, heatmap row id)`` from --methods and --heatmap; UsageError for bad names."""
    names = None if args.methods is None else registry.split_method_list(args.methods)
    try:
        selection = registry.select_rows(methods, names)
        heatmap = None if args.heatmap is None else registry.resolve_row(methods, args.heatmap)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    if heatmap is not None:
        selected = {method.row_id(row) for method, rows in selection for row in rows}
        if heatmap not in selected:
            raise UsageError(f"--heatmap {args.heatmap!r} is {heatmap!r}, which --methods does not run.")
    return selection, heatmap


def run(args):
    """The main experiment; returns the exit status."""
    methods = registry.default_registry()
    if args.list:
        _list_methods(methods)
        return 0
    try:
        _check_numbers(args)
        selection, heatmap = _selection(args, methods)
        _check_features_file(args.features)
        _check_output_directory(args.out)
    except UsageError as exc:
        logger.error("%s", exc)
        return 2
    missing = [name for name in ("tqdm", "matplotlib", "tabulate") if importlib.util.find_spec(name) is None]
    if missing:
        logger.error("The benchmark needs %s: pip install 'sklearn-acil[bench]'.", ", ".join(missing))
        return 1
    status = 0
    names_given = args.methods is not None
    selection = [(method, rows, method.unavailable) for method, rows in selection]
    for method, rows, unavailable in selection:
        if unavailable is not None:
            if not names_given:
                logger.warning("Skipping %s: %s.", ", ".join(rows), unavailable)
            else:
                logger.error("Cannot run %s, asked for by --methods: %s.", ", ".join(rows), unavailable)
                status = 1
    from ._threads import limited_threads

    progress = not args.no_progress and sys.stderr.isatty()
    with limited_threads(args.threads):
        if not progress:
            return _run_selected(args, selection, status, heatmap, progress)
        from tqdm.contrib.logging import logging_redirect_tqdm

        with logging_redirect_tqdm():
            return _run_selected(args, selection, status, heatmap, progress)


def _projection_dim(args, n_features):
    """The JL width of the run; says so when the data is too narrow to be projected."""
    projection_dim = registry.BuildContext.projection_dim if args.projection_dim is None else args.projection_dim
    if n_features <= projection_dim:
        text = "%d features, at most --projection-dim %d: the rows are not projected."
        if args.projection_dim is None:
            logger.info(text, n_features, projection_dim)
        else:
            logger.warning(text, n_features, projection_dim)
    return projection_dim


def _dataset_name(args):
    """What the data is, for the report's rule on the paper's columns (`tables.paper_applies`)."""
    if args.features:
        return "features"
    if args.data == "lifelong-vpr" and args.quick:
        return "lifelong-vpr-small"
    return args.data


def _run_selected(args, selection, status, heatmap, progress):
    from . import report_files, tables
    from .experiment import run_methods
    from .protocol import stream_from_bunch
    from .results_table import from_method_results

    started = time.perf_counter()
    try:
        bunch, data_note = _load_bunch(args)
        stream = stream_from_bunch(bunch, n_tasks=args.tasks)
    except (OSError, ValueError, KeyError) as exc:
        # A table the loader refuses is bad input, like a bad flag; its message names the file.
        logger.error("Cannot load the data: %s", exc)
        return 2 if args.features else 1
    projection_dim = _projection_dim(args, int(stream.X_train.shape[1]))
    seeds = list(range(args.seeds))
    stream_info = {
        "data": data_note,
        "dataset": _dataset_name(args),
        "n_tasks": len(stream.tasks),
        "headers": tables.task_headers(stream.tasks, stream.classes),
        "samples": stream.task_sizes(),
        "sessions": stream.sessions,
        "test_rows": {s: int(stream.tests[s][1].size) for s in stream.sessions},
        "n_features": int(stream.X_train.shape[1]),
        "n_classes": int(stream.classes.size),
        "has_positions": bool(bunch.get("has_positions", True)),
        "seeds": seeds,
    }
    logger.info(
        "%d training rows, %d classes in %d tasks, %d test sessions, %d runs",
        stream.y_train.size,
        stream.classes.size,
        len(stream.tasks),
        len(stream.sessions),
        sum(reason is None for _, _, reason in selection) * len(seeds),
    )
    method_results = run_methods(
        [(method, rows) for method, rows, _ in selection],
        stream,
        seeds=seeds,
        quick=args.quick,
        projection_dim=projection_dim,
        progress=progress,
        n_jobs=args.jobs,
        n_threads=args.threads,
    )
    # Tables I-III hold the paper's methods only; the streaming family is Table IV's.
    paper_results = [r for r in method_results if r.family in registry.PAPER_FAMILIES]
    results = from_method_results(paper_results, len(stream.tasks), stream.sessions, seeds)  # every view reads this
    config = {
        "argv": sys.argv[1:],
        "quick": args.quick,
        "methods": args.methods,
        "data": None if args.features else args.data,
        "features": args.features,
        "seeds": seeds,
        "tasks": len(stream.tasks),
        "projection_dim": projection_dim,
        "data_seed": args.data_seed,
        "threads": args.threads,
        "jobs": args.jobs,
        "baseline_epochs": registry.QUICK_EPOCHS if args.quick else "each baseline's default",
        "total_wall_time_s": time.perf_counter() - started,
    }
    import pandas as pd

    from . import place

    unavailable = [
        (r.row_id, r.error) for r in method_results if r.family == registry.STREAMING_FAMILY and r.status != "ok" and r.test_time == "none"
    ]
    place_reports = {}

    def write_place_reports(folder):
        # Into the folder that replaces --out whole, with the other reports.
        last = stream_info["headers"][-1].split()[0]
        place_reports["written"] = place.write_place_reports(method_results, stream, folder, last, unavailable)
        return place_reports["written"]

    written = report_files.write_reports(results, stream_info, config, args.out, heatmap=heatmap, extra=write_place_reports)
    extra = place_reports.get("written", ({}, {}, []))
    _print_tables(results, stream_info)
    if extra[1]:
        print("\nTable IV (place recognition), after the last task")
        table4 = pd.DataFrame.from_records(extra[1]["table4"]["rows"]).drop(columns=["family"])
        print(table4.round(2).to_string(index=False))
    print(f"\nTotal wall time {config['total_wall_time_s']:.1f} s. Reports in {args.out}/: {', '.join(p.name for p in written.values())}")
    failed = [r.row_id for r in method_results if r.status == "failed"]
    if failed:
        logger.error("Failed: %s", ", ".join(failed))
        status = 1
    return status


def main(argv=None):
    """Entry point; returns the exit status (``python -m benchmarks`` exits with it)."""
    argv = _with_default_command(list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    module = COMMANDS[args.command][1]
    if module is not None:
        return importlib.import_module(module).main(rest)
    return run(parser.parse_args(argv))  # strict: an unknown option of run is a usage error


if __name__ == "__main__":
    sys.exit(main())
