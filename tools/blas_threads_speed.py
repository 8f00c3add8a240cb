"""A predict-ready stream with the library's BLAS thread limits against none, alternating.

``sklearn_acil._blas_threads.blas_threads`` keeps small dense work on one BLAS thread. This
measures what that is worth on the machine at hand: one process, BLAS allowed
``--threads`` threads, two estimators streaming the same calls (``partial_fit`` of B
rows, then ``decision_function`` of one row), turn by turn: one with the library's
thresholds, one with every operation left on the library's threads (the thresholds set
to 0 for its turns). Prints the fastest turn's rows/s of each and their ratio::

    python -m tools.blas_threads_speed --threads 2 --batches 32 256 2048

On the project's 2-core machine, alone on it (load average about 1.4), d = 384 on 2
BLAS threads: B = 32 ran 1.37 ms a call with the limits and 15.4 ms without, B = 256
4.0 and 8.0 ms, B = 2048 15.2 and 15.7 ms (on 1 thread the two are the same, as they
should be). A call's products alternate between numpy's and scipy's OpenBLAS, and
the idle workers of each spin on the cores the other needs.
"""

import argparse
import functools

import numpy as np
from threadpoolctl import threadpool_limits

from benchmarks.speed.timing import gaussian_batches
from sklearn_acil import AnalyticClassifier, _blas_threads

from ._stream import add_stream_arguments, fastest_alternating, stream

_THRESHOLDS = ("SMALL_PRODUCT_FLOPS", "SMALL_SYMMETRIC_FLOPS", "IDLE_SMALL_SYMMETRIC_FLOPS")


def _turn(est, calls, classes, limited):
    """Seconds per call of one pass over ``calls``, with the library's thresholds or none."""
    saved = {name: getattr(_blas_threads, name) for name in _THRESHOLDS}
    if not limited:
        for name in _THRESHOLDS:
            setattr(_blas_threads, name, 0.0)
    try:
        return stream(est, calls, classes)
    finally:
        for name, value in saved.items():
            setattr(_blas_threads, name, value)


def measure(d, n_classes, batch, rounds, turn_rows=2048, seed=0):
    """Fastest seconds per call with and without the limits, turns alternating."""
    calls = gaussian_batches(d, batch, n_classes, max(1, turn_rows // batch), seed)
    classes = np.arange(n_classes)
    turns = {
        limited: functools.partial(_turn, AnalyticClassifier(), calls, classes, limited) for limited in (True, False)
    }
    return fastest_alternating(turns, rounds)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_stream_arguments(parser, threads=2, rounds=5)
    args = parser.parse_args()
    with threadpool_limits(limits=args.threads, user_api="blas"):
        for batch in args.batches:
            seconds = measure(args.d, args.classes, batch, args.rounds)
            print(
                f"d={args.d} C={args.classes} B={batch} BLAS threads={args.threads}: "
                f"with the limits {batch / seconds[True]:,.0f} rows/s ({seconds[True] * 1e3:.2f} ms a call), "
                f"without {batch / seconds[False]:,.0f} rows/s ({seconds[False] * 1e3:.2f} ms), "
                f"without / with time {seconds[False] / seconds[True]:.2f}"
            )


if __name__ == "__main__":
    main()
