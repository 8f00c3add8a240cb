"""AnalyticClassifier: forgetting immunity, solvers, class growth, bad input, persistence."""

import pickle
import warnings

import joblib
import numpy as np
import pytest
from sklearn.cluster import KMeans
from sklearn.exceptions import NotFittedError
from sklearn.frozen import FrozenEstimator
from sklearn.base import clone
from sklearn.linear_model import Ridge
from sklearn.preprocessing import normalize
from sklearn.random_projection import GaussianRandomProjection

from sklearn_acil import (
    VARIANT_NAMES,
    ACILClassifier,
    AnalyticClassifier,
    SLAMClassifier,
    make_variant,
)
from sklearn_acil._mixture import partition_temperature, responsibilities
from scipy.special import softmax

from sklearn_acil._targets import eta_gmm, eta_hinf
from _streams import blobs

N_CLASSES = 12


def _stream(seed=0, n_rows=360, n_features=10):
    return blobs(
        n_classes=N_CLASSES, n_rows=n_rows, n_features=n_features, scale=1.0, noise=0.6, seed=seed
    )


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _random_splits(n_rows, rng, n_calls):
    cuts = np.sort(rng.choice(np.arange(1, n_rows), size=n_calls - 1, replace=False))
    return np.split(rng.permutation(n_rows), cuts)


def _closed_form(est, X, y, calls, weights=None):
    """W of each component from all rows at once, assembled from the equations.

    ``R_k = reg I + sum_t eta_t Z_t^T diag(w gamma_k) Z_t`` and
    ``Q_k = sum_t Z_t^T diag(w gamma_k) Y_t``, with each call's own targets (its
    own teacher) and its own eta, and the estimator's frozen partition.
    """
    weights = np.ones(len(y)) if weights is None else weights
    classes = np.unique(y)
    n_classes = len(classes)
    student = normalize(X if est.projection_ is None else est.projection_.transform(X))
    temperature = partition_temperature(est.T_base, est.delta, len(est.partition_centers_))
    gamma = responsibilities(student, est.partition_centers_, temperature)
    d, n_components = student.shape[1], gamma.shape[1]
    precision = [est.reg * np.eye(d) for _ in range(n_components)]
    cross = [np.zeros((d, n_classes)) for _ in range(n_components)]
    learned = set()
    for rows in calls:
        positions = np.searchsorted(classes, y[rows])
        learned |= set(positions.tolist())
        onehot = np.eye(n_classes)[positions]
        if est.targets == "onehot" and not est.unscented:
            targets = onehot
        else:
            targets = _teacher_targets(est, X[rows], onehot, weights[rows])
        eta = 1.0
        if est.gmm_scaling:
            eta *= eta_gmm(len(learned), n_classes)
        if est.hinf_gamma is not None:
            eta *= eta_hinf(est.hinf_gamma)
        for k in range(n_components):
            w = weights[rows] * gamma[rows, k]
            Z = student[rows]
            precision[k] += eta * (Z * w[:, None]).T @ Z
            cross[k] += (Z * w[:, None]).T @ targets
    return [np.linalg.solve(p, q) for p, q in zip(precision, cross)]


def _teacher_targets(est, X, onehot, weights):
    """The call's teacher (Eq. 7-9) and its soft or unscented targets (Eq. 10-11) by hand."""
    call_classes = np.flatnonzero(onehot[weights > 0].any(axis=0))
    Z, Y = normalize(X), onehot[:, call_classes]
    precision = 0.1 * np.eye(Z.shape[1]) + (Z * weights[:, None]).T @ Z
    precision += 1e-5 * np.trace(precision) / Z.shape[1] * np.eye(Z.shape[1])
    coef = np.linalg.solve(precision, (Z * weights[:, None]).T @ Y)
    S = est.kappa * Z @ (coef / np.linalg.norm(coef, axis=0)) / est.temperature
    local = softmax(S, axis=1)
    if est.unscented:
        mean = np.average(S, axis=0, weights=weights)
        spread = est.unscented_alpha * np.sqrt(np.average((S - mean) ** 2, axis=0, weights=weights))
        local = 0.6 * local + 0.2 * softmax(S + spread, axis=1) + 0.2 * softmax(S - spread, axis=1)
        local /= local.sum(axis=1, keepdims=True)
    targets = np.zeros_like(onehot)
    targets[:, call_classes] = local
    return targets


@pytest.mark.parametrize("name", VARIANT_NAMES)
@pytest.mark.parametrize("n_components", [1, 8])
def test_any_split_gives_the_closed_form(name, n_components):
    X, y = _stream()
    rng = np.random.default_rng(7)
    for n_calls in (1, 2, 5, 17):
        calls = _random_splits(len(y), rng, n_calls)
        est = make_variant(name, n_components=n_components, random_state=0)
        for rows in calls:
            est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
        expected = _closed_form(est, X, y, calls)
        for got, want in zip(est._snapshot.weights(), expected):
            assert _relative(got, want) < 1e-9


@pytest.mark.parametrize("solver", ["auto", "cholesky", "woodbury"])
def test_incremental_onehot_equals_joint_ridge(solver):
    X, y = _stream(1)
    rng = np.random.default_rng(3)
    est = ACILClassifier(solver=solver)
    for rows in _random_splits(len(y), rng, 9):
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    ridge = Ridge(alpha=0.1, fit_intercept=False).fit(normalize(X), np.eye(N_CLASSES)[y])
    assert _relative(est._snapshot.weights()[0], ridge.coef_.T) < 1e-9


def test_class_incremental_tasks_equal_joint_ridge():
    X, y = _stream(2)
    est = ACILClassifier()
    for task in range(4):
        rows = y // 3 == task
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    joint = ACILClassifier().fit(X, y)
    assert np.allclose(est.decision_function(X), joint.decision_function(X), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", VARIANT_NAMES)
@pytest.mark.filterwarnings("ignore:The first call has 1 distinct row")
def test_solvers_agree_on_the_estimator(name):
    X, y = _stream(3)
    weights = {}
    for solver in ("auto", "cholesky", "woodbury"):
        est = make_variant(name, solver=solver, random_state=0)
        for rows in np.array_split(np.arange(len(y)), [1, 2, 50, 200]):
            est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
        weights[solver] = est._snapshot.weights()
    for solver in ("auto", "woodbury"):
        for got, want in zip(weights[solver], weights["cholesky"]):
            assert _relative(got, want) < 1e-9


@pytest.mark.parametrize("name", ["vanilla", "uacil", "hacil", "u+h"])
def test_growing_label_set_equals_declared_label_set(name):
    X, y = _stream(4)
    labels = np.array([f"place-{c:02d}" for c in y])
    order = [[7, 9], [1, 3], [11], [0, 2, 4, 5, 6, 8, 10]]
    grown = make_variant(name)
    declared = make_variant(name)
    for task in order:
        rows = np.isin(y, task)
        grown.partial_fit(X[rows], labels[rows])
        declared.partial_fit(X[rows], labels[rows], classes=np.unique(labels))
    assert np.array_equal(grown.classes_, declared.classes_)
    assert list(grown.classes_) == sorted(grown.classes_)
    assert np.allclose(grown.decision_function(X), declared.decision_function(X), rtol=1e-9, atol=1e-12)


def test_labels_arriving_out_of_order_give_one_fit():
    X, y = _stream(5)
    est = ACILClassifier()
    for task in ([10, 11], [0], [5, 6, 7], [1, 2, 3, 4, 8, 9]):
        rows = np.isin(y, task)
        est.partial_fit(X[rows], y[rows])
    joint = ACILClassifier().fit(X, y)
    assert np.array_equal(est.classes_, joint.classes_)
    assert np.allclose(est.decision_function(X), joint.decision_function(X), rtol=1e-9, atol=1e-12)


def test_unlearned_classes_are_never_predicted():
    X, y = _stream(6)
    est = SLAMClassifier(random_state=0)
    rows = y < 4
    est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    assert set(np.unique(est.predict(X))) <= set(range(4))
    proba = est.predict_proba(X)
    assert not proba[:, 4:].any()
    assert np.allclose(proba.sum(axis=1), 1.0)
    assert not est.decision_function(X)[:, 4:].any()
    assert np.array_equal(est.learned_mask_, np.arange(N_CLASSES) < 4)


def test_eta_scales_the_gram_term_only():
    X, y = _stream(7)
    est = AnalyticClassifier(hinf_gamma=5.0, solver="cholesky").fit(X, y)
    Z = normalize(X)
    state = est._snapshot.components[0]
    assert np.allclose(state.precision, 0.1 * np.eye(10) + 0.96 * Z.T @ Z, rtol=1e-12)
    assert np.allclose(state.cross, Z.T @ np.eye(N_CLASSES)[y], rtol=1e-12)


def test_gmm_scaling_counts_known_classes_after_the_call():
    X, y = _stream(8)
    est = AnalyticClassifier(gmm_scaling=True, solver="cholesky")
    rows = y < 3
    est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    Z = normalize(X[rows])
    expected = 0.1 * np.eye(10) + eta_gmm(3, N_CLASSES) * Z.T @ Z
    assert np.allclose(est._snapshot.components[0].precision, expected, rtol=1e-12)


def test_projection_feeds_the_student_and_not_the_teacher():
    X, y = _stream(9, n_features=30)
    est = make_variant("vanilla", projection=GaussianRandomProjection(8, random_state=0))
    est.fit(X, y)
    assert est._snapshot.components[0].n_features == 8
    assert est.n_features_in_ == 30
    expected = _closed_form(est, X, y, [np.arange(len(y))])
    assert _relative(est._snapshot.weights()[0], expected[0]) < 1e-9


def test_sample_weight_equals_repeated_rows():
    X, y = _stream(10)
    weights = np.random.default_rng(0).integers(0, 3, size=len(y))
    for name in ("vanilla", "uacil", "hacil"):
        weighted = make_variant(name).fit(X, y, sample_weight=weights)
        repeated = make_variant(name).fit(np.repeat(X, weights, axis=0), np.repeat(y, weights))
        assert np.allclose(weighted.decision_function(X), repeated.decision_function(X), rtol=1e-9, atol=1e-12)


def test_single_rows_stream_like_one_batch():
    X, y = _stream(11, n_rows=60)
    est = ACILClassifier()
    for i in range(len(y)):
        est.partial_fit(X[i : i + 1], y[i : i + 1], classes=np.arange(N_CLASSES))
    joint = ACILClassifier().fit(X, y)
    assert est.n_calls_ == 60
    assert np.allclose(est.decision_function(X), joint.decision_function(X), rtol=1e-9, atol=1e-12)


def test_float32_input_is_accumulated_in_float64():
    X, y = _stream(12)
    est32 = SLAMClassifier(random_state=0).fit(X.astype(np.float32), y)
    est64 = SLAMClassifier(random_state=0).fit(X.astype(np.float32).astype(np.float64), y)
    assert est32._snapshot.components[0].precision.dtype == np.float64
    assert np.array_equal(est32.decision_function(X), est64.decision_function(X))


def test_fit_drops_previous_state():
    X, y = _stream(13)
    est = ACILClassifier().partial_fit(X[y < 6], y[y < 6])
    est.fit(X[y >= 6], y[y >= 6])
    assert np.array_equal(est.classes_, np.arange(6, 12))
    assert est.n_calls_ == 1


@pytest.mark.parametrize("dump", ["pickle", "joblib"])
def test_persistence_mid_stream_continues_identically(dump, tmp_path):
    X, y = _stream(14)
    tasks = [y // 4 == t for t in range(3)]
    est = SLAMClassifier(random_state=0).partial_fit(X[tasks[0]], y[tasks[0]], classes=np.arange(N_CLASSES))
    est.predict(X)  # fills the lazy W cache, which must survive the round trip too
    if dump == "pickle":
        copy = pickle.loads(pickle.dumps(est))
    else:
        joblib.dump(est, tmp_path / "est.joblib")
        copy = joblib.load(tmp_path / "est.joblib")
    for rows in tasks[1:]:
        est.partial_fit(X[rows], y[rows])
        copy.partial_fit(X[rows], y[rows])
    assert np.array_equal(est.decision_function(X), copy.decision_function(X))


def _check_long_stream_stays_on_the_closed_form(solver, seed, n_rows, n_calls):
    """``n_calls`` equal calls of 8-d rows: the weights are the joint ridge's, no drift."""
    rng = np.random.default_rng(seed)
    d = 8
    X = rng.normal(size=(n_rows, d))
    y = rng.integers(0, 4, size=n_rows)
    est = ACILClassifier(solver=solver)
    for rows in np.array_split(np.arange(n_rows), n_calls):
        est.partial_fit(X[rows], y[rows], classes=np.arange(4))
    Z = normalize(X)
    expected = np.linalg.solve(0.1 * np.eye(d) + Z.T @ Z, Z.T @ np.eye(4)[y])
    assert _relative(est._snapshot.weights()[0], expected) < 1e-8


def test_long_stream_stays_on_the_closed_form():
    _check_long_stream_stays_on_the_closed_form("cholesky", seed=15, n_rows=1_000_000, n_calls=100)


def test_long_woodbury_stream_stays_on_the_closed_form():
    _check_long_stream_stays_on_the_closed_form("woodbury", seed=16, n_rows=200_000, n_calls=1000)


# --- bad input: the right error, and nothing changed -----------------------------

def _fitted():
    X, y = _stream(17)
    return SLAMClassifier(random_state=0).partial_fit(X[y < 6], y[y < 6], classes=np.arange(10)), X, y


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda est, X, y: est.partial_fit(np.where(X == X[0, 0], np.nan, X)[:20], y[:20]), ValueError, "NaN"),
        (lambda est, X, y: est.partial_fit(np.full_like(X[:20], np.inf), y[:20]), ValueError, "infinity"),
        (lambda est, X, y: est.partial_fit(X[:20, :5], y[:20]), ValueError, "features"),
        (lambda est, X, y: est.partial_fit(X[:0], y[:0]), ValueError, "0 sample"),
        (lambda est, X, y: est.partial_fit(X[:20], y[:20] + 0.5), ValueError, "Unknown label type"),
        (lambda est, X, y: est.partial_fit(X[:20], y[:20].astype(str)), ValueError, "Mix of label input types"),
        (lambda est, X, y: est.partial_fit(X[:20], y[:20], classes=np.arange(3)), ValueError, "leaves out"),
        (lambda est, X, y: est.partial_fit(X[:20], y[:20], sample_weight=-np.ones(20)), ValueError, "Negative values"),
        (lambda est, X, y: est.fit(X[:20], y[:20] + 0.5), ValueError, "Unknown label type"),
        (lambda est, X, y: est.merge(ACILClassifier().fit(X, y)), ValueError, "Cannot merge"),
        (lambda est, X, y: est.merge(SLAMClassifier(random_state=0).fit(X[y >= 3], y[y >= 3])), ValueError, "partitions"),
    ],
)
def test_failed_call_changes_nothing(call, error, match):
    est, X, y = _fitted()
    decision = est.decision_function(X)
    before = joblib.hash(est.__dict__)
    with pytest.raises(error, match=match):
        call(est, X, y)
    assert joblib.hash(est.__dict__) == before
    assert np.array_equal(est.decision_function(X), decision)


def test_predict_before_fit_raises_not_fitted():
    X, _ = _stream(18)
    with pytest.raises(NotFittedError):
        ACILClassifier().predict(X)


def test_make_variant_table():
    expected = {
        "vanilla": (False, 1, False, None),
        "uacil": (True, 1, False, None),
        "gmm-acil": (False, 8, True, None),
        "hacil": (False, 1, False, 5.0),
        "u+g": (True, 8, True, None),
        "g+h": (False, 8, True, 5.0),
        "u+h": (True, 1, False, 5.0),
        "slam": (True, 8, True, 5.0),
    }
    assert tuple(expected) == VARIANT_NAMES
    for name, (unscented, k, scaling, gamma) in expected.items():
        est = make_variant(name)
        assert est.targets == "teacher"
        assert (est.unscented, est.n_components, est.gmm_scaling, est.hinf_gamma) == (unscented, k, scaling, gamma)
    assert make_variant("slam", reg=1.0).reg == 1.0
    with pytest.raises(ValueError, match="Unknown variant"):
        make_variant("nope")


def test_presets_only_change_defaults():
    slam = SLAMClassifier()
    assert slam.get_params() == make_variant("slam").get_params()
    assert SLAMClassifier(n_components=2).n_components == 2
    assert ACILClassifier().get_params() == AnalyticClassifier().get_params()


# --- merge --------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["vanilla", "hacil", "uacil"])
@pytest.mark.parametrize("n_parts", [2, 5])
def test_merge_of_disjoint_parts_equals_one_stream(name, n_parts):
    X, y = _stream(19)
    calls = [y % 5 == t for t in range(5)]
    whole = make_variant(name)
    for rows in calls:
        whole.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    estimators = []
    for tasks in np.array_split(np.arange(5), n_parts):
        est = make_variant(name)
        for t in tasks:
            est.partial_fit(X[calls[t]], y[calls[t]], classes=np.arange(N_CLASSES))
        estimators.append(est)
    merged = estimators[0]
    for other in estimators[1:]:
        merged.merge(other)
    assert merged.n_calls_ == 5
    for got, want in zip(merged._snapshot.weights(), whole._snapshot.weights()):
        assert _relative(got, want) < 1e-9


def test_merge_unites_label_sets():
    X, y = _stream(20)
    left = ACILClassifier().fit(X[y < 5], y[y < 5])
    right = ACILClassifier(solver="woodbury").fit(X[y >= 5], y[y >= 5])
    with pytest.raises(ValueError, match="parameters differ"):
        left.merge(right)
    right = ACILClassifier().fit(X[y >= 5], y[y >= 5])
    left.merge(right)
    joint = ACILClassifier().fit(X, y)
    assert np.array_equal(left.classes_, joint.classes_)
    assert np.allclose(left.decision_function(X), joint.decision_function(X), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", ["vanilla", "slam"])
@pytest.mark.parametrize("scale", [1e200, 1e-200])
def test_row_scale_does_not_change_learning_or_predictions(name, scale):
    X, y = _stream(21)
    est = make_variant(name, random_state=0).fit(X, y)
    scaled = make_variant(name, random_state=0).fit(X * scale, y)
    assert np.array_equal(est.predict(X * scale), est.predict(X))
    assert np.array_equal(scaled.predict(X * scale), est.predict(X))
    assert np.allclose(scaled.decision_function(X * scale), est.decision_function(X), rtol=1e-9, atol=1e-9)


# --- predict while learning --------------------------------------------------------

def _growing_calls(n_calls=20, per_call=2, n_features=16, seed=22):
    """``n_calls`` calls, each bringing ``per_call`` new classes (never declared)."""
    n_classes = n_calls * per_call
    X, y = blobs(
        n_classes=n_classes, n_per_class=15, n_features=n_features, scale=1.0, noise=0.4, seed=seed
    )
    calls = [(X[y // per_call == t], y[y // per_call == t]) for t in range(n_calls)]
    return calls, X[::3]


def _matching_state(outputs, got):
    """Index of the state whose output equals ``got`` exactly, or None."""
    for index, want in enumerate(outputs):
        if want.shape == got.shape and np.array_equal(want, got):
            return index
    return None


@pytest.mark.parametrize("name", ["vanilla", "slam"])
def test_concurrent_predict_sees_the_state_before_or_after_a_call(name):
    import sys
    import threading

    calls, probe = _growing_calls()
    methods = ("predict", "decision_function")
    reference = make_variant(name, random_state=0)
    expected = {method: [] for method in methods}
    for X_call, y_call in calls:
        reference.partial_fit(X_call, y_call)
        for method in methods:
            expected[method].append(getattr(reference, method)(probe))

    est = make_variant(name, random_state=0).partial_fit(*calls[0])
    done = threading.Event()
    errors, seen = [], {method: [] for method in methods}

    def learn():
        try:
            for X_call, y_call in calls[1:]:
                est.partial_fit(X_call, y_call)
        except Exception as error:  # reported below, with the readers' errors
            errors.append(error)
        finally:
            done.set()

    def read(method):
        try:
            while not done.is_set():
                seen[method].append(getattr(est, method)(probe))
        except Exception as error:
            errors.append(error)

    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # interleave the threads finely
    try:
        threads = [threading.Thread(target=read, args=(m,)) for m in methods]
        threads.append(threading.Thread(target=learn))
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(switch)

    assert errors == []
    for method in methods:
        states = [_matching_state(expected[method], got) for got in seen[method]]
        assert None not in states
        # Each reader saw the calls in order: never an older state after a newer one.
        assert states == sorted(states)
    # The readers did run during the stream, not only before or after it.
    assert len(set(_matching_state(expected["predict"], got) for got in seen["predict"])) > 2


# --- the mixture's logits, its partition ---------------------------------------------

def _hand_logits(est, X, y):
    """``kappa sum_k gamma_k z . W_k[:, c] / n_c``, ``n_c = sum_k pi_kc ||W_k[:, c]||``."""
    student = normalize(X if est.projection_ is None else est.projection_.transform(X))
    temperature = partition_temperature(est.T_base, est.delta, len(est.partition_centers_))
    gamma = responsibilities(student, est.partition_centers_, temperature)
    weights = _closed_form(est, X, y, [np.arange(len(y))])
    onehot = np.eye(len(est.classes_))[np.searchsorted(est.classes_, y)]
    mass = gamma.T @ onehot  # mass[k, c]: sum of gamma_k over the rows of class c
    share = mass / mass.sum(axis=0)
    norms = sum(share[k] * np.linalg.norm(weights[k], axis=0) for k in range(len(weights)))
    return est.kappa * sum(gamma[:, k : k + 1] * (student @ (w / norms)) for k, w in enumerate(weights))


@pytest.mark.parametrize("name, n_components", [("vanilla", 1), ("uacil", 1), ("gmm-acil", 8), ("slam", 3)])
def test_logits_share_one_norm_per_class_weighted_by_mass(name, n_components):
    X, y = _stream(23)
    est = make_variant(name, n_components=n_components, T_base=0.05, random_state=0).fit(X, y)
    assert np.allclose(est.decision_function(X), _hand_logits(est, X, y), rtol=1e-9, atol=1e-9)


def test_single_component_logits_are_equation_17():
    X, y = _stream(24)
    est = make_variant("u+h").fit(X, y)
    (weights,) = _closed_form(est, X, y, [np.arange(len(y))])
    expected = 16.0 * normalize(X) @ normalize(weights, axis=0)
    assert np.allclose(est.decision_function(X), expected, rtol=1e-9, atol=1e-12)


def _two_regions(seed=25, n_per_class=30):
    """Classes 0-2 around one direction, 3-5 around the opposite one."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=12)
    centers = np.concatenate([axis + 0.5 * rng.normal(size=(3, 12)), -axis + 0.5 * rng.normal(size=(3, 12))])
    y = np.repeat(np.arange(6), n_per_class)
    return centers[y] + 0.2 * rng.normal(size=(len(y), 12)), y


@pytest.mark.parametrize("targets", ["onehot", "teacher"])
def test_sharp_mixture_scores_a_row_by_its_own_expert(targets):
    X, y = _two_regions()
    # One center per region (the first task alone covers only one region).
    centers = np.stack([normalize(X)[y < 3].mean(axis=0), normalize(X)[y >= 3].mean(axis=0)])
    est = AnalyticClassifier(targets=targets, n_components=2, T_base=1e-6, partition=centers)
    for task in (y < 3, y >= 3):  # one region per task, so each call's teacher is local
        est.partial_fit(X[task], y[task], classes=np.arange(6))
    student = normalize(X)
    gamma = responsibilities(student, est.partition_centers_, partition_temperature(1e-6, 1.0, 2))
    assert set(np.unique(gamma)) == {0.0, 1.0}  # one-hot: the sharp limit itself
    own = gamma.argmax(axis=1)
    region = (y >= 3).astype(int)
    assert len(set(zip(own, region))) == 2  # each region is one component
    weights = est._snapshot.weights()
    logits = est.decision_function(X)
    for k in range(2):
        rows, classes = own == k, np.unique(y[own == k])
        others = np.setdiff1d(np.arange(6), classes)
        # Its own expert's cosine logits (Eq. 17) for the classes it learned ...
        expected = 16.0 * student[rows] @ normalize(weights[k][:, classes], axis=0)
        assert np.allclose(logits[np.ix_(rows, classes)], expected, rtol=1e-9, atol=1e-12)
        # ... and nothing for the classes only the other expert saw.
        assert not logits[np.ix_(rows, others)].any()
        assert np.isin(est.predict(X[rows]), classes).all()


def test_small_first_call_warns_once_naming_the_components():
    X, y = _stream(26)
    est = make_variant("gmm-acil", random_state=0)
    with pytest.warns(UserWarning, match="3 distinct row.*has 3 component"):
        est.partial_fit(X[:3], y[:3], classes=np.arange(N_CLASSES))
    assert est.partition_centers_.shape == (3, 10)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        est.partial_fit(X[3:], y[3:])


@pytest.mark.parametrize("given", ["centers", "kmeans"])
def test_given_partition_lets_a_stream_start_with_one_row(given):
    X, y = _stream(27)
    kmeans = KMeans(8, n_init="auto", random_state=0).fit(normalize(X[:100]))
    partition = kmeans.cluster_centers_ if given == "centers" else FrozenEstimator(kmeans)
    est = make_variant("slam", partition=partition)
    calls = np.array_split(np.arange(len(y)), [1, 2, 40])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for rows in calls:
            est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    assert np.array_equal(est.partition_centers_, kmeans.cluster_centers_)
    for got, want in zip(est._snapshot.weights(), _closed_form(est, X, y, calls)):
        assert _relative(got, want) < 1e-9
    # clone keeps the frozen partition, so a clone learns the same model.
    clone_ = clone(est).fit(X, y)
    assert np.array_equal(clone_.partition_centers_, kmeans.cluster_centers_)


@pytest.mark.parametrize(
    "partition, match",
    [
        (np.zeros((3, 10)), "shape"),
        (np.zeros((8, 4)), "shape"),
        (np.full((8, 10), np.nan), "NaN"),
        (KMeans(8), "unfitted KMeans"),
    ],
)
def test_bad_partition_is_rejected_and_leaves_the_estimator_unfitted(partition, match):
    X, y = _stream(28)
    est = make_variant("gmm-acil", partition=partition)
    with pytest.raises(ValueError, match=match):
        est.fit(X, y)
    assert not hasattr(est, "classes_")
    assert "n_features_in_" not in vars(est)


def test_merge_of_mixtures_with_one_given_partition_equals_one_stream():
    X, y = _stream(29)
    centers = KMeans(4, n_init="auto", random_state=0).fit(normalize(X)).cluster_centers_
    calls = [y % 3 == t for t in range(3)]
    # eta_gmm counts the classes each estimator knows, so it is off for an exact merge.
    params = dict(n_components=4, partition=centers, gmm_scaling=False)
    whole = make_variant("g+h", **params)
    parts = [make_variant("g+h", **params) for _ in range(2)]
    for t, rows in enumerate(calls):
        whole.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
        parts[min(t, 1)].partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    merged = parts[0].merge(parts[1])
    for got, want in zip(merged._snapshot.weights(), whole._snapshot.weights()):
        assert _relative(got, want) < 1e-9
    assert np.allclose(merged.decision_function(X), whole.decision_function(X), rtol=1e-9, atol=1e-9)

# --- predict-ready streams: W kept up to date by each call ------------------------

@pytest.mark.parametrize("name", ["vanilla", "hacil", "g+h"])
@pytest.mark.parametrize("solver", ["auto", "cholesky", "woodbury"])
def test_predict_ready_stream_equals_closed_form(name, solver):
    X, y = _stream(30)
    est = make_variant(name, solver=solver, random_state=0)
    calls = np.array_split(np.arange(len(y)), [1, 3, 8, 40, 41, 200])
    for i, rows in enumerate(calls):
        # Labels grow from call to call (a carried W is re-indexed with Q), except
        # with eta_gmm, whose C is the declared label set.
        grow = i < 3 and not est.gmm_scaling
        est.partial_fit(X[rows], y[rows], classes=None if grow else np.arange(N_CLASSES))
        est.decision_function(X[:1])
        if i > 0:
            # The call kept the W the previous prediction solved up to date, and
            # the prediction used it as it is.
            assert all(c.weights is not None for c in est._snapshot.components)
            assert all(w is c.weights for w, c in zip(est._snapshot.weights(), est._snapshot.components))
    expected = _closed_form(est, X, y, calls)
    for got, want in zip(est._snapshot.weights(), expected):
        assert _relative(got, want) < 1e-9


def test_training_only_stream_leaves_weights_to_the_first_prediction():
    X, y = _stream(31)
    est = ACILClassifier()
    for rows in np.array_split(np.arange(len(y)), 4):
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
    assert all(c.weights is None for c in est._snapshot.components)


def test_auto_moves_a_small_batch_predicting_stream_to_the_woodbury_form():
    rng = np.random.default_rng(32)
    d, n_classes = 64, 3
    X, y = rng.normal(size=(40, d)), rng.integers(0, n_classes, size=40)
    predicting, training = ACILClassifier(), ACILClassifier()
    for rows in np.array_split(np.arange(40), 20):
        predicting.partial_fit(X[rows], y[rows], classes=np.arange(n_classes))
        predicting.predict(X[:1])
        training.partial_fit(X[rows], y[rows], classes=np.arange(n_classes))
    # Rows of 2: per call, the Woodbury step with W carried (O(B d^2)) beats
    # factoring R for W (d^3 / 3) once the stream has run a few calls.
    (state,) = predicting._snapshot.components
    assert state.inverse is not None and state.precision is None
    # Without predictions the Gram product alone is cheapest.
    (state,) = training._snapshot.components
    assert state.precision is not None and state.inverse is None
    assert _relative(predicting._snapshot.weights()[0], training._snapshot.weights()[0]) < 1e-9


def test_predict_ready_stream_then_another_reg_solves_at_that_reg():
    X, y = _stream(33)
    est = ACILClassifier(solver="woodbury")
    for rows in np.array_split(np.arange(len(y)), 6):
        est.partial_fit(X[rows], y[rows], classes=np.arange(N_CLASSES))
        est.predict(X[:1])
    est.set_params(reg=0.5)
    Z = normalize(X)
    expected = np.linalg.solve(0.5 * np.eye(Z.shape[1]) + Z.T @ Z, Z.T @ np.eye(N_CLASSES)[y])
    reference = ACILClassifier(reg=0.5, solver="cholesky").fit(X, y)
    assert np.allclose(est.decision_function(X), reference.decision_function(X), rtol=1e-9, atol=1e-12)
    assert _relative(est._snapshot.weights(0.5)[0], expected) < 1e-9
