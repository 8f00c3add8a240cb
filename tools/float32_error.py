"""Error of ``compute_dtype="float32"`` (and float64) against the float64 closed form.

A predict-ready stream (``partial_fit`` of B rows, then ``decision_function`` of one
row) of Gaussian classes through each solver, then the max relative difference of W
from the joint float64 ridge solve ``(reg I + Z^T Z)^{-1} Z^T Y`` of all rows. The
figures of ``compute_dtype="float32"`` on the speed page of the documentation
(``docs/benchmarks/speed.md``) come from::

    python -m tools.float32_error --d 384 --classes 100
"""

import argparse

import numpy as np

from benchmarks.speed.timing import gaussian_batches
from sklearn_acil import AnalyticClassifier

from ._stream import stream

SOLVERS = ("cholesky", "woodbury", "auto")


def stream_errors(d, n_classes, batch, n_calls, seed=0):
    """``{(solver, compute_dtype): max |W - W_closed| / max |W_closed|}`` after ``n_calls`` calls."""
    calls = gaussian_batches(d, batch, n_classes, n_calls, seed)
    X = np.concatenate([X for X, _ in calls])
    y = np.concatenate([y for _, y in calls])
    Z = X / np.linalg.norm(X, axis=1, keepdims=True)
    closed_form = np.linalg.solve(0.1 * np.eye(d) + Z.T @ Z, Z.T @ np.eye(n_classes)[y])
    errors = {}
    for solver in SOLVERS:
        for compute_dtype in ("float32", "float64"):
            est = AnalyticClassifier(solver=solver, compute_dtype=compute_dtype)
            stream(est, calls, np.arange(n_classes))
            weights = est.coef_.T
            errors[solver, compute_dtype] = np.abs(weights - closed_form).max() / np.abs(closed_form).max()
    return errors


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d", type=int, default=384)
    parser.add_argument("--classes", type=int, default=100)
    parser.add_argument("--streams", default="32x50,256x50,2048x50,2048x10", help="B x calls, comma-separated")
    args = parser.parse_args()
    for spec in args.streams.split(","):
        batch, n_calls = (int(part) for part in spec.split("x"))
        errors = stream_errors(args.d, args.classes, batch, n_calls)
        cells = ", ".join(f"{solver}/{dtype} {error:.1e}" for (solver, dtype), error in errors.items())
        print(f"d={args.d} C={args.classes} B={batch}, {n_calls} calls: {cells}")


if __name__ == "__main__":
    main()
