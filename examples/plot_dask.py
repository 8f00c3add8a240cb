"""
Learning from Dask arrays
=========================

:func:`sklearn_acil.distributed.dask_partial_fit` learns one call from row-chunked
Dask arrays: each chunk's statistics are computed where the chunk is, added up in a
tree, and taken by the estimator in one update. The result equals ``partial_fit`` on
the computed arrays. Here Dask's default (threaded) scheduler runs it; with a
``distributed.Client`` active, the same call runs on the cluster.
"""

# %%
import dask.array as da
import numpy as np

from sklearn_acil import UACILClassifier
from sklearn_acil.distributed import dask_partial_fit

centers = np.random.default_rng(0).normal(size=(12, 32))


def task(t, n_rows=6_000):
    """Task t (classes 4t .. 4t+3) as Dask arrays in chunks of 1,500 rows."""
    rng = da.random.default_rng([0, t])
    y = rng.integers(4 * t, 4 * t + 4, size=n_rows, chunks=1_500)
    X = da.from_array(centers)[y] + 1.5 * rng.normal(size=(n_rows, 32), chunks=(1_500, 32))
    return X, y


on_dask = UACILClassifier()
in_memory = UACILClassifier()
for t in range(3):
    X, y = task(t)
    dask_partial_fit(on_dask, X, y, classes=np.arange(12))
    in_memory.partial_fit(X.compute(), y.compute(), classes=np.arange(12))

# %%
# The same estimator
# ------------------
X_test, y_test = (a.compute() for a in task(1, n_rows=600))
difference = np.abs(on_dask.decision_function(X_test) - in_memory.decision_function(X_test)).max()
print(f"largest difference of the logits: {difference:.1e}")
print(f"accuracy on task 2's classes: {on_dask.score(X_test, y_test):.3f}")
