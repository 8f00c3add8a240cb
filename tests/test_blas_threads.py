"""The BLAS thread policy: which work runs on one thread, and what that does to the numbers."""

import math

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from sklearn_acil import _blas_threads, _rls

_THRESHOLDS = ("SMALL_PRODUCT_FLOPS", "SMALL_SYMMETRIC_FLOPS", "IDLE_SMALL_SYMMETRIC_FLOPS")
# The module docstring's bound: the measured largest difference was 2.1e-11.
THREAD_COUNT_RTOL = 1e-10


def _blas_thread_counts():
    return {info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"}


def test_idle_core_follows_the_load_average(monkeypatch):
    monkeypatch.setattr(_blas_threads, "_idle_reading", (-np.inf, False))
    monkeypatch.setattr(_blas_threads.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(_blas_threads.os, "getloadavg", lambda: (1.2, 0.0, 0.0))
    assert _blas_threads.machine_has_idle_core()
    # Read once a second: a new load within the second is not seen...
    monkeypatch.setattr(_blas_threads.os, "getloadavg", lambda: (3.5, 0.0, 0.0))
    assert _blas_threads.machine_has_idle_core()
    monkeypatch.setattr(_blas_threads, "_idle_reading", (-np.inf, True))
    assert not _blas_threads.machine_has_idle_core()


@pytest.mark.parametrize("idle", [False, True])
def test_small_work_runs_on_one_blas_thread(idle, monkeypatch):
    monkeypatch.setattr(_blas_threads, "machine_has_idle_core", lambda: idle)
    with threadpool_limits(limits=2, user_api="blas"):
        with _blas_threads.blas_threads(1e6):
            assert _blas_thread_counts() == {1}
        with _blas_threads.blas_threads(1e6, symmetric=True):
            assert _blas_thread_counts() == {1}
        assert _blas_thread_counts() == {2}
        with _blas_threads.blas_threads(10 * _blas_threads.SMALL_PRODUCT_FLOPS):
            assert _blas_thread_counts() == {2}
        # Symmetric work needs more flops to be split, unless a core is idle.
        symmetric_small = (
            _blas_threads.IDLE_SMALL_SYMMETRIC_FLOPS if idle else _blas_threads.SMALL_SYMMETRIC_FLOPS
        )
        with _blas_threads.blas_threads(symmetric_small / 2, symmetric=True):
            assert _blas_thread_counts() == {1}
        with _blas_threads.blas_threads(symmetric_small, symmetric=True):
            assert _blas_thread_counts() == {2}


def _streamed_weights(threshold, n_features, n_rows, solver, predicting, monkeypatch):
    """W after each of three calls, every thread threshold at ``threshold``, BLAS allowed 2 threads."""
    for name in _THRESHOLDS:
        monkeypatch.setattr(_blas_threads, name, threshold)
    rng = np.random.default_rng(n_features * n_rows)
    state = _rls.initial_state(n_features, 10, 0.1, solver)
    if predicting:
        state = state.replaced(weights=np.zeros((n_features, 10)))
    weights = []
    with threadpool_limits(limits=2, user_api="blas"):
        for _ in range(3):
            X, Y = rng.normal(size=(n_rows, n_features)), rng.random(size=(n_rows, 10))
            state = _rls.update_state(state, X, Y, 0.9, solver)
            weights.append(_rls.solve_weights(state))
    return weights


@pytest.mark.parametrize("solver", ["cholesky", "woodbury"])
@pytest.mark.parametrize("predicting", [False, True])
@pytest.mark.parametrize(("n_features", "n_rows"), [(16, 8), (64, 100), (200, 100)])
def test_thread_policy_changes_weights_by_rounding_only(n_features, n_rows, solver, predicting, monkeypatch):
    # Thresholds at infinity: everything on one thread (and the small-work Gram
    # path); at 0: everything on the libraries' threads.
    one_thread = _streamed_weights(math.inf, n_features, n_rows, solver, predicting, monkeypatch)
    library_threads = _streamed_weights(0.0, n_features, n_rows, solver, predicting, monkeypatch)
    for single, several in zip(one_thread, library_threads):
        assert np.abs(single - several).max() <= THREAD_COUNT_RTOL * np.abs(several).max()
    if n_features * n_rows <= 128:
        # Too small for OpenBLAS to split: the same numbers.
        assert all(np.array_equal(a, b) for a, b in zip(one_thread, library_threads))
