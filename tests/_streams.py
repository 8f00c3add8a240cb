"""Small synthetic class streams shared by the tests, and checks every neural baseline passes.

Test modules import these by name (``from _streams import stream``): pytest puts
``tests/`` on ``sys.path`` (rootdir-relative imports).
"""

import pickle

import numpy as np

# Enough steps for the three-task stream's tasks to be learned well (about 80 per task).
STREAM_PARAMS = dict(hidden_units=32, max_epochs=10, batch_size=32, lr=3e-3, random_state=0)


def blobs(*, n_classes=6, n_per_class=40, n_rows=None, n_features=10, scale=3.0, noise=1.0, seed=0):
    """Gaussian rows of standard deviation ``noise`` round ``scale``-spread random centres.

    Sorted by class, ``n_per_class`` rows each; with ``n_rows``, that many rows whose
    labels are drawn uniformly at random instead. ``seed`` may be a
    ``numpy.random.Generator``, which then goes on to serve the caller's own draws.
    """
    rng = np.random.default_rng(seed)
    centers = scale * rng.normal(size=(n_classes, n_features))
    if n_rows is None:
        y = np.repeat(np.arange(n_classes), n_per_class)
    else:
        y = rng.integers(0, n_classes, size=n_rows)
    return centers[y] + noise * rng.normal(size=(len(y), n_features)), y


def stream(seed=0):
    """Six well-separated classes in 10-d, 40 rows each."""
    return blobs(seed=seed)


def three_task_stream(seed=0):
    """12 well-separated classes in 20-d, 3 tasks of 4 classes, train and test rows."""
    rng = np.random.default_rng(seed)
    centers = 3.0 * rng.normal(size=(12, 20))
    y_train, y_test = np.repeat(np.arange(12), 60), np.repeat(np.arange(12), 30)
    X_train = centers[y_train] + rng.normal(size=(len(y_train), 20))
    X_test = centers[y_test] + rng.normal(size=(len(y_test), 20))
    return X_train, y_train, X_test, y_test


def task1_accuracy_after_each_task(clf, seed=0):
    """Train ``clf`` on the three tasks in turn; its task-1 test accuracy after each."""
    X, y, X_test, y_test = three_task_stream(seed)
    first = y_test < 4
    accuracies = []
    for task in range(3):
        rows = (y >= 4 * task) & (y < 4 * task + 4)
        clf.partial_fit(X[rows], y[rows], classes=np.arange(12))
        accuracies.append(clf.score(X_test[first], y_test[first]))
    return accuracies


def check_learns_at_any_input_scale(make, X, y, min_score):
    """A baseline with its default input scaling learns two tasks at any input scale.

    ``make(**params)`` builds a small estimator. Its inputs are divided by the
    first call's RMS, so rows 1e5 times larger give the same network up to
    rounding, and it scores above ``min_score``; without the scaling
    (``scale_inputs=False``), plain SGD on rows a thousand times larger than unit
    variance diverges, and the failed first call leaves the estimator unfitted.
    """
    import pytest

    first, second = y < 4, y >= 4

    def two_tasks(clf, scale):
        clf.partial_fit(X[first] * scale, y[first], classes=np.arange(8))
        return clf.partial_fit(X[second] * scale, y[second])

    unit = two_tasks(make(), 1.0)
    large = two_tasks(make(), 1e5)
    np.testing.assert_allclose(large.predict_proba(X * 1e5), unit.predict_proba(X), atol=1e-4)
    assert unit.score(X, y) > min_score
    raw = make(scale_inputs=False)
    with pytest.raises(FloatingPointError, match="input scale"):
        two_tasks(raw, 1e3)
    assert not hasattr(raw, "classes_")


def _streamed(make, X, y, tasks, classes=None):
    """``make()`` after one ``partial_fit`` call per row mask of ``tasks``."""
    clf = make()
    for rows in tasks:
        clf.partial_fit(X[rows], y[rows], classes=classes)
    return clf


def check_seeded_runs_are_identical(make, X, y, tasks):
    """Two estimators built by ``make()`` and fed the same calls predict alike, to the bit."""
    a = _streamed(make, X, y, tasks)
    b = _streamed(make, X, y, tasks)
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))


def check_pickle_mid_stream_continues_identically(make, X, y, first, later, classes=None):
    """A pickle taken after the call on rows ``first`` learns the ``later`` calls as the original.

    ``classes`` is declared at the first call only.
    """
    a = _streamed(make, X, y, [first], classes=classes)
    b = pickle.loads(pickle.dumps(a))
    for clf in (a, b):
        for rows in later:
            clf.partial_fit(X[rows], y[rows])
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
