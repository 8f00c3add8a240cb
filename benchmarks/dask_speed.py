"""``python -m benchmarks dask-speed`` (or ``python -m benchmarks.dask_speed``): rows/s of ``dask_partial_fit`` against ``partial_fit``.

A seeded ``dask.array`` stream (default 10^6 x 384 in chunks of 50,000 rows, C = 100)
is learned three ways, for one-hot ACIL and for SLAM:

- in memory: one ``partial_fit`` per chunk, each chunk computed beforehand (the time
  counts the updates only);
- ``dask_partial_fit`` on a ``LocalCluster`` of ``--workers`` single-threaded worker
  processes, all chunks in ONE call, the array generated lazily on the workers (so
  every pass over the chunks generates them again);
- the same with the array persisted in the workers' memory first.

SLAM's first call fits its K-Means partition, which needs the rows in memory: every
SLAM run makes it in memory on the first chunk (not timed) and times the rest. One-hot
ACIL learns the same W whatever the split, which the report checks. The machine may be
shared: rerun before reading much into the ratios.
"""

import argparse
import logging
import sys
import time

import numpy as np

__all__ = ["build_parser", "main"]

METHODS = ("acil", "slam")


def _stream(n_rows, n_features, n_classes, chunk):
    import dask.array as da

    X = da.random.default_rng(0).standard_normal((n_rows, n_features), chunks=(chunk, n_features))
    y = da.random.default_rng(1).integers(0, n_classes, size=n_rows, chunks=chunk)
    return X, y


def _in_memory(make, X, y, classes, first_in_memory):
    import dask

    est, seconds = make(), 0.0
    for i in range(X.numblocks[0]):
        X_block, y_block = dask.compute(X.blocks[i], y.blocks[i], scheduler="threads")
        start = time.perf_counter()
        est.partial_fit(X_block, y_block, classes=classes)
        if not (first_in_memory and i == 0):
            seconds += time.perf_counter() - start
    return est, seconds


def _through_dask(make, X, y, classes, first_in_memory):
    import dask

    from sklearn_acil.distributed import dask_partial_fit

    est = make()
    if first_in_memory:
        est.partial_fit(*dask.compute(X.blocks[0], y.blocks[0]), classes=classes)
        X, y = X[X.chunks[0][0] :], y[X.chunks[0][0] :]
    start = time.perf_counter()
    dask_partial_fit(est, X, y, classes=classes)
    return est, time.perf_counter() - start


def _method_list(text):
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in METHODS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"choose from {', '.join(METHODS)}; got {text!r}")
    return names


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks dask-speed",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1].replace("``", ""),
        epilog="Needs dask[distributed] (pip install 'sklearn-acil[dask]').",
    )
    parser.add_argument("--rows", type=int, default=1_000_000, help="rows of the stream (default 1000000)")
    parser.add_argument("--features", type=int, default=384, help="width of the rows (default 384)")
    parser.add_argument("--classes", type=int, default=100, help="number of classes (default 100)")
    parser.add_argument("--chunk", type=int, default=50_000, help="rows per dask chunk (default 50000)")
    parser.add_argument("--workers", type=int, default=2, help="single-threaded worker processes (default 2)")
    parser.add_argument(
        "--methods", type=_method_list, default=list(METHODS), help="comma-separated, of acil, slam (default both)"
    )
    return parser


def main(argv=None):
    """Run the measurements and print one line per method and path; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if min(args.rows, args.features, args.classes, args.chunk, args.workers) < 1:
        parser.error("--rows, --features, --classes, --chunk and --workers must be positive.")

    from sklearn_acil import ACILClassifier, SLAMClassifier

    from distributed import Client, LocalCluster, wait

    makers = {
        "acil": (ACILClassifier, False),
        "slam": (lambda: SLAMClassifier(random_state=0), True),
    }
    classes = np.arange(args.classes)
    X, y = _stream(args.rows, args.features, args.classes, args.chunk)
    print(f"{args.rows} x {args.features} rows, C = {args.classes}, chunks of {args.chunk}", flush=True)
    with LocalCluster(
        n_workers=args.workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    ) as cluster, Client(cluster):
        X_kept, y_kept = X.persist(), y.persist()
        wait([X_kept, y_kept])
        paths = [
            ("in-memory partial_fit per chunk", _in_memory, X, y),
            (f"dask_partial_fit, {args.workers} workers, generated lazily", _through_dask, X, y),
            (f"dask_partial_fit, {args.workers} workers, persisted", _through_dask, X_kept, y_kept),
        ]
        for name in args.methods:
            make, first_in_memory = makers[name]
            timed_rows = args.rows - (args.chunk if first_in_memory else 0)
            learned = []
            for path, run, X_path, y_path in paths:
                est, seconds = run(make, X_path, y_path, classes, first_in_memory)
                learned.append(est)
                print(
                    f"{name:5s} {path:48s} {timed_rows / seconds:12,.0f} rows/s  ({seconds:7.1f} s)",
                    flush=True,
                )
            if name == "acil":
                # One-hot ACIL: the same W for one call per chunk and for one Dask call.
                reference = learned[0].coef_
                gap = max(np.abs(est.coef_ - reference).max() / np.abs(reference).max() for est in learned[1:])
                print(f"acil  max relative gap of W, Dask calls vs in-memory stream: {gap:.1e}")
            del learned
    return 0


if __name__ == "__main__":
    sys.exit(main())
