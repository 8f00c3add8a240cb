"""Time the torch-free streaming baselines on a Gaussian stream: learning, querying, state size.

Each baseline learns the same ``--rows`` rows of ``--d`` features in ``--calls`` equal
``partial_fit`` calls (one BLAS thread by default), then predicts 1,000 rows. Prints, per
baseline, the seconds of the whole stream, the seconds per 1,000 queries and the MB of
its learned arrays (for kNN: its stored frames, which grow with the stream); RanPAC once
per ``--components`` value::

    PYTHONPATH=$PWD python tools/streaming_baselines_speed.py --rows 15000 --d 1024

Times are CPU seconds of this process (``time.process_time``): on a machine shared with
other jobs they are what a turn costs on an idle core, where wall-clock times would
include the waits for a core. The fastest of ``--rounds`` turns is reported, turns
alternating between the baselines.
"""

import argparse
import time

import numpy as np
import scipy.linalg  # noqa: F401  (loaded first, so that the thread limit reaches its BLAS)
from _stream import fastest_alternating, gaussian_calls
from threadpoolctl import threadpool_limits

from baselines import KNNRetrieval, NearestClassMean, RanPAC, StreamingLDA


def state_megabytes(estimator):
    """MB of the numpy arrays an estimator holds (its learned state)."""
    return sum(v.nbytes for v in vars(estimator).values() if isinstance(v, np.ndarray)) / 2**20


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=15000)
    parser.add_argument("--d", type=int, default=1024)
    parser.add_argument("--calls", type=int, default=10)
    parser.add_argument("--classes", type=int, default=100)
    parser.add_argument("--components", type=int, nargs="+", default=[512, 1024, 2048])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    calls = gaussian_calls(args.d, args.classes, args.rows // args.calls, args.calls)
    queries = calls[0][0][:1000]
    makers = {
        "knn": KNNRetrieval,
        "knn (k=10)": lambda: KNNRetrieval(n_neighbors=10),
        "ncm": NearestClassMean,
        "slda": StreamingLDA,
        **{f"ranpac M={m}": (lambda m=m: RanPAC(n_components=m, random_state=0)) for m in args.components},
    }
    fitted = {}

    def learn(name):
        def turn():
            estimator = makers[name]()
            start = time.process_time()
            for X, y in calls:
                estimator.partial_fit(X, y, classes=np.arange(args.classes))
            fitted[name] = estimator
            return time.process_time() - start

        return turn

    def query(name):
        def turn():
            start = time.process_time()
            fitted[name].predict(queries)
            return (time.process_time() - start) * 1000 / queries.shape[0]

        return turn

    with threadpool_limits(limits=args.threads):
        learning = fastest_alternating({name: learn(name) for name in makers}, args.rounds)
        querying = fastest_alternating({name: query(name) for name in makers}, args.rounds)
    print(
        f"{args.rows} rows x {args.d} features in {args.calls} calls, {args.classes} classes, "
        f"{args.threads} BLAS thread(s); CPU seconds"
    )
    print(f"{'baseline':<16} {'stream s':>9} {'s / 1000 queries':>17} {'state MB':>9}")
    for name in makers:
        print(
            f"{name:<16} {learning[name]:>9.2f} {querying[name]:>17.3f} "
            f"{state_megabytes(fitted[name]):>9.1f}"
        )


if __name__ == "__main__":
    main()
