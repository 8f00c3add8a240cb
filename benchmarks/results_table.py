"""The results of a benchmark run as one tidy table, built once after the runs.

`BenchmarkResults` holds ``frame``, one line per measured number::

    row_id, method, da_mode, test_time, family, seed, task, session, of_task, metric, value

- ``seen`` and ``all`` (fractions): after ``task`` (1-based), on ``session``;
- ``task_accuracy``: the accuracy matrix a[t, j], after ``task`` t on the classes of
  task ``of_task`` j, on ``session``;
- ``fit_time_s``, ``predict_time_s``, ``wall_time_s``, ``peak_memory_mb``: one per
  run (no task or session).

and ``rows``, one line per evaluated table row (also those that failed or could not
run, which have no values), in registry order. Every table, plot and JSON view of a
run is a function of this object: the helpers below (curves over tasks, per-session
curves, accuracy matrices, scalar metrics) reduce the frame in one place, sessions
first, then seeds.
"""

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .metrics import mean_and_spread
from . import metric_columns

__all__ = ["BenchmarkResults", "ROW_COLUMNS", "VALUE_COLUMNS", "from_method_results"]

#: Columns of ``BenchmarkResults.rows``.
ROW_COLUMNS = ["row_id", "method", "da_mode", "test_time", "family", "position", "status", "error"]
#: Columns of ``BenchmarkResults.frame``.
VALUE_COLUMNS = [
    "row_id",
    "method",
    "da_mode",
    "test_time",
    "family",
    "seed",
    "task",
    "session",
    "of_task",
    "metric",
    "value",
]
RUN_METRICS = ("fit_time_s", "predict_time_s", "wall_time_s", "peak_memory_mb")


@dataclass(frozen=True)
class BenchmarkResults:
    """A benchmark run: the tidy ``frame`` of values and the ``rows`` that were asked for.

    Attributes
    ----------
    frame : DataFrame
        `VALUE_COLUMNS`, one line per number (see the module docstring).
    rows : DataFrame
        `ROW_COLUMNS`, one line per evaluated row in registry order (``position``);
        ``status`` is ``ok``, ``failed`` or ``unavailable``, ``error`` why not ok.
    seeds : tuple of int
    sessions : tuple of str
        Test sessions in report order.
    n_tasks : int
    """

    frame: pd.DataFrame
    rows: pd.DataFrame
    seeds: tuple
    sessions: tuple
    n_tasks: int

    @property
    def ok_rows(self):
        """The rows that ran, in registry order."""
        return self.rows[self.rows.status == "ok"].reset_index(drop=True)

    def _per_seed(self, metric, row_ids=None):
        """``metric`` averaged over sessions: Series indexed by (row_id, seed, task)."""
        f = self.frame[self.frame.metric == metric]
        if row_ids is not None:
            f = f[f.row_id.isin(list(row_ids))]
        return f.groupby(["row_id", "seed", "task"], sort=False).value.mean()

    def curve(self, metric, row_ids=None, spread=False):
        """Per-task ``seen`` or ``all`` averaged over sessions, then over seeds.

        Returns a DataFrame indexed by row_id (in the order of ``rows``), one column
        per task (1..T): the mean over seeds, or with ``spread`` the sample standard
        deviation (0 for a row with one seed, as `metrics.mean_and_spread`).
        """
        grouped = self._per_seed(metric, row_ids).unstack("task").groupby(level="row_id", sort=False)
        if spread:
            # a row with one seed has no spread to estimate: 0, as metrics.mean_and_spread
            counts = grouped.count()
            out = grouped.std(ddof=1).where(counts > 1, 0.0).where(counts > 0)  # NaN where nothing was measured
        else:
            out = grouped.mean()
        order = [r for r in self.rows.row_id if r in out.index]
        return out.reindex(order)

    def session_curve(self, metric, row_id):
        """Per-task ``metric`` on each session, mean over seeds: DataFrame (task x session)."""
        f = self.frame[(self.frame.metric == metric) & (self.frame.row_id == row_id)]
        table = f.groupby(["task", "session"], sort=False).value.mean().unstack("session")
        return table[[s for s in self.sessions if s in table.columns]]

    def matrix(self, row_id, seed=None):
        """The accuracy matrix a[t, j] averaged over sessions (then over seeds unless ``seed``)."""
        f = self.frame[(self.frame.metric == "task_accuracy") & (self.frame.row_id == row_id)]
        if seed is not None:
            f = f[f.seed == seed]
        per_seed = f.groupby(["seed", "task", "of_task"]).value.mean()
        mean = per_seed.groupby(level=["task", "of_task"]).mean().unstack("of_task")
        return mean.reindex(index=range(1, self.n_tasks + 1), columns=range(1, self.n_tasks + 1)).to_numpy()

    def session_matrix(self, row_id, seed, session):
        """One run's accuracy matrix on one session."""
        f = self.frame[
            (self.frame.metric == "task_accuracy")
            & (self.frame.row_id == row_id)
            & (self.frame.seed == seed)
            & (self.frame.session == session)
        ]
        table = f.set_index(["task", "of_task"]).value.unstack("of_task")
        return table.reindex(index=range(1, self.n_tasks + 1), columns=range(1, self.n_tasks + 1)).to_numpy()

    def row_seeds(self, row_id):
        """The seeds that ran for one row, in order."""
        return sorted(int(seed) for seed in self.frame.loc[self.frame.row_id == row_id, "seed"].unique())

    def run_values(self, metric):
        """One value per run: Series indexed by (row_id, seed)."""
        f = self.frame[self.frame.metric == metric]
        return f.set_index(["row_id", "seed"]).value

    def scalar_metrics(self, row_id):
        """``{name: (mean, spread)}`` over seeds of the run-level metrics of one row.

        The `metric_columns.METRICS` (average incremental accuracy, forgetting, backward
        transfer), each computed per seed on the session-averaged Seen curve or
        accuracy matrix, then the times and peak memory.
        """
        seen = self._per_seed("seen", [row_id]).unstack("task").to_numpy()
        matrices = [self.matrix(row_id, seed) for seed in self.row_seeds(row_id)]
        inputs = {"seen": seen, "matrix": matrices}
        values = {metric.name: [metric.compute(v) for v in inputs[metric.of]] for metric in metric_columns.METRICS}
        runs = self.frame[(self.frame.row_id == row_id) & self.frame.metric.isin(RUN_METRICS)]
        for name in RUN_METRICS:
            values[name] = runs[runs.metric == name].sort_values("seed").value.to_numpy()
        return {name: tuple(float(v) for v in mean_and_spread(vals)) for name, vals in values.items()}


def _run_lines(record, seed, sessions, n_tasks):
    """The tidy lines of one `RunRecord` (without the row's descriptive columns)."""
    n_sessions = len(sessions)
    tasks = np.arange(1, n_tasks + 1)
    per_task = {
        "seed": seed,
        "task": np.repeat(tasks, n_sessions),
        "session": np.tile(np.asarray(sessions, dtype=object), n_tasks),
        "of_task": np.nan,
    }
    parts = [
        pd.DataFrame({**per_task, "metric": name, "value": np.asarray(values, dtype=float).ravel()})
        for name, values in (("seen", record.seen), ("all", record.all))
    ]
    # matrix[s, t, j] -> lines ordered by task, session, of_task
    matrix = np.asarray(record.matrix, dtype=float).transpose(1, 0, 2)
    parts.append(
        pd.DataFrame(
            {
                "seed": seed,
                "task": np.repeat(tasks, n_sessions * n_tasks),
                "session": np.tile(np.repeat(np.asarray(sessions, dtype=object), n_tasks), n_tasks),
                "of_task": np.tile(tasks, n_tasks * n_sessions).astype(float),
                "metric": "task_accuracy",
                "value": matrix.ravel(),
            }
        )
    )
    run = {
        "fit_time_s": record.fit_time,
        "predict_time_s": record.predict_time,
        "wall_time_s": record.wall_time,
        "peak_memory_mb": record.peak_memory / 2**20,
    }
    parts.append(
        pd.DataFrame(
            {"seed": seed, "task": np.nan, "session": None, "of_task": np.nan, "metric": list(run), "value": list(run.values())}
        )
    )
    return pd.concat(parts, ignore_index=True)


def from_method_results(method_results, n_tasks, sessions, seeds):
    """Build the `BenchmarkResults` of `experiment.run_methods`' output, once.

    Parameters
    ----------
    method_results : list of experiment.MethodResult
        Any order: ``rows`` is put in registry order (`registry.row_ranks`).
    n_tasks : int
    sessions : sequence of str
    seeds : sequence of int
    """
    from .registry import row_ranks

    ranks = row_ranks()
    rows, parts = [], []
    for index, result in enumerate(method_results):
        test_time = result.test_time
        rows.append(
            {
                "row_id": result.row_id,
                "method": result.row,
                "da_mode": result.da_mode,
                "test_time": test_time,
                "family": result.family,
                # registry order; a row the registry does not know keeps its place after them
                "position": ranks.get(result.row_id, len(ranks) + index),
                "status": result.status if result.status != "ok" or result.records else "failed",
                "error": result.error,
            }
        )
        if not result.ok:
            continue
        for seed, record in zip(result.seeds, result.records):
            lines = _run_lines(record, seed, list(sessions), n_tasks)
            lines.insert(0, "row_id", result.row_id)
            lines.insert(1, "method", result.row)
            lines.insert(2, "da_mode", result.da_mode)
            lines.insert(3, "test_time", test_time)
            lines.insert(4, "family", result.family)
            parts.append(lines)
    frame = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=VALUE_COLUMNS)
    frame["task"] = frame["task"].astype("Int64")
    frame["of_task"] = frame["of_task"].astype("Int64")
    frame["seed"] = frame["seed"].astype("int64")
    return BenchmarkResults(
        frame=frame[VALUE_COLUMNS],
        rows=pd.DataFrame.from_records(rows, columns=ROW_COLUMNS).sort_values("position", kind="stable").reset_index(drop=True),
        seeds=tuple(seeds),
        sessions=tuple(sessions),
        n_tasks=int(n_tasks),
    )
