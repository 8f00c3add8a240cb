"""Streaming speed of the analytic classifier on numpy against torch (CPU), alternating.

One process, one thread (BLAS and torch), the two contestants alternating call after
call on the same rows, so that the machine's load hits both alike. A cycle is one
``partial_fit`` of B rows then a ``decision_function`` of one row (the predict-ready
stream of a robot). Prints rows/s per contestant and the torch/numpy time ratio::

    python -m tools.array_api_speed --d 384 --classes 100 --batches 2048 32

(The GPU comparison against the public code's form is ``python -m benchmarks speed
--device cuda``.)
"""

import argparse
import os
import time

os.environ.setdefault("SCIPY_ARRAY_API", "1")

import numpy as np  # noqa: E402
import sklearn  # noqa: E402
import torch  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from benchmarks.speed.timing import gaussian_batches  # noqa: E402
from sklearn_acil import ACILClassifier  # noqa: E402


def _cycle(est, X, y, probe):
    start = time.perf_counter()
    est.partial_fit(X, y)
    est.decision_function(probe)
    return time.perf_counter() - start


def measure(d, n_classes, batch, n_calls, warmup, seed=0):
    """Median seconds per cycle for numpy and torch-CPU inputs, alternating."""
    calls = gaussian_batches(d, batch, n_classes, warmup + n_calls, seed)
    estimators = {"numpy": ACILClassifier(), "torch": ACILClassifier()}
    convert = {"numpy": lambda a: a, "torch": torch.asarray}
    inputs = {
        name: [(convert[name](X), convert[name](y), convert[name](X[:1])) for X, y in calls]
        for name in estimators
    }
    times = {name: [] for name in estimators}
    classes = np.arange(n_classes)
    with sklearn.config_context(array_api_dispatch=True):
        for name, est in estimators.items():
            X, y, _ = inputs[name][0]
            est.partial_fit(X, y, classes=classes)
        for call in range(warmup + n_calls):
            order = ("numpy", "torch") if call % 2 == 0 else ("torch", "numpy")
            for name in order:
                elapsed = _cycle(estimators[name], *inputs[name][call])
                if call >= warmup:
                    times[name].append(elapsed)
    return {name: float(np.median(t)) for name, t in times.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d", type=int, default=384)
    parser.add_argument("--classes", type=int, default=100)
    parser.add_argument("--batches", type=int, nargs="+", default=[2048, 32])
    parser.add_argument("--calls", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    with threadpool_limits(limits=1):
        for batch in args.batches:
            seconds = measure(args.d, args.classes, batch, args.calls, args.warmup)
            print(
                f"d={args.d} C={args.classes} B={batch}: "
                f"numpy {batch / seconds['numpy']:,.0f} rows/s ({seconds['numpy'] * 1e3:.3f} ms), "
                f"torch-cpu {batch / seconds['torch']:,.0f} rows/s ({seconds['torch'] * 1e3:.3f} ms), "
                f"torch/numpy time {seconds['torch'] / seconds['numpy']:.2f}"
            )


if __name__ == "__main__":
    main()
