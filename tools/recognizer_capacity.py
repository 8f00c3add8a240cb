"""The place recognizer's accuracy against its capacity: hash tables x codes, and reg.

Streams ``make_place_recognizer()``'s classifier (without its ``SessionAligner``:
the "none" column of Table IV) over the tasks of a data set for each ``codes x
tables`` given, sets ``relative_reg`` after the stream (it acts when W is solved,
so one stream serves every value), and prints, per configuration, the accuracy
after the last task on each test session, their mean, the mean without the first
session (what a rule that chose on the first session would report), and the
pickled size after a prediction at the default ``relative_reg`` (MB of 2^20 bytes, as
Table IV's ``state_mb``). kNN retrieval (cosine, k = 1 and 10, on the rows as given) is
printed on the same sessions. One BLAS thread::

    python -m tools.recognizer_capacity --data digits
    python -m tools.recognizer_capacity --data lifelong-vpr --configs 64x2 32x4 16x8
"""

import argparse
import os
import pickle
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from baselines import KNNRetrieval  # noqa: E402
from sklearn_acil import make_place_recognizer  # noqa: E402
from sklearn_acil.datasets import load_digits_stream, make_lifelong_vpr  # noqa: E402


def _stream(model, X, y, train, task_classes, classes):
    for task in task_classes:
        rows = train & np.isin(y, task)
        model.partial_fit(X[rows], y[rows], classes=classes)
    return model


def _row(name, accuracies, extra=""):
    per_session = " ".join(f"{a:6.2f}" for a in accuracies)
    return f"{name:22s} {per_session} | {accuracies.mean():6.2f} {accuracies[1:].mean():6.2f} {extra}"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("digits", "lifelong-vpr"), default="digits")
    parser.add_argument("--configs", nargs="+", default=["64x2", "32x4", "16x8"],
                        help="codes x tables, e.g. 64x2 (default: 64x2 32x4 16x8)")
    parser.add_argument("--relative-reg", nargs="+", type=float, default=[1.0, 4.0, 16.0, 64.0])
    args = parser.parse_args(argv)

    bunch = load_digits_stream(random_state=0) if args.data == "digits" else make_lifelong_vpr(random_state=0)
    frame = bunch.frame
    X, y = np.asarray(bunch.data, dtype=np.float64), np.asarray(bunch.target)
    session, split = frame["session"].to_numpy(), frame["split"].to_numpy()
    train = (session == bunch.train_session) & (split == "train")
    queries = [(session == name) & (split == "test") for name in bunch.test_sessions]
    classes = np.unique(y)

    def accuracies(model):
        return np.array([100 * np.mean(model.predict(X[rows]) == y[rows]) for rows in queries])

    print(f"{args.data}: {train.sum()} training rows of {X.shape[1]} features, "
          f"sessions {', '.join(bunch.test_sessions)}")
    print(f"{'':22s} {' '.join(f'{name[:6]:>6s}' for name in bunch.test_sessions)} |   mean  not 1st")
    for k in (1, 10):
        knn = _stream(KNNRetrieval(n_neighbors=k, metric="cosine"), X, y, train, bunch.task_classes, classes)
        print(_row(f"kNN k={k}", accuracies(knn)), flush=True)
    for config in args.configs:
        codes, tables = (int(part) for part in config.split("x"))
        recognizer = make_place_recognizer(n_codes=codes, n_tables=tables)[1:]
        start = time.perf_counter()
        _stream(recognizer, X, y, train, bunch.task_classes, classes)
        seconds = time.perf_counter() - start
        # Measured as Table IV measures it: pickled after a prediction, W solved and kept.
        recognizer.predict(X[queries[0]][:1])
        megabytes = len(pickle.dumps(recognizer, protocol=5)) / 2**20
        for relative_reg in args.relative_reg:
            recognizer.set_params(hashedsubclassclassifier__relative_reg=relative_reg)
            print(_row(f"{codes}x{tables} reg {relative_reg:g}", accuracies(recognizer),
                       f"{megabytes:.1f} MB, stream {seconds:.0f} s"), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
