"""dask_partial_fit: one call from Dask chunks equals one in-memory partial_fit."""

import logging
import pickle
import re
import subprocess
import sys
import warnings
from pathlib import Path

import joblib
import numpy as np
import pytest
from sklearn.cluster import KMeans
from sklearn.decomposition import PCA
from sklearn.exceptions import NotFittedError
from sklearn.linear_model import SGDClassifier
from sklearn.preprocessing import normalize
from sklearn.random_projection import GaussianRandomProjection

from sklearn_acil import ACILClassifier, SLAMClassifier, make_variant
from _streams import blobs

dask = pytest.importorskip("dask")
da = pytest.importorskip("dask.array")
distributed = pytest.importorskip("distributed")

from sklearn_acil.distributed import dask_partial_fit, dask_unlearn  # noqa: E402

N_CLASSES = 10
N_FEATURES = 12
# Uneven row chunks, one of a single row.
CHUNKS = (23, 1, 57, 40, 9)


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        worker_dashboard_address=":0",
        scheduler_port=0,
        silence_logs=logging.ERROR,
    ) as cluster, distributed.Client(cluster, timeout="60s") as client:
        yield client


@pytest.fixture
def in_process():
    """Dask's synchronous scheduler, for tests about the arithmetic, not the cluster."""
    with dask.config.set(scheduler="synchronous"):
        yield


def _stream(seed=0, n_rows=390):
    rng = np.random.default_rng(seed)
    X, y = blobs(
        n_classes=N_CLASSES, n_rows=n_rows, n_features=N_FEATURES, scale=1.0, noise=0.6, seed=rng
    )
    weights = rng.integers(0, 3, size=n_rows).astype(np.float64)
    return X, y, weights


def _tasks(y):
    """Three class-incremental tasks, of uneven sizes."""
    return [y < 3, (y >= 3) & (y < 7), y >= 7]


def _dask_rows(X, chunks=CHUNKS):
    """``X`` as a dask array in uneven row chunks (the pattern repeated to its length)."""
    sizes, left = [], X.shape[0]
    while left:
        for size in chunks:
            size = min(size, left)
            if size:
                sizes.append(size)
            left -= size
    return da.from_array(X, chunks=(tuple(sizes), X.shape[1]))


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _assert_same_model(got, want, X):
    assert np.array_equal(got.classes_, want.classes_)
    assert np.array_equal(got.learned_mask_, want.learned_mask_)
    assert got.n_calls_ == want.n_calls_
    assert got.n_features_in_ == want.n_features_in_
    assert _relative(got.partition_centers_, want.partition_centers_) < 1e-12
    for mine, theirs in zip(got._snapshot.components, want._snapshot.components, strict=True):
        # The same stored form (R for Cholesky, K for Woodbury) as partial_fit leaves.
        assert (mine.precision is None) == (theirs.precision is None)
    for mine, theirs in zip(got._snapshot.weights(), want._snapshot.weights(), strict=True):
        assert _relative(mine, theirs) < 1e-9
    assert np.allclose(got.decision_function(X), want.decision_function(X), rtol=1e-9, atol=1e-9)


# Which calls of the stream go through Dask; a GMM partition is fitted by the first
# call, which must be made in memory.
_MIXED = (False, True, False, True)
_DASK_AFTER_FIRST = (False, True, True, True)
_ALL_DASK = (True, True, True, True)


@pytest.mark.cluster
@pytest.mark.parametrize(
    "name, through_dask",
    [
        ("acil", _ALL_DASK),
        ("uacil", _ALL_DASK),
        ("uacil", _MIXED),
        ("hacil", _MIXED),
        ("gmm-acil", _DASK_AFTER_FIRST),
        ("slam", _DASK_AFTER_FIRST),
        ("slam", _MIXED),
    ],
)
def test_dask_calls_equal_in_memory_calls(client, name, through_dask):
    X, y, weights = _stream(1)
    tasks = _tasks(y) + [np.arange(len(y)) % 4 == 0]  # a last call revisiting old classes

    def make():
        if name == "acil":
            return ACILClassifier()
        return make_variant(name, random_state=0)

    in_memory, streamed = make(), make()
    with distributed.get_task_stream(client) as tasks_run:
        for t, (rows, use_dask) in enumerate(zip(tasks, through_dask)):
            classes = np.arange(N_CLASSES) if t == 0 else None
            Xt, yt, wt = X[rows], y[rows], weights[rows]
            in_memory.partial_fit(Xt, yt, classes=classes, sample_weight=wt)
            if use_dask:
                dask_partial_fit(
                    streamed, _dask_rows(Xt), da.from_array(yt, chunks=50), classes, wt
                )
            else:
                streamed.partial_fit(Xt, yt, classes=classes, sample_weight=wt)
    # The reductions ran on the cluster's workers.
    assert {task["worker"] for task in tasks_run.data} & set(client.scheduler_info()["workers"])
    _assert_same_model(streamed, in_memory, X)


@pytest.mark.parametrize("solver", ["cholesky", "woodbury", "auto"])
def test_each_solver_keeps_its_form(in_process, solver):
    X, y, weights = _stream(2, n_rows=120)
    in_memory = make_variant("u+h", solver=solver)
    streamed = make_variant("u+h", solver=solver)
    # Calls of 1, 3 and many rows: "auto" picks Woodbury for the small ones.
    for rows in (np.arange(1), np.arange(1, 4), np.arange(4, 120)):
        in_memory.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES), sample_weight=weights[rows])
        dask_partial_fit(
            streamed, _dask_rows(X[rows]), y[rows], np.arange(N_CLASSES), weights[rows]
        )
    _assert_same_model(streamed, in_memory, X)


@pytest.mark.cluster
def test_first_call_fits_a_random_projection_from_the_shape(client):
    X, y, _ = _stream(3)
    params = dict(projection=GaussianRandomProjection(n_components=6, random_state=0))
    in_memory = make_variant("uacil", **params).partial_fit(X, y)
    streamed = dask_partial_fit(make_variant("uacil", **params), _dask_rows(X), y)
    assert np.array_equal(streamed.projection_.components_, in_memory.projection_.components_)
    _assert_same_model(streamed, in_memory, X)


@pytest.mark.cluster
def test_growing_string_labels_equal_in_memory(client):
    X, y, _ = _stream(4)
    labels = np.array([f"place-{c:02d}" for c in y])
    in_memory, streamed = make_variant("hacil"), make_variant("hacil")
    for task in ([7, 9], [1, 3, 8], [0, 2, 4, 5, 6]):
        rows = np.isin(y, task)
        in_memory.partial_fit(X[rows], labels[rows])
        dask_partial_fit(streamed, _dask_rows(X[rows]), labels[rows])
    _assert_same_model(streamed, in_memory, X)


def test_chunking_and_fan_in_do_not_change_the_result(in_process):
    X, y, weights = _stream(5, n_rows=80)
    results = []
    for chunks, split_every in [((80,), 2), ((1, 2, 5), 2), ((30, 13), 3), ((7,), 8)]:
        est = dask_partial_fit(
            make_variant("uacil"), _dask_rows(X, chunks), y, sample_weight=weights,
            split_every=split_every,
        )
        results.append(est._snapshot.weights()[0])
    for got in results[1:]:
        assert _relative(got, results[0]) < 1e-12


def test_float32_chunks_are_accumulated_in_float64(in_process):
    X, y, _ = _stream(6)
    X32 = X.astype(np.float32)
    streamed = dask_partial_fit(ACILClassifier(), _dask_rows(X32), y)
    in_memory = ACILClassifier().partial_fit(X32, y)
    assert streamed._snapshot.components[0].precision.dtype == np.float64
    _assert_same_model(streamed, in_memory, X)


def test_first_gmm_call_must_be_in_memory(in_process):
    X, y, _ = _stream(7)
    est = SLAMClassifier(random_state=0)
    with pytest.raises(ValueError, match="not a reduction"):
        dask_partial_fit(est, _dask_rows(X), y)
    assert not hasattr(est, "classes_")
    with pytest.raises(ValueError, match="PCA"):
        dask_partial_fit(ACILClassifier(projection=PCA(4)), _dask_rows(X), y)


def test_first_mixture_call_with_a_given_partition(in_process):
    X, y, weights = _stream(11)
    centers = KMeans(8, n_init="auto", random_state=0).fit(normalize(X[:60])).cluster_centers_
    in_memory, streamed = (make_variant("slam", partition=centers) for _ in range(2))
    for t, rows in enumerate(_tasks(y)):
        classes = np.arange(N_CLASSES) if t == 0 else None
        in_memory.partial_fit(X[rows], y[rows], classes=classes, sample_weight=weights[rows])
        dask_partial_fit(streamed, _dask_rows(X[rows]), y[rows], classes, weights[rows])
    assert np.array_equal(streamed.partition_centers_, centers)
    _assert_same_model(streamed, in_memory, X)


def _fitted():
    X, y, _ = _stream(8)
    est = SLAMClassifier(random_state=0).partial_fit(X[y < 6], y[y < 6], classes=np.arange(8))
    return est, X, y


def _with_nan(X):
    X = X.copy()
    X[100, 3] = np.nan
    return X


@pytest.mark.cluster
@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(_with_nan(X)), y), ValueError, "NaN"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(np.full_like(X, np.inf)), y), ValueError, "infinity"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X[:, :5]), y), ValueError, "features"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X)[:0], y[:0]), ValueError, "0 sample"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X), y[:-1]), ValueError, "inconsistent numbers"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X), y + 0.5), ValueError, "Unknown label type"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X), y.astype(str)), ValueError, "Mix of label input types"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X), y, classes=np.arange(3)), ValueError, "leaves out"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X), y, sample_weight=-np.ones(len(y))), ValueError, "Negative values"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X), y, sample_weight=np.zeros(len(y))), ValueError, "non-zero"),
        (lambda est, X, y: dask_partial_fit(est, X, y), TypeError, "dask array"),
        (lambda est, X, y: dask_partial_fit(est, _dask_rows(X), y, split_every=1), ValueError, "split_every"),
        (lambda est, X, y: dask_partial_fit(est.set_params(reg=-1.0), _dask_rows(X), y), ValueError, "reg"),
    ],
)
def test_failed_call_changes_nothing(client, call, error, match):
    est, X, y = _fitted()
    decision = est.decision_function(X)
    before = joblib.hash(est.__dict__)
    with pytest.raises(error, match=match):
        call(est, X, y)
    est.set_params(reg=0.1)
    assert joblib.hash(est.__dict__) == before
    assert np.array_equal(est.decision_function(X), decision)


def test_rejects_other_estimators(in_process):
    X, y, _ = _stream(9)
    with pytest.raises(TypeError, match="AnalyticClassifier"):
        dask_partial_fit(SGDClassifier(), _dask_rows(X), y)


def test_importing_the_package_does_not_import_dask():
    code = "import sys, sklearn_acil; assert not any(m.split('.')[0] == 'dask' for m in sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)



def test_many_classes_in_few_rows_are_a_classification_call(in_process):
    X = np.random.default_rng(10).normal(size=(30, 4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        streamed = dask_partial_fit(ACILClassifier(), _dask_rows(X), np.arange(30))
        in_memory = ACILClassifier().partial_fit(X, np.arange(30))
    _assert_same_model(streamed, in_memory, X)


@pytest.mark.cluster
def test_user_guide_cluster_example_runs(capsys):
    page = Path(__file__).resolve().parents[1] / "docs" / "user_guide" / "dask.md"
    example = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)[0]
    exec(compile(example, str(page), "exec"), {"__name__": "__main__"})
    assert 0.8 < float(capsys.readouterr().out.split()[-1]) <= 1.0


@pytest.mark.parametrize("name", ["acil", "uacil", "slam"])
def test_dask_unlearn_equals_unlearn_in_memory(in_process, name):
    X, y, weights = _stream(2)
    tasks = _tasks(y)

    def make():
        return ACILClassifier() if name == "acil" else make_variant(name, random_state=0)

    in_memory, streamed = make(), make()
    for est in (in_memory, streamed):
        for rows in tasks:
            est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES), sample_weight=weights[rows])
    if name == "acil":
        # One-hot targets: any learned rows, any part of their weights.
        rows = np.flatnonzero(weights > 0)[::3]
        removed = np.minimum(weights[rows], 1.0)
    else:
        rows = np.flatnonzero(tasks[1])
        removed = weights[rows]
    in_memory.unlearn(X[rows], y[rows], sample_weight=removed)
    dask_unlearn(streamed, _dask_rows(X[rows]), da.from_array(y[rows], chunks=40), removed)
    _assert_same_model(streamed, in_memory, X)


@pytest.mark.cluster
def test_dask_unlearn_runs_on_the_cluster_and_equals_never_learning(client):
    X, y, _ = _stream(3)
    tasks = _tasks(y)
    est = make_variant("u+h")
    for rows in tasks:
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    dask_unlearn(est, _dask_rows(X[tasks[0]]), y[tasks[0]])
    never = make_variant("u+h")
    for rows in tasks[1:]:
        never.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    for mine, theirs in zip(est._snapshot.weights(), never._snapshot.weights(), strict=True):
        assert _relative(mine, theirs) < 1e-9
    assert not est.learned_mask_[np.unique(y[tasks[0]])].any()


def test_failed_dask_unlearn_changes_nothing(in_process):
    X, y, _ = _stream(4)
    tasks = _tasks(y)
    est = make_variant("vanilla")
    for rows in tasks:
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    before = pickle.dumps(est)
    part = np.flatnonzero(tasks[1])[:-2]
    with pytest.raises(ValueError, match="whole calls"):
        dask_unlearn(est, _dask_rows(X[part]), y[part])
    with pytest.raises(ValueError, match="never learned"):
        dask_unlearn(est, _dask_rows(X[:5]), np.full(5, 99))
    assert pickle.dumps(est) == before
    with pytest.raises(NotFittedError):
        dask_unlearn(ACILClassifier(), _dask_rows(X), y)
