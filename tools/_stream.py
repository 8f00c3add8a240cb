"""The predict-ready stream the tools time: Gaussian classes, ``partial_fit`` then a one-row prediction."""

import time

import numpy as np


def gaussian_calls(d, n_classes, batch, n_calls, seed=0):
    """``n_calls`` calls of ``batch`` rows (d features) around one Gaussian center per class."""
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(n_classes, d))
    calls = []
    for _ in range(n_calls):
        y = rng.integers(0, n_classes, batch)
        calls.append((centers[y] + rng.normal(size=(batch, d)), y))
    return calls


def stream(est, calls, classes):
    """Learn ``calls`` into ``est``, predicting one row after each; returns seconds per call."""
    start = time.perf_counter()
    for X, y in calls:
        est.partial_fit(X, y, classes=classes)
        est.decision_function(X[:1])
    return (time.perf_counter() - start) / len(calls)
