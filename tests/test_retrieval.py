"""KNNRetrieval against sklearn's batch k-nearest-neighbour classifier, streamed."""

import doctest
import pickle
import subprocess
import sys
import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.neighbors import KNeighborsClassifier, NearestNeighbors

import baselines.retrieval
from baselines import KNNRetrieval

# Uneven calls; labels arrive task by task and a new label may sort before known ones.
CALL_SIZES = [7, 1, 30, 2, 45, 15]
LABEL_ORDER = np.array([5, 2, 8, 0, 3, 7, 1, 4, 6, 9])


def _stream(seed=0, n_features=12):
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(10, n_features))
    n_rows = sum(CALL_SIZES)
    # Two classes per call, from a label order that is not sorted.
    y = np.concatenate(
        [
            rng.choice(LABEL_ORDER[2 * (i % 5) : 2 * (i % 5) + 2], size)
            for i, size in enumerate(CALL_SIZES)
        ]
    )
    X = centers[y] + 0.8 * rng.normal(size=(n_rows, n_features))
    X_test = centers[rng.integers(0, 10, 60)] + 0.8 * rng.normal(size=(60, n_features))
    return X, y, X_test


def _calls():
    bounds = np.cumsum([0, *CALL_SIZES])
    for start, stop in zip(bounds[:-1], bounds[1:]):
        yield start, stop


@pytest.mark.parametrize("n_neighbors", [1, 3, 10])
def test_streamed_retrieval_equals_sklearns_knn_after_every_call(n_neighbors):
    X, y, X_test = _stream()
    knn = KNNRetrieval(n_neighbors=n_neighbors)
    for start, stop in _calls():
        knn.partial_fit(X[start:stop], y[start:stop])
        if stop < n_neighbors:
            continue
        reference = KNeighborsClassifier(
            n_neighbors=n_neighbors, algorithm="brute", metric="cosine"
        ).fit(X[:stop], y[:stop])
        assert_array_equal(knn.classes_, reference.classes_)
        assert_array_equal(knn.predict(X_test), reference.predict(X_test))
        assert_allclose(knn.predict_proba(X_test), reference.predict_proba(X_test))
        distances, indices = knn.kneighbors(X_test)
        want_distances, want_indices = reference.kneighbors(X_test)
        assert_array_equal(indices, want_indices)
        assert_allclose(distances, want_distances, atol=1e-12)


def test_float32_frames_are_stored_as_float32_and_match_sklearn():
    X, y, X_test = _stream()
    X32, X_test32 = X.astype(np.float32), X_test.astype(np.float32)
    knn = KNNRetrieval(n_neighbors=3).partial_fit(X32[:7], y[:7])
    knn.partial_fit(X[7:], y[7:])  # a float64 call joins the float32 store
    assert knn._frames.dtype == np.float32
    reference = KNeighborsClassifier(n_neighbors=3, algorithm="brute", metric="cosine").fit(X32, y)
    assert_array_equal(knn.predict(X_test32), reference.predict(X_test32))
    assert_array_equal(knn.kneighbors(X_test)[1], reference.kneighbors(X_test32)[1])


def test_votes_tie_to_the_smallest_label_as_in_sklearn():
    # Two frames at the same cosine distance 0 from the query, labels 7 and 3.
    X = np.array([[1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    y = np.array([7, 3, 5])
    knn = KNNRetrieval(n_neighbors=2).partial_fit(X[:1], y[:1]).partial_fit(X[1:], y[1:])
    reference = KNeighborsClassifier(n_neighbors=2, algorithm="brute", metric="cosine")
    assert knn.predict([[1.0, 0.0]])[0] == 3 == reference.fit(X, y).predict([[1.0, 0.0]])[0]


def test_all_stored_frames_vote_while_fewer_than_n_neighbors_are_stored():
    knn = KNNRetrieval(n_neighbors=5).partial_fit([[1.0, 0.0], [1.0, 0.1], [0.0, 1.0]], [0, 0, 1])
    assert_allclose(knn.predict_proba([[0.0, 1.0]]), [[2 / 3, 1 / 3]])
    assert knn.kneighbors([[1.0, 0.0]], n_neighbors=20)[1].shape == (1, 3)


def test_kneighbors_returns_frames_in_streaming_order_best_first():
    X, y, X_test = _stream()
    knn = KNNRetrieval()
    for start, stop in _calls():
        knn.partial_fit(X[start:stop], y[start:stop])
    distances, indices = knn.kneighbors(X_test, n_neighbors=20)
    want_distances, want_indices = (
        NearestNeighbors(n_neighbors=20, algorithm="brute", metric="cosine").fit(X).kneighbors(X_test)
    )
    assert_array_equal(indices, want_indices)
    assert_allclose(distances, want_distances, atol=1e-12)
    assert np.all(np.diff(distances, axis=1) >= 0)
    assert_array_equal(knn.kneighbors(X_test, 4, return_distance=False), indices[:, :4])


def test_score_samples_is_the_cosine_similarity_to_the_nearest_frame():
    X, y, X_test = _stream()
    knn = KNNRetrieval(n_neighbors=3).fit(X, y)
    unit = X / np.linalg.norm(X, axis=1, keepdims=True)
    unit_test = X_test / np.linalg.norm(X_test, axis=1, keepdims=True)
    assert_allclose(knn.score_samples(X_test), (unit_test @ unit.T).max(axis=1), atol=1e-12)
    euclidean = KNNRetrieval(metric="euclidean").fit(X, y)
    nearest = np.linalg.norm(X_test[:, None] - X[None], axis=2).min(axis=1)
    assert_allclose(euclidean.score_samples(X_test), -nearest, atol=1e-12)


@pytest.mark.parametrize("metric", ["cosine", "euclidean"])
def test_faiss_backend_returns_the_same_neighbours(metric):
    pytest.importorskip("faiss")
    X, y, X_test = _stream()
    exact, fast = KNNRetrieval(n_neighbors=3, metric=metric), KNNRetrieval(
        n_neighbors=3, metric=metric, backend="faiss"
    )
    index_objects = []
    for start, stop in _calls():
        exact.partial_fit(X[start:stop], y[start:stop])
        fast.partial_fit(X[start:stop], y[start:stop])
        index_objects.append(fast._index)
        distances, indices = fast.kneighbors(X_test, n_neighbors=min(10, stop))
        want_distances, want_indices = exact.kneighbors(X_test, n_neighbors=min(10, stop))
        assert_array_equal(indices, want_indices)
        assert_allclose(distances, want_distances, atol=1e-5)  # faiss computes in float32
        assert_array_equal(fast.predict(X_test), exact.predict(X_test))
    # The faiss index grew with each call; it was never rebuilt.
    assert all(index is index_objects[0] for index in index_objects)


@pytest.mark.parametrize("backend", ["sklearn", "faiss"])
def test_pickled_mid_stream_continues_identically(backend):
    if backend == "faiss":
        pytest.importorskip("faiss")
    X, y, X_test = _stream()
    calls = list(_calls())
    knn = KNNRetrieval(n_neighbors=3, backend=backend)
    for start, stop in calls[:3]:
        knn.partial_fit(X[start:stop], y[start:stop])
    restored = pickle.loads(pickle.dumps(knn))
    assert_array_equal(restored.predict(X_test), knn.predict(X_test))
    for start, stop in calls[3:]:
        knn.partial_fit(X[start:stop], y[start:stop])
        restored.partial_fit(X[start:stop], y[start:stop])
    for got, want in zip(restored.kneighbors(X_test, 10), knn.kneighbors(X_test, 10)):
        assert_array_equal(got, want)
    assert_array_equal(restored.predict_proba(X_test), knn.predict_proba(X_test))


def test_pickle_holds_only_the_stored_frames():
    X, y, _ = _stream()
    knn = KNNRetrieval()
    for row in range(33):
        knn.partial_fit(X[row : row + 1], y[row : row + 1])
    assert knn._frames.shape[0] > 33  # free rows of the grown buffer ...
    assert pickle.loads(pickle.dumps(knn))._frames.shape[0] == 33  # ... are not saved


def test_storage_grows_geometrically_over_many_small_calls():
    rng = np.random.default_rng(0)
    knn = KNNRetrieval()
    reallocations, buffer = 0, None
    for row in range(1000):
        knn.partial_fit(rng.normal(size=(1, 4)), [row % 3])
        reallocations += knn._frames is not buffer
        buffer = knn._frames
        assert knn._frames.shape[0] <= 2 * knn.n_samples_fit_
    # Each row is copied O(1) times on average: log2(1000) reallocations, not 1000.
    assert reallocations == 11
    assert knn.n_samples_fit_ == 1000


def test_predict_reuses_the_index_until_a_call_adds_frames():
    X, y, X_test = _stream()
    knn = KNNRetrieval().fit(X[:40], y[:40])
    index = knn._index
    knn.predict(X_test)
    searcher = index.fitted
    knn.kneighbors(X_test, 5)
    knn.score_samples(X_test)
    assert knn._index is index and index.fitted is searcher
    knn.partial_fit(X[40:], y[40:])
    assert knn._index is not index
    assert knn._index.fitted is None  # fitted at the next query, not by partial_fit
    assert knn.n_samples_fit_ == X.shape[0]


def test_declared_classes_without_frames_are_never_predicted():
    knn = KNNRetrieval(n_neighbors=2).partial_fit([[1.0, 0.0], [0.0, 1.0]], [1, 3], classes=[0, 1, 2, 3])
    assert_array_equal(knn.classes_, [0, 1, 2, 3])
    assert_array_equal(knn.class_count_, [0, 1, 0, 1])
    proba = knn.predict_proba([[1.0, 0.1]])
    assert_allclose(proba, [[0.0, 0.5, 0.0, 0.5]])
    assert knn.predict([[1.0, 0.1]])[0] == 1


def test_a_failed_call_changes_nothing():
    X, y, X_test = _stream()
    knn = KNNRetrieval(n_neighbors=3).fit(X[:40], y[:40])
    before = pickle.dumps(knn)
    with pytest.raises(ValueError, match="features"):
        knn.partial_fit(X[:5, :4], y[:5])
    with pytest.raises(ValueError, match="Mix of label input types"):
        knn.partial_fit(X[:2], np.array(["a", "b"]))
    with pytest.raises(ValueError, match="NaN"):
        knn.partial_fit(np.full((2, X.shape[1]), np.nan), y[:2])
    assert pickle.dumps(knn) == before


def test_kneighbors_rejects_a_bad_n_neighbors():
    knn = KNNRetrieval().fit([[1.0, 0.0], [0.0, 1.0]], [0, 1])
    with pytest.raises(ValueError, match="positive integer"):
        knn.kneighbors([[1.0, 0.0]], n_neighbors=0)


def test_import_baselines_does_not_import_torch():
    code = (
        "import sys, baselines; baselines.KNNRetrieval; baselines.RanPAC; "
        "baselines.StreamingLDA; baselines.NearestClassMean; baselines.ReplayBuffer; "
        "assert 'torch' not in sys.modules, 'torch was imported'; "
        "assert set(baselines.__all__) <= set(dir(baselines)); "
        "assert 'LwFClassifier' in baselines.__all__"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_neural_baselines_are_imported_on_first_use():
    pytest.importorskip("torch")
    from baselines import LwFClassifier
    from baselines.lwf import LwFClassifier as defined

    assert LwFClassifier is defined
    with pytest.raises(AttributeError, match="no attribute 'NoSuchBaseline'"):
        import baselines

        baselines.NoSuchBaseline  # noqa: B018


def test_docstring_examples_run():
    result = doctest.testmod(baselines.retrieval, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0


@pytest.mark.parametrize("name", ["KNNRetrieval", "NearestClassMean", "StreamingLDA", "RanPAC"])
def test_a_small_call_of_many_places_draws_no_regression_hint(name):
    # 30 rows of 30 places: sklearn's target check would hint at a regression target.
    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(30, 8)), np.arange(30)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        getattr(baselines, name)().partial_fit(X, y, classes=np.arange(40)).partial_fit(X[:5], y[:5])
    with pytest.raises(ValueError, match="Unknown label type"):
        getattr(baselines, name)().partial_fit(X[:3], np.array([0.5, 1.5, 2.25]))


@pytest.mark.parametrize("backend", ["sklearn", "faiss"])
def test_a_failed_pipeline_call_is_undone_without_copying_the_store(backend, monkeypatch):
    if backend == "faiss":
        pytest.importorskip("faiss")
    import copy

    from sklearn_acil import SessionAligner, make_incremental_pipeline

    X, y, X_test = _stream()
    pipeline = make_incremental_pipeline(SessionAligner(), KNNRetrieval(n_neighbors=3, backend=backend))
    pipeline.partial_fit(X[:40], y[:40])
    knn = pipeline[-1]
    before = knn.kneighbors(X_test, 5)
    frames, index, n_stored = knn._frames, knn._index, knn.n_samples_fit_

    deep_copies = []
    real_deepcopy = copy.deepcopy

    def counting_deepcopy(obj, *args, **kwargs):
        deep_copies.append(type(obj).__name__)
        return real_deepcopy(obj, *args, **kwargs)

    monkeypatch.setattr(copy, "deepcopy", counting_deepcopy)
    # a failure after the call's rows are written into the frames' buffer: at the labels'
    real_appended = baselines.retrieval._appended

    def failing_appended(buffer, n_used, rows):
        grown = real_appended(buffer, n_used, rows)
        if rows.ndim == 1:  # the labels, written after the frames
            raise RuntimeError("injected failure")
        return grown

    monkeypatch.setattr(baselines.retrieval, "_appended", failing_appended)
    with pytest.raises(RuntimeError, match="injected"):
        pipeline.partial_fit(X[40:], y[40:])
    monkeypatch.undo()
    assert "KNNRetrieval" not in deep_copies  # the store is restored by its attribute dict
    assert knn._frames is frames and knn._index is index and knn.n_samples_fit_ == n_stored
    for got, want in zip(knn.kneighbors(X_test, 5), before):
        assert_array_equal(got, want)
    # and it goes on as if the failed call had never been made
    pipeline.partial_fit(X[40:], y[40:])
    fresh = KNNRetrieval(n_neighbors=3, backend=backend).fit(X, y)
    assert_array_equal(knn.kneighbors(X_test, 5)[1], fresh.kneighbors(X_test, 5)[1])


def test_faiss_index_takes_new_frames_at_the_next_query():
    pytest.importorskip("faiss")
    X, y, X_test = _stream()
    knn = KNNRetrieval(backend="faiss").partial_fit(X[:30], y[:30])
    knn.predict(X_test)
    assert knn._index.n_indexed == 30
    knn.partial_fit(X[30:], y[30:])
    assert knn._index.n_indexed == 30  # partial_fit leaves the index alone
    knn.predict(X_test)
    assert knn._index.n_indexed == knn._index.index.ntotal == X.shape[0]
