"""The class-incremental protocol: what is trained and evaluated, and when.

Classes are split into tasks in label order; a learner gets one ``partial_fit`` per
task on the training session's rows of that task, with every class of the stream
declared; after each task it predicts every test session, one session per call with
its frames in time order (as a robot meets them), and the predictions become Seen /
All accuracies and a row of the accuracy matrix.
"""

import logging
import time
import tracemalloc
from dataclasses import dataclass, field

import numpy as np

from .metrics import all_accuracy, mean_over_sessions, seen_accuracy, task_accuracies

__all__ = ["ClassIncrementalStream", "RunRecord", "split_tasks", "stream_from_bunch", "run_protocol"]

logger = logging.getLogger(__name__)


def split_tasks(classes, n_tasks):
    """Split classes, in sorted label order, into ``n_tasks`` consecutive tasks.

    Sizes differ by at most one class when ``n_tasks`` does not divide the number of
    classes (earlier tasks get the extra class, as ``numpy.array_split`` does).

    Examples
    --------
    >>> [t.tolist() for t in split_tasks([3, 1, 2, 0, 4], 2)]
    [[0, 1, 2], [3, 4]]
    """
    classes = np.unique(np.asarray(classes))
    if not 1 <= n_tasks <= classes.size:
        raise ValueError(f"n_tasks must be between 1 and the number of classes ({classes.size}); got {n_tasks}.")
    return [np.asarray(part) for part in np.array_split(classes, n_tasks)]


@dataclass
class ClassIncrementalStream:
    """Training rows, test sessions and the task split of one benchmark.

    Attributes
    ----------
    X_train, y_train : ndarray
        Rows of the training session.
    tests : dict of str -> (ndarray, ndarray)
        ``{session: (X, y)}`` for every test session, in report order, each
        session's rows in time order (`stream_from_bunch` sorts them): the
        protocol hands each session to the learner as one sequence.
    tasks : list of ndarray
        The classes of each task.
    classes : ndarray
        Every class of the stream, declared on each ``partial_fit``.
    train_positions : ndarray of shape (n_train, 2) or None
        The ``x, y`` of each training row, when the data has positions (the
        place-recognition table reads them; the protocol does not).
    test_positions : dict of str -> ndarray of shape (n_rows, 2), or None
        The same for each test session, rows in the order of ``tests``.
    """

    X_train: np.ndarray
    y_train: np.ndarray
    tests: dict
    tasks: list
    classes: np.ndarray = field(default=None)
    train_positions: np.ndarray = field(default=None)
    test_positions: dict = field(default=None)

    def __post_init__(self):
        if self.classes is None:
            self.classes = np.unique(np.concatenate(self.tasks))

    @property
    def sessions(self):
        return list(self.tests)

    @property
    def has_positions(self):
        """Whether every training and test row has a finite position."""
        return self.train_positions is not None and self.test_positions is not None

    def streamed_order(self):
        """Indices of the training rows in the order `run_protocol` streams them (task by task)."""
        return np.concatenate([np.flatnonzero(self.task_rows(t)) for t in range(len(self.tasks))])

    def task_rows(self, t):
        """Boolean mask of the training rows of task ``t``."""
        return np.isin(self.y_train, self.tasks[t])

    def task_sizes(self):
        """Training rows per task (the paper's "Samples" row)."""
        return [int(self.task_rows(t).sum()) for t in range(len(self.tasks))]


def stream_from_bunch(bunch, n_tasks=None):
    """Build the stream from a lifelong-VPR ``Bunch`` (generated or loaded).

    The training rows are the train session's ``split == "train"`` rows; each test
    session contributes its ``split == "test"`` rows, sorted by the frame's
    ``timestamp`` column (a stable sort: rows with equal timestamps, or all rows
    of a frame without that column, keep the Bunch's order). Tasks are the classes
    of the training rows cut into ``n_tasks`` in label order; None takes the
    Bunch's own ``task_classes`` when it has them, else 10 tasks.

    Positions (the frame's ``x`` and ``y``) are carried when every training and
    test row has finite ones; otherwise (the digits have none) the stream has no
    positions.
    """
    frame = bunch.frame
    X = np.asarray(bunch.data)
    y = np.asarray(bunch.target)
    session = frame["session"].astype(str).to_numpy()
    split = frame["split"].astype(str).to_numpy()
    train = (session == str(bunch.train_session)) & (split == "train")
    if not train.any():
        raise ValueError(f"No training rows: session {bunch.train_session!r} has no split == 'train' rows.")
    timestamp = frame["timestamp"].to_numpy() if "timestamp" in frame else np.zeros(len(frame))
    positions = _positions(frame)
    tests, test_positions = {}, {}
    for name in bunch.test_sessions:
        rows = np.flatnonzero((session == str(name)) & (split == "test"))
        if not rows.size:
            raise ValueError(f"Test session {name!r} has no split == 'test' rows.")
        rows = rows[np.argsort(timestamp[rows], kind="stable")]
        tests[str(name)] = (X[rows], y[rows])
        if positions is not None:
            test_positions[str(name)] = positions[rows]
    if n_tasks is None and "task_classes" in bunch:
        tasks = [np.asarray(t) for t in bunch.task_classes]
    else:
        tasks = split_tasks(y[train], 10 if n_tasks is None else n_tasks)
    used = train | np.isin(session, [str(name) for name in bunch.test_sessions]) & (split == "test")
    if positions is None or not np.isfinite(positions[used]).all():
        return ClassIncrementalStream(X[train], y[train], tests, tasks)
    return ClassIncrementalStream(
        X[train], y[train], tests, tasks, train_positions=positions[train], test_positions=test_positions
    )


def _positions(frame):
    """The frame's ``x, y`` columns as an (n, 2) float array, or None without them."""
    if "x" not in frame or "y" not in frame:
        return None
    try:
        return frame[["x", "y"]].to_numpy(dtype=float)
    except (TypeError, ValueError):  # non-numeric positions: treated as none
        return None


@dataclass
class RunRecord:
    """What one learner did on one stream (one seed).

    ``seen[t, s]`` and ``all[t, s]`` are the Seen / All accuracies after task ``t`` on
    session ``s``; ``matrix[s, t, j]`` the accuracy matrix per session. An
    evaluation made after the last task only has NaN for the earlier tasks. Times are
    seconds; ``peak_memory`` is bytes (see `run_protocol`).
    """

    seen: np.ndarray
    all: np.ndarray
    matrix: np.ndarray
    sessions: list
    fit_time: float
    predict_time: float
    peak_memory: int
    #: What the place-recognition table needs of this evaluation after the last task
    #: (`benchmarks.place.evaluate`), or None when the run is not in that table.
    place: dict = None
    #: ``[(frames streamed, state bytes)]`` after each task when the run measured it.
    state_bytes: list = None

    @property
    def wall_time(self):
        return self.fit_time + self.predict_time

    @property
    def session_matrix(self):
        """The accuracy matrix averaged over sessions."""
        return mean_over_sessions(self.matrix, axis=0)


def _default_predictors():
    return {None: lambda estimator, X: estimator.predict(X)}


def run_protocol(estimator, stream, *, predictors=None, final_only=(), progress=None):
    """Train ``estimator`` task by task and evaluate it after every task.

    Parameters
    ----------
    estimator : estimator with ``partial_fit(X, y, classes=...)`` and ``predict``
        An unfitted learner; it is modified in place.
    stream : ClassIncrementalStream
        Data and task split.
    predictors : dict of str -> callable, default=None
        Several evaluations of one training run: ``{row_name: f(estimator, X) ->
        y_pred}`` (CL-SLAM's expert and generalizer are two rows of one run;
        the test-time alignment modes are three rows of one run). ``X`` is always
        one whole test session, its frames in time order: a predictor that
        aligns a session with its own statistics never sees another session's
        rows. By default the single row ``None`` uses ``estimator.predict``.
    final_only : collection of str, default=()
        Keys of ``predictors`` evaluated after the last task only; their
        accuracies after earlier tasks are NaN. For evaluations reported at the
        end of the stream only, which then cost one prediction per session
        instead of one per task and session.
    progress : callable, default=None
        Called with no argument after each task (a progress bar's ``update``).

    Returns
    -------
    dict of row_name -> RunRecord
        Peak memory is ``tracemalloc``'s peak over the whole run: memory allocated
        through Python's allocators, numpy arrays included. Allocations made by a
        native library's own allocator (torch's tensor storage) are not traced, so
        for torch learners the figure is a lower bound. All rows of one run share
        the peak memory and the fit time; each has its own predict time.
    """
    predictors = _default_predictors() if predictors is None else dict(predictors)
    unknown = set(final_only) - set(predictors)
    if unknown:
        raise ValueError(f"final_only names evaluations that are not predictors: {sorted(map(str, unknown))}.")
    sessions = stream.sessions
    n_tasks, n_sessions = len(stream.tasks), len(sessions)
    seen = {row: np.full((n_tasks, n_sessions), np.nan) for row in predictors}
    every = {row: np.full((n_tasks, n_sessions), np.nan) for row in predictors}
    matrix = {row: np.full((n_sessions, n_tasks, n_tasks), np.nan) for row in predictors}
    predict_time = dict.fromkeys(predictors, 0.0)
    fit_time = 0.0

    was_tracing = tracemalloc.is_tracing()
    if not was_tracing:
        tracemalloc.start()
    tracemalloc.reset_peak()
    start_memory = tracemalloc.get_traced_memory()[0]
    try:
        for t in range(n_tasks):
            rows = stream.task_rows(t)
            started = time.perf_counter()
            estimator.partial_fit(stream.X_train[rows], stream.y_train[rows], classes=stream.classes)
            fit_time += time.perf_counter() - started
            learned = np.concatenate(stream.tasks[: t + 1])
            for row, predict in predictors.items():
                if row in final_only and t < n_tasks - 1:
                    continue
                # One call per session: per-session test-time alignment must not mix sessions.
                for s, session in enumerate(sessions):
                    X_session, truth = stream.tests[session]
                    started = time.perf_counter()
                    pred = np.asarray(predict(estimator, X_session))
                    predict_time[row] += time.perf_counter() - started
                    seen[row][t, s] = seen_accuracy(truth, pred, learned)
                    every[row][t, s] = all_accuracy(truth, pred)
                    matrix[row][s, t] = task_accuracies(truth, pred, stream.tasks)
            if progress is not None:
                progress()
        peak = tracemalloc.get_traced_memory()[1] - start_memory
    finally:
        if not was_tracing:
            tracemalloc.stop()
    return {
        row: RunRecord(seen[row], every[row], matrix[row], sessions, fit_time, predict_time[row], int(peak))
        for row in predictors
    }
