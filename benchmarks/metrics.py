"""Class-incremental metrics as pure functions of labels and accuracy matrices.

Conventions, shared with the protocol and the reports: tasks are numbered
``0 .. T-1`` here (the tables print ``T01 .. T10``); ``a[t, j]`` is the accuracy,
after learning task ``t``, on the test rows whose class belongs to task ``j``.
Accuracies are fractions in ``[0, 1]``; the reports turn them into percentages.
"""

import numpy as np
from sklearn.metrics import accuracy_score

__all__ = [
    "seen_accuracy",
    "all_accuracy",
    "task_accuracies",
    "average_incremental_accuracy",
    "average_forgetting",
    "backward_transfer",
    "mean_and_spread",
    "mean_over_sessions",
]


def seen_accuracy(y_true, y_pred, seen_classes):
    """Accuracy over the rows whose true class has been learned so far ("Seen").

    Parameters
    ----------
    y_true, y_pred : array-like of shape (n_samples,)
        True and predicted labels.
    seen_classes : array-like
        The classes of every task learned so far.

    Returns
    -------
    float
        ``accuracy_score`` on the rows with ``y_true`` in ``seen_classes``; NaN when
        no such row exists (a session that never shows a learned class).

    Examples
    --------
    >>> seen_accuracy([0, 1, 2, 3], [0, 0, 2, 0], seen_classes=[0, 1])
    0.5
    """
    y_true = np.asarray(y_true)
    mask = np.isin(y_true, np.asarray(seen_classes))
    if not mask.any():
        return float("nan")
    return float(accuracy_score(y_true[mask], np.asarray(y_pred)[mask]))


def all_accuracy(y_true, y_pred):
    """Accuracy over every test row of every class ("All").

    A row of a class not learned yet cannot be predicted by a class-incremental
    learner, so it counts as wrong: this is plain ``accuracy_score`` on all rows.

    Examples
    --------
    >>> all_accuracy([0, 1, 2, 3], [0, 0, 2, 0])
    0.5
    """
    return float(accuracy_score(y_true, y_pred))


def task_accuracies(y_true, y_pred, task_classes):
    """One row of the accuracy matrix: accuracy on each task's classes.

    Parameters
    ----------
    y_true, y_pred : array-like of shape (n_samples,)
        True and predicted labels after some task ``t``.
    task_classes : sequence of array-like
        The classes of each task, in task order (disjoint).

    Returns
    -------
    ndarray of shape (n_tasks,)
        Entry ``j`` is the accuracy on the rows of task ``j``'s classes (NaN when the
        test set has none); equal to `seen_accuracy` with task ``j``'s classes.

    Examples
    --------
    >>> task_accuracies([0, 1, 2, 3], [0, 0, 2, 0], [[0, 1], [2, 3]]).tolist()
    [0.5, 0.5]
    """
    # One pass over the rows instead of one accuracy_score per task: the protocol
    # builds a matrix row for every session after every task.
    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    n_tasks = len(task_classes)
    labels = np.concatenate([np.asarray(c) for c in task_classes])
    owner = np.repeat(np.arange(n_tasks), [len(c) for c in task_classes])
    order = np.argsort(labels, kind="stable")
    position = np.clip(np.searchsorted(labels[order], y_true), 0, labels.size - 1)
    found = labels[order][position] == y_true
    task = np.where(found, owner[order][position], n_tasks)  # n_tasks: a class of no task
    correct = (y_true == y_pred).astype(float)
    hits = np.bincount(task, weights=correct, minlength=n_tasks + 1)[:n_tasks]
    counts = np.bincount(task, minlength=n_tasks + 1)[:n_tasks]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, hits / np.maximum(counts, 1), np.nan)


def average_incremental_accuracy(seen):
    """Mean of the per-task Seen accuracy, step 1 included.

    Examples
    --------
    >>> average_incremental_accuracy([0.9, 0.6, 0.3])
    0.6
    """
    return float(np.mean(np.asarray(seen, dtype=float)))


def _final_task_view(a):
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"The accuracy matrix must be square (tasks x tasks); got shape {a.shape}.")
    return a, a.shape[0] - 1


def average_forgetting(a):
    """Average forgetting (Chaudhry et al., 2018) after the last task.

    For every task ``j < T`` (``T`` the last task), the forgetting is the best
    accuracy ever reached on it before the end, ``max over l in [j, T-1] of a[l, j]``,
    minus its final accuracy ``a[T, j]``; the result is the mean over those tasks.

    Returns
    -------
    float
        NaN with a single task (nothing can be forgotten yet).

    Examples
    --------
    >>> a = [[0.9, 0.0, 0.0], [0.6, 0.8, 0.0], [0.3, 0.7, 0.5]]
    >>> round(average_forgetting(a), 10)
    0.35
    """
    a, last = _final_task_view(a)
    if last == 0:
        return float("nan")
    drops = [a[j:last, j].max() - a[last, j] for j in range(last)]
    return float(np.mean(drops))


def backward_transfer(a):
    """Backward transfer: mean over tasks ``j < T`` of ``a[T, j] - a[j, j]``.

    Negative values mean forgetting; an analytic learner that is exactly the joint
    solution can still have non-zero transfer, as later classes compete with earlier ones.

    Examples
    --------
    >>> a = [[0.9, 0.0, 0.0], [0.6, 0.8, 0.0], [0.3, 0.7, 0.5]]
    >>> round(backward_transfer(a), 10)
    -0.35
    """
    a, last = _final_task_view(a)
    if last == 0:
        return float("nan")
    return float(np.mean([a[last, j] - a[j, j] for j in range(last)]))


def mean_and_spread(values, axis=0):
    """Mean and spread over seeds.

    The spread is the sample standard deviation (``ddof=1``); it is 0 with a single
    seed, where no spread can be estimated, so that reports stay numeric.

    Examples
    --------
    >>> mean, spread = mean_and_spread([0.2, 0.4])
    >>> round(float(mean), 10), round(float(spread), 10)
    (0.3, 0.1414213562)
    """
    values = np.asarray(values, dtype=float)
    mean = values.mean(axis=axis)
    if values.shape[axis] < 2:
        return mean, np.zeros_like(mean)
    return mean, values.std(axis=axis, ddof=1)


def mean_over_sessions(values, axis):
    """Mean over the sessions that have a value (NaN-skipping), NaN where none has.

    A session without a row of a learned class has a NaN Seen accuracy; a task
    after which an evaluation was not run (`run_protocol`'s ``final_only``) is
    NaN in every session. ``numpy.nanmean`` gives the same numbers but warns on
    the latter.

    Examples
    --------
    >>> mean_over_sessions([[0.5, float("nan")], [float("nan")] * 2], axis=1).tolist()
    [0.5, nan]
    """
    values = np.asarray(values, dtype=float)
    present = ~np.isnan(values)
    counts = present.sum(axis=axis)
    totals = np.where(present, values, 0.0).sum(axis=axis)
    return np.where(counts > 0, totals / np.maximum(counts, 1), np.nan)
