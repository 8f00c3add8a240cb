"""``python -m benchmarks place-cost`` (or ``python -m benchmarks.place_cost``): what a place recognizer costs as the map grows.

The training frames of the default data (``make_lifelong_vpr(random_state=0)``,
15,000 x 1,024; ``--quick``: the small preset) are streamed, in the protocol's task
order, into the learners of Table IV that a user would weigh against each other:
the analytic place recognizer (when ``sklearn_acil`` has it) with its default
constants and with those Table IV chooses on the first test session
(`registry.Method.select`; the choice is made before the stream, not timed), the ACIL reference
(the paper's configuration: JL 384, one-hot) and kNN retrieval over the unprojected
descriptors with sklearn's brute force and (when ``faiss-cpu`` is installed) faiss,
each behind the ``SessionAligner`` it has in Table IV. At each stream length of
``--checkpoints`` (past the data's length the frames are streamed again, which
costs what new frames would) it measures, on one thread:

- query time per 1,000 frames of ``predict`` on the first test session (best of
  ``--repeats``: the fastest turn is the least disturbed by other work on a shared
  machine);
- state MB: the pickled size of the learner (`place.state_bytes`);
- update rows/s of one ``partial_fit`` of B = 2048 and of B = 32 frames on the
  learner itself (best of ``--repeats``); these rows join the stream, so the next
  length is reached sooner.

It is a sub-command, not part of the default run: the B = 2048 copies of a large
analytic state at several lengths cost more than the budget of ``python -m benchmarks``.
"""

import argparse
import dataclasses
import logging
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["build_parser", "main", "measure"]

logger = logging.getLogger(__name__)

BATCHES = (2048, 32)


def _learners(stream, random_state=0):
    """``{name: (build() -> learner or None, why not)}`` in report order."""
    from . import registry

    context = registry.BuildContext(random_state=random_state, n_features=int(stream.X_train.shape[1]))
    by_row = {row: method for method in registry.default_registry() for row in method.rows}
    learners = {}
    recognizer = by_row["Analytic place recognizer"]
    learners["analytic place recognizer"] = (lambda: recognizer.build(context), recognizer.unavailable)

    def chosen_on_validation():
        # Table IV's row: the constants chosen on the first test session (not timed here).
        selection = recognizer.select(stream, context)
        selected = None if selection is None else dict(selection.best_params)
        logger.info("validation choice: %s", selected)
        return recognizer.build(dataclasses.replace(context, selected=selected))

    learners["analytic place recognizer (validation choice)"] = (chosen_on_validation, recognizer.unavailable)
    reference = by_row[registry.REFERENCE_ROW]
    learners["ACIL (the paper's configuration)"] = (lambda: reference.build(context), None)
    knn = by_row["kNN retrieval k=1 (unprojected)"]
    learners["kNN sklearn brute (unprojected)"] = (lambda: knn.build(context), knn.unavailable)
    faiss_build = registry._streaming_builder("KNNRetrieval", {"metric": "cosine", "backend": "faiss"}, project=False)
    learners["kNN faiss (unprojected)"] = (lambda: faiss_build(context), knn.unavailable or _faiss_missing())
    return learners


def _faiss_missing():
    import importlib.util

    return None if importlib.util.find_spec("faiss") is not None else "faiss-cpu is not installed"


def _rows(stream, start, count):
    """``count`` training frames from position ``start`` of the streamed order, cycling past its end."""
    order = stream.streamed_order()
    index = order[np.arange(start, start + count) % order.size]
    return stream.X_train[index], stream.y_train[index]


def _best(function, repeats):
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def measure(stream, checkpoints, repeats=3, names=None):
    """One line per learner and stream length: query s / 1000 frames, state MB, update rows/s at each B.

    At each length the query time and the state are measured first, then
    ``repeats`` updates of each B are timed on the learner itself (a copy would
    hide or add costs: kNN's database buffer, trimmed by pickling, would be grown
    again by the first update), so the timed updates' rows join the stream.

    Returns
    -------
    list of dict
        ``learner, status, frames, query_s_per_1000, state_mb, rows_per_s_B2048,
        rows_per_s_B32``, or ``learner, status`` with the reason for a learner that
        cannot run here.
    """
    from .place import state_bytes

    X_query = stream.tests[stream.sessions[0]][0]
    lines = []
    for name, (build, missing) in _learners(stream).items():
        if names is not None and name not in names:
            continue
        if missing is not None:
            lines.append({"learner": name, "status": f"not run: {missing}"})
            continue
        learner, streamed = build(), 0
        for frames in checkpoints:
            while streamed < frames:  # reach the length in chunks of the larger B (not timed)
                X, y = _rows(stream, streamed, min(BATCHES[0], frames - streamed))
                learner.partial_fit(X, y, classes=stream.classes)
                streamed += y.size
            line = {"learner": name, "status": "ok", "frames": streamed}
            line["query_s_per_1000"] = 1000 * _best(lambda: learner.predict(X_query), repeats) / X_query.shape[0]
            line["state_mb"] = state_bytes(learner) / 2**20
            for batch in BATCHES:
                times = []
                for _ in range(repeats):
                    X, y = _rows(stream, streamed, batch)
                    started = time.perf_counter()
                    learner.partial_fit(X, y, classes=stream.classes)
                    times.append(time.perf_counter() - started)
                    streamed += batch
                line[f"rows_per_s_B{batch}"] = batch / min(times)
            lines.append(line)
            logger.info("%s at %d frames: %s", name, frames, {k: round(v, 3) for k, v in line.items() if isinstance(v, float)})
    return lines


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks place-cost",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1].replace("``", ""),
    )
    parser.add_argument("--quick", action="store_true", help="the small data preset and short stream lengths")
    parser.add_argument(
        "--checkpoints",
        default=None,
        help="comma-separated stream lengths in frames (default 2000,8000,15000,30000; --quick: 256,1024)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats of each measurement, the best kept (default 3)")
    parser.add_argument("--out", default="results", metavar="DIR", help="directory of place_cost.csv and place_cost.md")
    return parser


def _checkpoints(text, quick):
    if text is None:
        return (256, 1024) if quick else (2000, 8000, 15000, 30000)
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        values = ()
    if not values or min(values) < 1 or list(values) != sorted(values):
        raise argparse.ArgumentTypeError(f"--checkpoints takes increasing positive integers; got {text!r}")
    return values


def main(argv=None):
    """Run the measurements, write ``place_cost.csv`` and ``place_cost.md``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        checkpoints = _checkpoints(args.checkpoints, args.quick)
    except argparse.ArgumentTypeError as exc:
        parser.error(str(exc))
    if args.repeats < 1:
        parser.error("--repeats must be positive.")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    import pandas as pd

    from sklearn_acil.datasets import make_lifelong_vpr

    from ._threads import limited_threads
    from .protocol import stream_from_bunch

    params = {"random_state": 0} | ({"preset": "small"} if args.quick else {})
    stream = stream_from_bunch(make_lifelong_vpr(**params))
    with limited_threads(1):
        lines = measure(stream, checkpoints, args.repeats)
    table = pd.DataFrame.from_records(lines)
    if "frames" in table:
        table["frames"] = table["frames"].astype("Int64")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table.round(4).to_csv(out / "place_cost.csv", index=False)
    call = ", ".join(f"{k}={v!r}" for k, v in params.items())
    text = "\n".join(
        [
            "# Cost of a place recognizer as the stream grows",
            "",
            f"Data: `make_lifelong_vpr({call})`, {stream.y_train.size} training frames x {stream.X_train.shape[1]} "
            f"features, streamed in task order (again from the start past {stream.y_train.size}). One thread; best of "
            f"{args.repeats} turns; update = one `partial_fit` of B frames on the learner at that length (the timed "
            f"updates' rows join the stream); query = `predict` of the {_query_size(stream)} frames of test session {stream.sessions[0]}, per 1,000; "
            "state = pickled learner. Measured on a shared machine: noisy.",
            "",
            _shown(table).to_markdown(index=False, floatfmt=".4g"),
            "",
        ]
    )
    (out / "place_cost.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


def _shown(table):
    """The table as printed: update rates in whole rows/s (4 significant digits would print 1.2e+04)."""
    shown = table.copy()
    for column in [c for c in shown.columns if c.startswith("rows_per_s")]:
        shown[column] = shown[column].round().astype("Int64")
    return shown


def _query_size(stream):
    return stream.tests[stream.sessions[0]][0].shape[0]


if __name__ == "__main__":
    sys.exit(main())
