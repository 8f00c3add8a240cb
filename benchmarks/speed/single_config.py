"""The single-configuration table: rows/s of every streaming method at one (d, B), and the memory of a stream.

At one width d and batch B (:func:`measure`): the measured float64 GEMM rate and
the Gram bound it gives; the fastest call's rows/s of ``AnalyticClassifier`` for
each solver, of the SLAM variant for scale, of the naive Eq. 16 form, of refitting
``RidgeClassifier`` on all rows so far after every call and of
``SGDClassifier.partial_fit``; tracemalloc's peak while streaming more and more rows
through ``partial_fit`` (the state is O(d^2 + dC) whatever the number of rows).
"""

import logging
import time

import numpy as np

from .bounds import gemm_rate, gram_bound
from .memory import _streamed_peak
from .public_form import naive_woodbury_step
from .targets import GRAM_BOUND_GOAL, MEMORY_GROWTH_MAX, NAIVE_GOAL
from .timing import _Batches, _rows_per_second

__all__ = ["measure"]

# The command's logger, whichever module of the package logs.
logger = logging.getLogger(__package__)


def _partial_fit_rate(estimator, batches, n_calls):
    def step(X, y):
        estimator.partial_fit(X, y, classes=batches.classes)

    return _rows_per_second(step, batches, n_calls)


def _naive_rate(batches, n_calls, d, n_classes, reg=0.1):
    state = {"K": np.eye(d) / reg, "Q": np.zeros((d, n_classes))}

    def step(X, y):
        state["K"], state["Q"] = naive_woodbury_step(state["K"], state["Q"], X, np.eye(n_classes)[y])

    return _rows_per_second(step, batches, n_calls)


def _ridge_refit_rate(batches, n_calls):
    """Rows streamed per second of wall time when every call refits on all rows so far.

    A refit's cost grows with the rows seen, so this is total rows over total time
    (not a best call).
    """
    from sklearn.linear_model import RidgeClassifier

    seen_X, seen_y = [], []
    started = time.perf_counter()
    for i in range(n_calls):
        X, y = batches(i)
        seen_X.append(X)
        seen_y.append(y)
        RidgeClassifier(alpha=0.1).fit(np.concatenate(seen_X), np.concatenate(seen_y))
    return sum(y.size for y in seen_y) / (time.perf_counter() - started)


def measure(d=384, batch=2048, n_classes=100, n_calls=20, slow_calls=3, memory_rows=(10**4, 10**5, 10**6), gemm_size=2048):
    """Run every measurement of the table; returns a JSON-ready dict (see the module docstring)."""
    from sklearn.linear_model import SGDClassifier

    from sklearn_acil import AnalyticClassifier, make_variant

    batches = _Batches(d, batch, n_classes)
    rates = [gemm_rate(gemm_size)]
    rows = []

    def add(name, rows_per_s, note=""):
        logger.info("%s: %.0f rows/s", name, rows_per_s)
        rows.append({"method": name, "rows_per_s": rows_per_s, "note": note})
        # The GEMM rate is measured again after every method and the best kept,
        # so that a busy spell during the first measurement cannot lower the bound.
        rates.append(gemm_rate(gemm_size, repeats=1))

    for solver in ("cholesky", "woodbury", "auto"):
        calls = slow_calls if solver == "woodbury" and batch > d else n_calls
        estimator = AnalyticClassifier(solver=solver, targets="onehot", random_state=0)
        add(f"AnalyticClassifier.partial_fit (solver={solver!r})", _partial_fit_rate(estimator, batches, calls), "one-hot targets")
    add("naive Eq. 16 (explicit B x B inverse)", _naive_rate(batches, slow_calls, d, n_classes), "public ACIL code's form")
    add(
        "SLAM partial_fit (teacher, unscented, K=8, H-inf)",
        _partial_fit_rate(make_variant("slam", random_state=0), batches, max(slow_calls, n_calls // 4)),
        "for scale: teacher fit per call",
    )
    add("RidgeClassifier refit on all rows so far", _ridge_refit_rate(batches, slow_calls), f"{slow_calls} calls, total rows / total time")
    sgd = SGDClassifier(random_state=0)
    add("SGDClassifier.partial_fit", _partial_fit_rate(sgd, batches, n_calls), "one epoch per call")

    rate = max(rates)
    bound = gram_bound(rate, d)
    for row in rows:
        row["ratio_to_gram_bound"] = row["rows_per_s"] / bound
    auto = next(r["rows_per_s"] for r in rows if "'auto'" in r["method"])
    naive = next(r["rows_per_s"] for r in rows if r["method"].startswith("naive"))
    logger.info("tracemalloc peak while streaming %s rows", ", ".join(f"{n:g}" for n in memory_rows))
    memory = [
        {
            "rows_streamed": int(n),
            "peak_mb": _streamed_peak(lambda: AnalyticClassifier(targets="onehot", random_state=0), batches, n) / 2**20,
        }
        for n in memory_rows
    ]
    peaks = [m["peak_mb"] for m in memory]
    growth = max(peaks) / min(peaks) - 1.0
    return {
        "config": {"d": d, "batch": batch, "n_classes": n_classes, "n_calls": n_calls, "slow_calls": slow_calls},
        "gemm_flops_per_s": rate,
        "gram_bound_rows_per_s": bound,
        "throughput": rows,
        "memory": memory,
        "targets": {
            "auto_over_gram_bound": auto / bound,
            "auto_over_gram_bound_min": GRAM_BOUND_GOAL,
            "auto_over_naive": auto / naive,
            "auto_over_naive_min": NAIVE_GOAL,
            "memory_growth": growth,
            "memory_growth_max": MEMORY_GROWTH_MAX,
        },
    }
