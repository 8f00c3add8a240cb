"""Time of the aligners' calls on numpy against torch (CPU), alternating.

One process, one thread (BLAS and torch); numpy and torch alternate round by
round on the same rows, each aligner fitted on a first call of its own namespace
(torch with ``array_api_dispatch`` on), and the fastest of the repeats counts.
Prints the milliseconds per call and the torch/numpy time ratio::

    python -m tools.aligners_array_api_speed --d 384 --batches 2048 32
"""

import argparse
import os
import time

os.environ.setdefault("SCIPY_ARRAY_API", "1")

import numpy as np  # noqa: E402
import sklearn  # noqa: E402
import torch  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from sklearn_acil import AnalyticDomainAdapter, MomentAligner, SessionAligner  # noqa: E402

# name -> (estimator factory, whether it takes labels, the timed call)
CALLS = {
    "SessionAligner.partial_fit": (SessionAligner, False, lambda est, X, y: est.partial_fit(X)),
    "SessionAligner.transform (session)": (SessionAligner, False, lambda est, X, y: est.transform(X)),
    "SessionAligner.transform (causal)": (
        lambda: SessionAligner(mode="causal"),
        False,
        lambda est, X, y: est.transform(X),
    ),
    "MomentAligner.partial_fit_transform": (MomentAligner, False, lambda est, X, y: est.partial_fit_transform(X)),
    "AnalyticDomainAdapter.partial_fit_transform": (
        AnalyticDomainAdapter,
        True,
        lambda est, X, y: est.partial_fit_transform(X, y),
    ),
}


def _fastest(call, repeats):
    best = np.inf
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - started)
    return best


def measure(d, batch, n_classes=10, rounds=6, seed=0):
    """``{call: (numpy seconds, torch seconds)}``, fastest of ``rounds`` alternating rounds."""
    rng = np.random.default_rng(seed)
    first, later = rng.normal(size=(batch, d)), 2.0 * rng.normal(size=(batch, d)) + 1.0
    y = rng.integers(0, n_classes, size=batch)
    inputs = {"numpy": (first, later, y), "torch": tuple(torch.asarray(a) for a in (first, later, y))}
    repeats = 5 if batch > 256 else 50
    result = {}
    for name, (make, takes_labels, call) in CALLS.items():
        best = {"numpy": np.inf, "torch": np.inf}
        for r in range(rounds):
            for label in ("numpy", "torch") if r % 2 else ("torch", "numpy"):
                X_first, X, labels = inputs[label]
                with sklearn.config_context(array_api_dispatch=label == "torch"):
                    est = make()
                    est.fit(X_first, labels) if takes_labels else est.fit(X_first)
                    best[label] = min(best[label], _fastest(lambda: call(est, X, labels), repeats))
        result[name] = (best["numpy"], best["torch"])
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d", type=int, default=384)
    parser.add_argument("--batches", type=int, nargs="+", default=[2048, 32])
    parser.add_argument("--rounds", type=int, default=6)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    with threadpool_limits(limits=1):
        for batch in args.batches:
            for name, (numpy_s, torch_s) in measure(args.d, batch, rounds=args.rounds).items():
                print(
                    f"d={args.d} B={batch} {name}: numpy {1e3 * numpy_s:.3f} ms, "
                    f"torch-cpu {1e3 * torch_s:.3f} ms, torch/numpy time {torch_s / numpy_s:.2f}"
                )


if __name__ == "__main__":
    main()
