"""Frozen topological partition of GMM-ACIL and its responsibilities.

The paper's K topological components are initialized by K-Means on the nominal
(first-task) features and weighted by temperature-scaled responsibilities
``gamma_k(x)``. The partition is fitted once and then frozen: a partition that moved
with later tasks would change the weights of rows already absorbed into R and Q, and
the state would no longer be the closed form of the rows seen.
"""

import warnings

import numpy as np
from scipy.special import softmax
from sklearn.cluster import KMeans
from sklearn.metrics.pairwise import euclidean_distances
from sklearn.utils import check_array

from ._array_api import device, namespace


def fit_partition(X_normalized, n_components, sample_weight, random_state):
    """K-Means centers of the first call's rows (``n_components`` x d).

    A call with fewer distinct rows (of positive weight) than ``n_components`` gets
    one component per distinct row (K-Means cannot place more centers than there
    are points), with a warning: the partition is frozen, so a first call of a
    single row (row-at-a-time streaming) would leave one component for good.
    """
    # Rows of zero weight cannot attract a center.
    n_distinct = np.unique(X_normalized[sample_weight > 0], axis=0).shape[0]
    n_clusters = min(n_components, n_distinct)
    if n_clusters < n_components:
        warnings.warn(
            f"The first call has {n_distinct} distinct row(s) of positive weight, fewer "
            f"than n_components={n_components}: the partition, frozen from now on, has "
            f"{n_clusters} component(s). Make the first call on more rows, or fit a "
            "partition on a sample and pass it as `partition`.",
            UserWarning,
            stacklevel=2,
        )
    if n_clusters == 1:
        return np.average(X_normalized, axis=0, weights=sample_weight)[np.newaxis, :]
    kmeans = KMeans(n_clusters=n_clusters, n_init="auto", random_state=random_state)
    kmeans.fit(X_normalized, sample_weight=sample_weight)
    return kmeans.cluster_centers_


def given_partition(partition, n_components, n_features):
    """The centers of a user's ``partition``, checked against the student rows.

    ``partition`` is a fitted clusterer with ``cluster_centers_`` (``KMeans``,
    ``MiniBatchKMeans``, a ``FrozenEstimator`` of one...) or an array of centers,
    of shape (``n_components``, ``n_features``), in the space of the student rows
    (projected if there is a projection, then L2-normalized).
    """
    if hasattr(partition, "fit"):
        if not hasattr(partition, "cluster_centers_"):
            raise ValueError(
                f"`partition` is an unfitted {type(partition).__name__}: fit it on a "
                "sample of student rows first, and pass it wrapped in "
                "sklearn.frozen.FrozenEstimator (clone unfits a bare estimator) or pass "
                "its cluster_centers_."
            )
        partition = partition.cluster_centers_
    centers = check_array(partition, dtype=np.float64, input_name="partition", copy=True)
    if centers.shape != (n_components, n_features):
        raise ValueError(
            f"`partition` has centers of shape {centers.shape}; expected "
            f"(n_components, n_student_features) = ({n_components}, {n_features})."
        )
    return centers


def partition_temperature(T_base, delta, n_components):
    """The paper's temperature law ``T_current = T_base * (N + delta)``."""
    return T_base * (n_components + delta)


def responsibilities(X_normalized, centers, temperature):
    """``gamma_k(x) = softmax_k(-||x - c_k||^2 / T)`` (n_samples x n_components).

    In the rows' namespace and on their device (scikit-learn's
    ``euclidean_distances`` and scipy's ``softmax`` follow array API inputs).
    """
    if centers.shape[0] == 1:
        xp = namespace(X_normalized)
        return xp.ones((X_normalized.shape[0], 1), dtype=X_normalized.dtype, device=device(X_normalized))
    distances = euclidean_distances(X_normalized, centers, squared=True)
    return softmax(-distances / temperature, axis=1)
