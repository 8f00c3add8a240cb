"""A predict-ready stream of an earlier revision's package against this tree's, alternating.

The earlier package is taken from git (``git archive REV sklearn_acil``) into a
temporary directory under another name, so that both import side by side in one
process. Both stream the same calls (``partial_fit`` of B rows, then
``decision_function`` of one row) turn by turn, on one BLAS thread by default; prints
the fastest turn's time per call of each and the speed-up::

    python -m tools.ab_speed 81e551a --d 384 --batches 32 256 2048

Run from the repository's root: git must know ``REV``, and "this tree" is the
``sklearn_acil`` that Python imports from there.
"""

import argparse
import functools
import importlib
import pathlib
import subprocess
import sys
import tarfile
import tempfile

import numpy as np
import scipy.linalg  # noqa: F401  (loaded first, so that the thread limit reaches its BLAS)
from threadpoolctl import threadpool_limits

import sklearn_acil
from benchmarks.speed.timing import gaussian_batches

from ._stream import add_stream_arguments, fastest_alternating, stream

EARLIER_NAME = "sklearn_acil_earlier"


def import_revision(revision, directory):
    """The package ``sklearn_acil`` of git ``revision``, imported as :data:`EARLIER_NAME`.

    It imports itself by relative imports only, so a renamed copy stands alone.
    """
    archive = subprocess.run(
        ["git", "archive", "--format=tar", revision, "sklearn_acil"], check=True, capture_output=True
    ).stdout
    path = pathlib.Path(directory)
    with tempfile.TemporaryFile() as handle:
        handle.write(archive)
        handle.seek(0)
        with tarfile.open(fileobj=handle) as tar:
            tar.extractall(path, filter="data")
    (path / "sklearn_acil").rename(path / EARLIER_NAME)
    sys.path.insert(0, str(path))
    return importlib.import_module(EARLIER_NAME)


def measure(packages, d, n_classes, batch, rounds, turn_rows=2048, seed=0):
    """Fastest seconds per call of each package's ``AnalyticClassifier``, turns alternating."""
    calls = gaussian_batches(d, batch, n_classes, max(1, turn_rows // batch), seed)
    classes = np.arange(n_classes)
    estimators = {name: package.AnalyticClassifier() for name, package in packages.items()}
    turns = {name: functools.partial(stream, est, calls, classes) for name, est in estimators.items()}
    return fastest_alternating(turns, rounds)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revision", help="the earlier git revision, e.g. a commit hash")
    add_stream_arguments(parser, threads=1, rounds=15)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as directory:
        packages = {args.revision: import_revision(args.revision, directory), "this tree": sklearn_acil}
        with threadpool_limits(limits=args.threads, user_api="blas"):
            for batch in args.batches:
                best = measure(packages, args.d, args.classes, batch, args.rounds)
                earlier, now = best[args.revision], best["this tree"]
                print(
                    f"d={args.d} C={args.classes} B={batch} BLAS threads={args.threads}: "
                    f"{args.revision} {earlier * 1e6:,.0f} us a call, this tree {now * 1e6:,.0f} us, "
                    f"speed-up {earlier / now:.2f}"
                )


if __name__ == "__main__":
    main()
