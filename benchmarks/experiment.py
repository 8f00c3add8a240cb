"""Run registry methods over seeds and aggregate what they did.

`run_methods` is the loop of ``python -m benchmarks``: one `run_protocol` per method
and seed, in this process or spread over several, progress bars over runs and
tasks, a failure in one method logged and recorded without stopping the others.
`MethodResult` holds one table row's runs (or why it has none); the reductions over
sessions and seeds are made once, by `results_table.from_method_results`.
"""

import dataclasses
import functools
import logging
import traceback
from dataclasses import dataclass, field

import numpy as np

from .protocol import run_protocol
from ._threads import limited_threads
from .registry import BuildContext

__all__ = ["MethodResult", "run_methods"]

logger = logging.getLogger(__name__)


@dataclass
class MethodResult:
    """One table row: its runs (one `RunRecord` per seed) or why it has none.

    Attributes
    ----------
    row : str
        Row name as in the paper's tables.
    row_id : str
        Row name qualified by the DA mode and the test-time mode (unique in a
        benchmark).
    da_mode, family : str
        See `Method`.
    status : {"ok", "failed", "unavailable"}
    error : str or None
        The exception (failed) or the missing dependency (unavailable).
    records : list of RunRecord
    seeds : list of int
    test_time : str
        One of `registry.TEST_TIME_MODES`: how the test sessions were aligned at
        evaluation (Table III); ``"none"`` rows are the Table I / II rows.
    """

    row: str
    row_id: str
    da_mode: str
    family: str
    status: str = "ok"
    error: str = None
    records: list = field(default_factory=list)
    seeds: list = field(default_factory=list)
    test_time: str = "none"

    @property
    def ok(self):
        return self.status == "ok" and bool(self.records)


def _run_one(method, rows, seed, stream, quick, projection_dim, n_threads, queue=None, report=None):
    """One method and seed: ``("ok", {(row, test_time): RunRecord})`` or ``("failed", message, traceback)``.

    Runs in a worker process when the runs are spread over several; ``queue`` then
    carries one item per finished task back to the parent's progress bar.
    """
    context = BuildContext(random_state=seed, quick=quick, n_features=stream.X_train.shape[1], projection_dim=projection_dim)
    predictors = method.evaluations(rows)
    final_only = method.final_evaluations(rows)
    if report is None and queue is not None:
        report = functools.partial(queue.put, 1)
    try:
        selection = None
        if method.select is not None:
            with limited_threads(n_threads):
                selection = method.select(stream, context)
            if selection is not None:
                context = dataclasses.replace(context, selected=dict(selection.best_params))
        # Build first: a torch learner imports torch, which the thread limit then covers.
        estimator = method.build(context)
        with limited_threads(n_threads):
            _warm_up(method.build(context), stream, predictors)
            if not method.in_place_table:
                return "ok", run_protocol(estimator, stream, predictors=predictors, final_only=final_only, progress=report)
            from . import place

            tracker = place.StateTracker(estimator, stream, report)
            records = run_protocol(estimator, stream, predictors=predictors, final_only=final_only, progress=tracker)
            place.evaluate_run(estimator, method, rows, stream, records, tracker.sizes, selection)
    except Exception as exc:  # one broken method must not lose the others' results
        return "failed", f"{type(exc).__name__}: {exc}", traceback.format_exc()
    return "ok", records


def _warm_up(estimator, stream, predictors, n_rows=64):
    """One untimed call on a few rows with a throw-away estimator.

    Lazy imports and first-call initialisation (torch's kernels, skorch's modules)
    would otherwise land in the first run's time of each process, several seconds
    under tracemalloc.
    """
    rows = np.flatnonzero(stream.task_rows(0))[:n_rows]
    estimator.partial_fit(stream.X_train[rows], stream.y_train[rows], classes=stream.classes)
    for predict in predictors.values():
        # 16 rows: a test-time SessionAligner passes a session of fewer than its
        # warm_up (10) rows unchanged and warns; the warm-up takes the aligned path.
        predict(estimator, stream.X_train[rows[:16]])


def _parallel_outcomes(jobs, n_jobs, tasks_bar):
    """Run ``jobs`` (``(key, args)``) on ``n_jobs`` processes; yield ``(key, outcome)`` as they finish."""
    import multiprocessing
    import threading

    from joblib import Parallel, delayed

    with multiprocessing.Manager() as manager:
        queue = manager.Queue()

        def listen():
            for item in iter(queue.get, None):
                tasks_bar.update(item)

        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        try:
            tagged = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                delayed(_tagged)(key, *args, queue) for key, args in jobs
            )
            yield from tagged
        finally:
            queue.put(None)
            listener.join()


def _tagged(key, *args):
    return key, _run_one(*args)


def run_methods(selection, stream, *, seeds=(0,), quick=False, projection_dim=384, progress=True, n_jobs=1, n_threads=1):
    """Run every selected method on ``stream`` for every seed.

    Parameters
    ----------
    selection : list of (Method, tuple of str)
        From `registry.select_rows`.
    stream : ClassIncrementalStream
    seeds : sequence of int
        One run per seed (``random_state`` of the projection and of the learner).
    quick : bool
        Passed to the builders (few epochs for the neural baselines).
    projection_dim : int
        JL target width (384 in the paper).
    progress : bool
        Show tqdm bars over runs and tasks on stderr; otherwise log one line per
        finished run (a redirected log gets no terminal escape codes).
    n_jobs : int
        Runs spread over this many processes (joblib); 1 runs them here, in order.
        Every run is seeded on its own, so the results do not depend on ``n_jobs``.
    n_threads : int
        BLAS / OpenMP / torch threads of each run (0: the libraries' defaults).

    Returns
    -------
    list of MethodResult
        One per selected row and test-time mode, in selection order; unavailable
        or failed methods have no records and say why.
    """
    from tqdm.auto import tqdm

    seeds = list(seeds)
    results, runs, jobs = [], {}, []
    for index, (method, rows) in enumerate(selection):
        row_results = {
            (row, mode): MethodResult(
                row, method.row_id(row, mode), method.da_mode, method.family, seeds=seeds, test_time=mode
            )
            for row in rows
            for mode in method.test_time_modes
        }
        results.extend(row_results.values())
        unavailable = method.unavailable
        if unavailable is not None:
            for result in row_results.values():
                result.status, result.error = "unavailable", unavailable
            continue
        runs[index] = (method, rows, row_results)
        jobs.extend(((index, seed), (method, rows, seed, stream, quick, projection_dim, n_threads)) for seed in seeds)

    runs_bar = tqdm(total=len(jobs), desc="runs", unit="run", position=0, disable=not progress)
    tasks_bar = tqdm(total=len(jobs) * len(stream.tasks), desc="tasks", unit="task", position=1, disable=not progress)
    outcomes = {}
    try:
        if n_jobs == 1 or len(jobs) <= 1:
            finished = ((key, _run_one(*args, report=tasks_bar.update)) for key, args in jobs)
        else:
            finished = _parallel_outcomes(jobs, n_jobs, tasks_bar)
        for done, (key, outcome) in enumerate(finished, 1):
            method, rows, _ = runs[key[0]]
            label = ", ".join(method.row_id(row) for row in rows)
            runs_bar.set_postfix_str(f"{label} (seed {key[1]})")
            runs_bar.update()
            if not progress and outcome[0] != "failed":
                logger.info("run %d/%d done: %s, seed %d", done, len(jobs), label, key[1])
            if outcome[0] == "failed":
                logger.error("%s failed on seed %d:\n%s", label, key[1], outcome[2])
            outcomes[key] = outcome
    finally:
        tasks_bar.close()
        runs_bar.close()

    for index, (method, rows, row_results) in runs.items():
        failures = [outcomes[(index, seed)] for seed in seeds if outcomes[(index, seed)][0] == "failed"]
        for result in row_results.values():
            if failures:
                result.status, result.error = "failed", failures[0][1]
            else:
                result.records = [outcomes[(index, seed)][1][result.row, result.test_time] for seed in seeds]
    return results
