"""The predict-ready stream the tools time: ``partial_fit`` then a one-row prediction, turns alternating.

The calls themselves are the benchmark's Gaussian batches
(``benchmarks.speed.timing.gaussian_batches``).
"""

import math
import time


def stream(est, calls, classes):
    """Learn ``calls`` into ``est``, predicting one row after each; returns seconds per call."""
    start = time.perf_counter()
    for X, y in calls:
        est.partial_fit(X, y, classes=classes)
        est.decision_function(X[:1])
    return (time.perf_counter() - start) / len(calls)


def fastest_alternating(turns, rounds):
    """Fastest seconds per call of each of ``turns`` (name -> callable returning them), alternating.

    One untimed turn each first (``auto`` settles on its form), then ``rounds``
    rounds, the order reversed every other round so that neither always goes first.
    """
    for turn in turns.values():
        turn()
    best = dict.fromkeys(turns, math.inf)
    names = list(turns)
    for round_ in range(rounds):
        for name in names if round_ % 2 == 0 else names[::-1]:
            best[name] = min(best[name], turns[name]())
    return best


def add_stream_arguments(parser, threads, rounds):
    """The options every stream-timing tool takes: width, classes, batch sizes, BLAS threads, rounds."""
    parser.add_argument("--d", type=int, default=384)
    parser.add_argument("--classes", type=int, default=100)
    parser.add_argument("--batches", type=int, nargs="+", default=[32, 256, 2048])
    parser.add_argument("--threads", type=int, default=threads)
    parser.add_argument("--rounds", type=int, default=rounds)
