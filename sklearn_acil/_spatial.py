"""Spatial quantization of GPS-like positions into place classes.

The paper labels every frame with a "pseudo-label via spatial quantization": the
ground-truth positions of the nominal session are cut into places, and a frame's
class is the place it was taken in.
"""

from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context
from sklearn.cluster import KMeans
from sklearn.metrics import pairwise_distances_argmin
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted, check_random_state, column_or_1d, validate_data

from ._utils import rollback_on_error
from ._validation import checked_params

__all__ = ["SpatialQuantizer"]

# Bisection steps of the grid-size search; each step halves a log-scale interval
# that starts at twelve decades, so 60 steps resolve the side far below any use.
_GRID_SEARCH_STEPS = 60


def _first_visit_mapping(labels, order):
    """Map raw cluster labels to 0, 1, 2, ... in the order they are first visited.

    ``labels`` holds one raw label per row and ``order`` the row indices in visiting
    order. Returns ``(raw_labels, new_labels)``: the raw labels that occur, and the
    number each gets.
    """
    raw, first = np.unique(labels[order], return_index=True)
    new = np.empty(raw.size, dtype=np.int64)
    new[np.argsort(first, kind="stable")] = np.arange(raw.size)
    return raw, new


def _grid_cells(X, origin, cell_size):
    """Integer cell coordinates of each row on a square grid."""
    return np.floor((X - origin) / cell_size).astype(np.int64)


def _n_occupied(X, origin, cell_size):
    return np.unique(_grid_cells(X, origin, cell_size), axis=0).shape[0]


def _search_cell_size(X, origin, n_places):
    """Side of the square cells whose number of occupied cells is closest to ``n_places``.

    The count of occupied cells falls (not always strictly) as the side grows, so a
    bisection on the log of the side finds the crossing; every side it tries is
    scored and the best kept, largest side first on ties.
    """
    extent = float(np.max(X.max(axis=0) - origin))
    if extent == 0.0:
        return 1.0
    lo, hi = np.log(extent * 1e-10), np.log(extent * 1e2)
    best_side, best_gap = np.exp(hi), abs(_n_occupied(X, origin, np.exp(hi)) - n_places)
    for _ in range(_GRID_SEARCH_STEPS):
        mid = 0.5 * (lo + hi)
        side = np.exp(mid)
        count = _n_occupied(X, origin, side)
        gap = abs(count - n_places)
        if gap < best_gap or (gap == best_gap and side > best_side):
            best_side, best_gap = side, gap
        if count > n_places:
            lo = mid
        else:
            hi = mid
    return float(best_side)


class SpatialQuantizer(TransformerMixin, BaseEstimator):
    """Quantize positions (GPS-like x, y) into place classes numbered by first visit.

    The paper turns a robot's ground-truth trajectory into classification labels by
    spatial quantization: the positions of the nominal session are cut into
    ``n_places`` places and each frame's class is its place. With
    ``method="kmeans"`` the places are K-Means cells of the positions (exactly
    ``n_places`` of them when there are that many distinct positions); with
    ``method="grid"`` they are the occupied cells of a square grid whose side is
    searched so that the number of occupied cells comes as close to ``n_places`` as
    the grid allows (or set by ``cell_size``).

    Places are numbered in the order in which the route first visits them, so that
    a class-incremental split of the labels into consecutive ranges gives tasks that
    are consecutive stretches of newly explored route. The visiting order is the
    order of ``timestamps`` when they are passed to :meth:`fit`, the row order of
    ``X`` otherwise.

    Parameters
    ----------
    method : {"kmeans", "grid"}, default="kmeans"
        How positions are cut into places.
    n_places : int, default=100
        Number of places wanted. Fewer are made when the positions do not allow
        that many (fewer distinct positions; a grid cannot hit every count).
    cell_size : float, default=None
        Side of the grid cells, in the units of ``X``; ``None`` searches it from
        ``n_places``. Only used by ``method="grid"``.
    random_state : int, RandomState instance or None, default=None
        Seeds K-Means. The grid is deterministic.

    Attributes
    ----------
    cluster_centers_ : ndarray of shape (`n_places_`, `n_features_in_`)
        Centre of each place, in label order: the K-Means centroid, or the centre
        of the grid cell.
    n_places_ : int
        Number of places made.
    cell_size_ : float
        Side of the grid cells (``method="grid"`` only).
    origin_ : ndarray of shape (`n_features_in_`,)
        Corner of the grid (``method="grid"`` only).
    cells_ : ndarray of shape (`n_places_`, `n_features_in_`)
        Integer coordinates of the occupied grid cells, in label order
        (``method="grid"`` only).
    n_features_in_ : int
        Number of coordinates per position (normally 2: x and y).
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of the coordinates, when ``X`` has string column names.

    See Also
    --------
    sklearn.cluster.KMeans : The clustering behind ``method="kmeans"``.
    sklearn.preprocessing.KBinsDiscretizer : Per-feature binning; this class bins
        positions jointly.

    Notes
    -----
    :meth:`transform` returns one integer column, the place of each position, so
    that the quantizer fits in a pipeline or a ``ColumnTransformer``; use
    ``transform(X)[:, 0]`` (or ``.ravel()``) for a label vector. A position is
    assigned to the nearest centre (K-Means), or to its grid cell, or, when that
    cell holds no fitted position, to the nearest occupied cell's centre.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import SpatialQuantizer
    >>> t = np.linspace(0.0, 1.0, 200)
    >>> route = np.column_stack([100 * t, 20 * np.sin(6 * t)])  # metres
    >>> quantizer = SpatialQuantizer(n_places=5, random_state=0).fit(route)
    >>> labels = quantizer.transform(route)[:, 0]
    >>> labels[[0, 50, 100, 150, 199]].tolist()
    [0, 1, 2, 3, 4]
    >>> quantizer.transform([[0.0, 0.0], [100.0, 0.0]]).ravel().tolist()
    [0, 4]
    """

    _parameter_constraints = {
        "method": [StrOptions({"kmeans", "grid"})],
        "n_places": [Interval(Integral, 1, None, closed="left")],
        "cell_size": [Interval(Real, 0, None, closed="neither"), None],
        "random_state": ["random_state"],
    }

    def __init__(self, method="kmeans", n_places=100, *, cell_size=None, random_state=None):
        self.method = method
        self.n_places = n_places
        self.cell_size = cell_size
        self.random_state = random_state

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None, timestamps=None):
        """Cut the positions into places numbered by first visit.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_coordinates)
            Positions, normally two columns (x, y) in metres.
        y : None
            Ignored.
        timestamps : array-like of shape (n_samples,), default=None
            Time of each position (numbers or datetimes); sets the visiting order
            by which places are numbered. ``None`` takes the row order.

        Returns
        -------
        self : object
            The fitted quantizer.
        """
        with rollback_on_error(self):
            X = validate_data(self, X, dtype=np.float64)
            order = self._visiting_order(timestamps, X.shape[0])
            if self.method == "kmeans":
                self._fit_kmeans(X, order)
            else:
                self._fit_grid(X, order)
        return self

    def _visiting_order(self, timestamps, n_samples):
        if timestamps is None:
            return np.arange(n_samples)
        timestamps = column_or_1d(timestamps)
        if timestamps.shape[0] != n_samples:
            raise ValueError(
                f"timestamps has {timestamps.shape[0]} entries but X has {n_samples} rows; "
                "give one timestamp per position."
            )
        if not (np.issubdtype(timestamps.dtype, np.number) or np.issubdtype(timestamps.dtype, np.datetime64)):
            raise ValueError(f"timestamps must be numbers or datetimes; got dtype {timestamps.dtype}.")
        if np.issubdtype(timestamps.dtype, np.datetime64):
            missing = np.isnat(timestamps)
        else:
            missing = ~np.isfinite(timestamps)
        if missing.any():
            raise ValueError(f"timestamps contains {int(missing.sum())} missing or non-finite values.")
        return np.argsort(timestamps, kind="stable")

    def _fit_kmeans(self, X, order):
        n_distinct = np.unique(X, axis=0).shape[0]
        kmeans = KMeans(
            n_clusters=min(self.n_places, n_distinct),
            n_init=1,
            random_state=check_random_state(self.random_state),
        ).fit(X)
        raw, new = _first_visit_mapping(kmeans.labels_, order)
        centers = np.empty((raw.size, X.shape[1]))
        centers[new] = kmeans.cluster_centers_[raw]
        self.cluster_centers_ = centers
        self.n_places_ = raw.size

    def _fit_grid(self, X, order):
        origin = X.min(axis=0)
        side = self.cell_size if self.cell_size is not None else _search_cell_size(X, origin, self.n_places)
        cells, raw_labels = np.unique(_grid_cells(X, origin, side), axis=0, return_inverse=True)
        raw, new = _first_visit_mapping(raw_labels.ravel(), order)
        ordered = np.empty_like(cells)
        ordered[new] = cells[raw]
        self.cell_size_ = float(side)
        self.origin_ = origin
        self.cells_ = ordered
        self.cluster_centers_ = origin + (ordered + 0.5) * side
        self.n_places_ = ordered.shape[0]

    def transform(self, X):
        """Place of each position.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_coordinates)
            Positions, in the coordinates seen by :meth:`fit`.

        Returns
        -------
        places : ndarray of shape (n_samples, 1), dtype int64
            Place label of each position, in ``0 .. n_places_ - 1``.
        """
        check_is_fitted(self)
        method = checked_params(self, ("method",), "transform")["method"]
        X = validate_data(self, X, dtype=np.float64, reset=False)
        nearest = pairwise_distances_argmin(X, self.cluster_centers_) if X.shape[0] else np.empty(0, np.int64)
        if method == "grid":
            cells = _grid_cells(X, self.origin_, self.cell_size_)
            # Label the union of fitted and queried cells at once: a queried cell
            # that is one of the fitted ones takes that cell's place.
            _, inverse = np.unique(np.vstack([self.cells_, cells]), axis=0, return_inverse=True)
            inverse = inverse.ravel()
            place_of = np.full(inverse.max() + 1, -1, dtype=np.int64)
            place_of[inverse[: self.n_places_]] = np.arange(self.n_places_)
            in_cell = place_of[inverse[self.n_places_ :]]
            nearest = np.where(in_cell >= 0, in_cell, nearest)
        return nearest.astype(np.int64).reshape(-1, 1)

    def get_feature_names_out(self, input_features=None):
        """Name of the output column: ``["place"]``.

        Parameters
        ----------
        input_features : array-like of str or None, default=None
            Ignored; accepted for the transformer API.

        Returns
        -------
        feature_names_out : ndarray of str objects
            ``array(["place"], dtype=object)``.
        """
        check_is_fitted(self)
        return np.asarray(["place"], dtype=object)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        # The output is an integer label whatever the input dtype.
        tags.transformer_tags.preserves_dtype = []
        return tags
