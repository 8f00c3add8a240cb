"""Retrieval: every training frame is kept, a query takes the labels of its nearest frames."""

import threading
from numbers import Integral

import numpy as np
from sklearn.neighbors import NearestNeighbors
from sklearn.preprocessing import normalize
from sklearn.utils._param_validation import Interval, StrOptions

from ._streaming import StreamingClassifier


def _appended(buffer, n_used, rows):
    """``rows`` written after the first ``n_used`` rows of ``buffer``, grown geometrically.

    The buffer's capacity doubles when it is full, so that a stream of many small
    calls copies each row O(1) times on average instead of once per call. Rows beyond
    ``n_used`` are free: writing there leaves the learned frames untouched.
    """
    needed = n_used + rows.shape[0]
    if buffer is None or buffer.shape[0] < needed:
        capacity = max(needed, 2 * (0 if buffer is None else buffer.shape[0]))
        dtype = rows.dtype if buffer is None else buffer.dtype
        grown = np.empty((capacity, *rows.shape[1:]), dtype=dtype)
        if n_used:
            grown[:n_used] = buffer[:n_used]
        buffer = grown
    buffer[n_used:needed] = rows
    return buffer


class _SklearnIndex:
    """Brute-force search over ``frames`` by sklearn's ``NearestNeighbors``, fitted on first use.

    ``NearestNeighbors.fit`` validates every stored frame (O(n d)); fitting it at each
    ``partial_fit`` would cost O(n^2 d / B) over a stream of many small calls. Fitted
    at the first query instead and kept until a call adds frames (which makes a new
    index), it is fitted once per stretch of queries.
    """

    def __init__(self, frames, metric):
        self.frames = frames
        self.metric = metric
        self.fitted = None

    def kneighbors(self, X, n_neighbors):
        if self.fitted is None:
            self.fitted = NearestNeighbors(algorithm="brute", metric=self.metric).fit(self.frames)
        return self.fitted.kneighbors(X, n_neighbors)


class _FaissIndex:
    """faiss's flat index over the first frames of the store, brought up to date at each query.

    ``partial_fit`` never touches it: a query adds the frames stored since the last
    one (``n_indexed`` on), so a call that fails leaves the index as it was, and the
    estimator can be restored from its attribute dict alone (``_rebinds_state``).
    """

    def __init__(self, n_features, metric):
        import faiss  # optional: only the faiss backend needs it

        self.metric = metric
        self.index = faiss.IndexFlatIP(n_features) if metric == "cosine" else faiss.IndexFlatL2(n_features)
        self.n_indexed = 0
        self.lock = threading.Lock()  # queries from several threads add each frame once

    def kneighbors(self, frames, X, n_neighbors):
        """``(similarities or squared distances, indices)`` of ``X`` among all of ``frames``."""
        with self.lock:
            if self.n_indexed > frames.shape[0]:  # a store rolled back past frames a query had indexed
                self.index.reset()
                self.n_indexed = 0
            if self.n_indexed < frames.shape[0]:
                self.index.add(_faiss_rows(frames[self.n_indexed :], self.metric))
                self.n_indexed = frames.shape[0]
            return self.index.search(_faiss_rows(X, self.metric), n_neighbors)


def _build_index(frames, metric, backend):
    """A nearest-neighbour index over ``frames`` (a view of the stored rows)."""
    if backend == "sklearn":
        return _SklearnIndex(frames, metric)
    return _FaissIndex(frames.shape[1], metric)


def _faiss_rows(X, metric):
    # Inner products of L2-normalized rows are cosine similarities; faiss works in float32.
    rows = normalize(X) if metric == "cosine" else X
    return np.ascontiguousarray(rows, dtype=np.float32)


class KNNRetrieval(StreamingClassifier):
    """k-nearest-neighbour retrieval over every training frame, streamed.

    The place-recognition baseline: each ``partial_fit`` call appends its rows to the
    database of stored frames (in the order they were streamed), and a query is given
    the majority label of its ``n_neighbors`` nearest frames. :meth:`kneighbors` returns
    the ranked frames themselves (so that Recall@N can use their own positions) and
    :meth:`score_samples` the similarity to the nearest one (a confidence for open-set
    decisions). Memory grows with the number of frames, unlike a classifier's state.

    Parameters
    ----------
    n_neighbors : int, default=1
        Frames that vote for a query's label; ties between labels go to the smallest
        label, as in :class:`sklearn.neighbors.KNeighborsClassifier`. While fewer
        frames are stored, all of them vote.
    metric : {"cosine", "euclidean"}, default="cosine"
        Distance between rows: cosine distance ``1 - cos`` or Euclidean distance.
    backend : {"sklearn", "faiss"}, default="sklearn"
        ``"sklearn"``: exact search by :class:`sklearn.neighbors.NearestNeighbors`
        (``algorithm="brute"``). ``"faiss"``: exact search by faiss's flat index
        (``IndexFlatIP`` on L2-normalized rows for cosine, ``IndexFlatL2`` for
        Euclidean), in float32; it needs the optional ``faiss-cpu`` package and gives
        the same neighbours up to float32 rounding of near-equal distances. The faiss
        index is never rebuilt: it takes the frames stored since the last query at
        the next one.

    Notes
    -----
    Frames are stored in the dtype of the first call's rows when it is float32 (as
    DINOv2 descriptors often are), else in float64; later rows and queries are cast to
    it. The storage grows geometrically (its capacity doubles when full), so it holds
    up to twice the stored frames; a pickle holds only the frames.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted labels, declared or met.
    class_count_ : ndarray of shape (n_classes,)
        Stored frames of each class (0 for a declared label not met yet).
    n_samples_fit_ : int
        Number of stored frames.
    n_features_in_ : int
        Number of features.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Column names, when ``X`` was a DataFrame with string column names.

    See Also
    --------
    sklearn.neighbors.KNeighborsClassifier : The batch classifier it equals.
    NearestClassMean : One mean per class instead of every frame.

    Examples
    --------
    >>> from baselines import KNNRetrieval
    >>> knn = KNNRetrieval().partial_fit([[1, 0], [0, 1]], ["a", "b"])
    >>> knn = knn.partial_fit([[-1, 0]], ["c"])
    >>> knn.predict([[0.9, 0.1], [-2, 0.5]])
    array(['a', 'c'], dtype='<U1')
    >>> distances, frames = knn.kneighbors([[0.9, 0.1]], n_neighbors=2)
    >>> frames
    array([[0, 1]])
    >>> knn.score_samples([[2, 0]])
    array([1.])
    """

    _parameter_constraints: dict = {
        "n_neighbors": [Interval(Integral, 1, None, closed="left")],
        "metric": [StrOptions({"cosine", "euclidean"})],
        "backend": [StrOptions({"sklearn", "faiss"})],
    }

    def __init__(self, n_neighbors=1, metric="cosine", backend="sklearn"):
        self.n_neighbors = n_neighbors
        self.metric = metric
        self.backend = backend

    # float32 descriptors are stored as float32: half the memory of float64 copies.
    _dtypes = [np.float64, np.float32]

    # Read by IncrementalPipeline and rollback_on_error: a call writes only to free
    # rows of the buffers or to new objects, so a failed call is undone by the
    # attribute dict, without a deep copy of the store (O(frames) per call).
    _rebinds_state = True

    def _update(self, X, codes, position, n_classes):
        first_call = not hasattr(self, "n_samples_fit_")
        n_stored = 0 if first_call else self.n_samples_fit_
        frame_codes = None if first_call else self._frame_codes
        if not first_call and not np.array_equal(position, np.arange(position.size)):
            # A new label sorted before known ones: the stored codes move with it.
            frame_codes = position[frame_codes[:n_stored]]
        # The new rows go to the free part of the buffers (or to grown copies): the
        # stored frames and the index are not changed, so restoring the attribute
        # dict undoes a failed call (_rebinds_state).
        frames = _appended(None if first_call else self._frames, n_stored, X)
        frame_codes = _appended(frame_codes, n_stored, codes)
        n_total = n_stored + X.shape[0]
        if self.backend == "faiss" and not first_call:
            index = self._index  # it takes the new frames at the next query
        else:
            index = _build_index(frames[:n_total], self.metric, self.backend)
        return {
            "_frames": frames,
            "_frame_codes": frame_codes,
            "_index": index,
            "n_samples_fit_": n_total,
        }

    def __getstate__(self):
        # Only the stored frames are saved: not the free rows of the buffers, not the
        # index (a faiss index cannot be pickled; the sklearn one holds a view).
        state = dict(super().__getstate__())  # object's own __getstate__ gives __dict__ itself
        if "n_samples_fit_" in state:
            n_stored = state["n_samples_fit_"]
            state["_frames"] = state["_frames"][:n_stored].copy()
            state["_frame_codes"] = state["_frame_codes"][:n_stored].copy()
            del state["_index"]
        return state

    def __setstate__(self, state):
        super().__setstate__(state)
        if "n_samples_fit_" in state:
            self._index = _build_index(self._frames, self.metric, self.backend)

    def kneighbors(self, X, n_neighbors=None, return_distance=True):
        """The stored frames nearest to each query, best first.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query rows.
        n_neighbors : int, default=None
            Frames to return per query (``self.n_neighbors`` when None); at most the
            number of stored frames.
        return_distance : bool, default=True
            Whether to return the distances too.

        Returns
        -------
        distances : ndarray of shape (n_queries, n_neighbors)
            Distances to the frames (cosine distance ``1 - cos`` or Euclidean),
            increasing. Only when ``return_distance`` is True.
        indices : ndarray of shape (n_queries, n_neighbors)
            Indices of the frames in the order they were streamed (``0`` is the first
            row of the first call).
        """
        X = self._validate_query(X).astype(self._frames.dtype, copy=False)
        if n_neighbors is None:
            n_neighbors = self.n_neighbors
        if not isinstance(n_neighbors, Integral) or isinstance(n_neighbors, bool) or n_neighbors < 1:
            raise ValueError(f"n_neighbors must be a positive integer; got {n_neighbors!r}.")
        n_neighbors = min(int(n_neighbors), self.n_samples_fit_)
        if self.backend == "sklearn":
            distances, indices = self._index.kneighbors(X, n_neighbors)
        else:
            similarities, indices = self._index.kneighbors(self._frames[: self.n_samples_fit_], X, n_neighbors)
            similarities = similarities.astype(np.float64)
            distances = (
                1.0 - similarities
                if self.metric == "cosine"
                else np.sqrt(np.maximum(similarities, 0.0))  # IndexFlatL2 gives squares
            )
            indices = indices.astype(np.intp)
        return (distances, indices) if return_distance else indices

    def predict_proba(self, X):
        """Share of the ``n_neighbors`` nearest frames of each class.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query rows.

        Returns
        -------
        ndarray of shape (n_samples, n_classes)
            The votes, columns as ``classes_``.
        """
        indices = self.kneighbors(X, return_distance=False)
        votes = self._frame_codes[indices]
        n_classes = self.classes_.size
        counts = np.zeros((votes.shape[0], n_classes))
        np.add.at(counts, (np.arange(votes.shape[0])[:, None], votes), 1.0)
        return counts / votes.shape[1]

    def predict(self, X):
        """The majority label of each row's nearest frames (ties: the smallest label).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query rows.

        Returns
        -------
        ndarray of shape (n_samples,)
            Predicted labels.
        """
        proba = self.predict_proba(X)
        return self.classes_[np.argmax(proba, axis=1)]

    def score_samples(self, X):
        """Familiarity of each row: its similarity to the nearest stored frame.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query rows.

        Returns
        -------
        ndarray of shape (n_samples,)
            The cosine similarity to the nearest frame (``metric="cosine"``) or minus
            the Euclidean distance to it; higher = more like a learned frame, the
            convention of sklearn's outlier detectors.
        """
        distances, _ = self.kneighbors(X, n_neighbors=1)
        nearest = distances[:, 0]
        return 1.0 - nearest if self.metric == "cosine" else -nearest
