"""Properties of the analytic classifier that hold for every row, parameter and stream.

Each test here fails on a plausible one-line bug that the rest of the suite let
through (issue 16): a hard-coded ``kappa``; an unlearned class predicted for rows far
from every learned class; a class learned from rows of zero weight; the projection
refitted on every call; the Woodbury state drifting off exact symmetry.
"""

import numpy as np
import pytest
from _oracle import Params, component_statistics, l2_columns, l2_rows, single_component_logits
from _streams import blobs
from sklearn.decomposition import PCA
from sklearn.random_projection import GaussianRandomProjection

from sklearn_acil import (
    VARIANT_NAMES,
    ACILClassifier,
    TaskSpecialistTeacher,
    make_variant,
)


def _blobs(seed, n_classes, n_rows=200, n_features=6, spread=0.5):
    return blobs(
        n_classes=n_classes, n_rows=n_rows, n_features=n_features, scale=1.0, noise=spread, seed=seed
    )


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


# --- kappa ------------------------------------------------------------------------------


@pytest.mark.parametrize("kappa", [0.5, 3.0, 40.0])
def test_student_logits_are_kappa_times_cosines(kappa):
    X, y = _blobs(0, n_classes=4)
    est = ACILClassifier(kappa=kappa).fit(X, y)
    Z = l2_rows(X)
    W = np.linalg.solve(0.1 * np.eye(6) + Z.T @ Z, Z.T @ np.eye(4)[y])
    assert _relative(est.decision_function(X), kappa * Z @ l2_columns(W)) < 1e-9


@pytest.mark.parametrize("kappa", [0.5, 3.0])
def test_teacher_logits_are_kappa_times_cosines(kappa):
    X, y = _blobs(1, n_classes=3)
    teacher = TaskSpecialistTeacher(kappa=kappa).fit(X, y)
    Z = l2_rows(X)
    precision = 0.1 * np.eye(6) + Z.T @ Z
    precision += 1e-5 * np.trace(precision) / 6 * np.eye(6)
    W = np.linalg.solve(precision, Z.T @ np.eye(3)[y])
    assert _relative(teacher.decision_function(X), kappa * Z @ l2_columns(W)) < 1e-9


def test_kappa_reaches_the_teacher_inside_the_classifier():
    # With teacher targets kappa also sharpens the targets, so W itself changes: the
    # logits at kappa 4 are not those at kappa 16 rescaled.
    X, y = _blobs(2, n_classes=4)
    low = make_variant("vanilla", kappa=4.0).fit(X, y)
    high = make_variant("vanilla", kappa=16.0).fit(X, y)
    rescaled = high.decision_function(X) * 4.0 / 16.0
    assert _relative(low.decision_function(X), rescaled) > 1e-3


# --- declared classes that are not learned ----------------------------------------------


def _far_rows(seed, n_features):
    """Rows in every direction, including opposite to the learned classes."""
    return np.random.default_rng(seed).normal(size=(400, n_features))


@pytest.mark.parametrize("name", ["acil", *VARIANT_NAMES])
def test_declared_unlearned_class_is_never_predicted_for_any_row(name):
    X, y = _blobs(3, n_classes=2)
    y = np.array([1, 3])[y]  # learned 1 and 3; declared 0 and 2 sort before each
    est = ACILClassifier() if name == "acil" else make_variant(name, random_state=0)
    est.partial_fit(X, y, classes=[0, 1, 2, 3])
    probe = np.vstack([_far_rows(4, X.shape[1]), -X])
    logits = est.decision_function(probe)
    # The test has teeth only if there are rows where an unlearned logit (0) would win.
    assert np.sum(logits[:, [1, 3]].max(axis=1) < 0) > 50
    predicted = est.predict(probe)
    assert set(np.unique(predicted)) <= {1, 3}
    assert np.array_equal(predicted, np.array([1, 3])[logits[:, [1, 3]].argmax(axis=1)])
    proba = est.predict_proba(probe)
    assert not proba[:, [0, 2]].any()
    assert np.allclose(proba.sum(axis=1), 1.0)
    assert np.all(np.isneginf(est.predict_log_proba(probe)[:, [0, 2]]))


@pytest.mark.parametrize("unlearned", [0, 1])
def test_two_declared_classes_with_one_learned_always_predict_it(unlearned):
    X, _ = _blobs(5, n_classes=1)
    learned = 1 - unlearned
    est = ACILClassifier().partial_fit(X, np.full(len(X), learned), classes=[0, 1])
    probe = np.vstack([_far_rows(6, X.shape[1]), -X])
    assert np.all(est.predict(probe) == learned)
    assert np.all(est.predict_proba(probe)[:, learned] == 1.0)
    toward_class_1 = np.inf if learned == 1 else -np.inf
    assert np.all(est.decision_function(probe) == toward_class_1)


# --- zero sample weight -----------------------------------------------------------------


@pytest.mark.parametrize("name", ["acil", "vanilla", "uacil", "hacil", "slam"])
def test_class_with_only_zero_weight_rows_is_not_learned(name):
    X, y = _blobs(7, n_classes=4)
    # Class 2 sorts between learned classes, class 3 after all of them.
    weights = np.where(y >= 2, 0.0, 1.0)

    def new():
        return ACILClassifier() if name == "acil" else make_variant(name, random_state=0)

    est = new().partial_fit(X, y, classes=[0, 1, 2, 3, 4], sample_weight=weights)
    assert np.array_equal(est.learned_mask_, [True, True, False, False, False])
    probe = np.vstack([X, _far_rows(8, X.shape[1])])
    assert set(np.unique(est.predict(probe))) <= {0, 1}
    assert not est.predict_proba(probe)[:, 2:].any()
    assert not est.decision_function(probe)[:, 2:].any()
    # Zero weight is absence: the estimator equals one that never saw those rows.
    absent = new().partial_fit(X[y < 2], y[y < 2], classes=[0, 1, 2, 3, 4])
    assert np.allclose(est.decision_function(probe), absent.decision_function(probe), rtol=1e-9, atol=1e-12)
    # A later call with positive weight learns it.
    est.partial_fit(X[y == 2], y[y == 2])
    assert np.array_equal(est.learned_mask_, [True, True, True, False, False])


def test_new_label_with_zero_weight_extends_the_label_set_but_is_not_learned():
    X, y = _blobs(9, n_classes=3)
    est = ACILClassifier().partial_fit(X[y < 2], y[y < 2])
    rows = np.flatnonzero(y == 2)
    labels = np.full(len(rows), 7)
    labels[0] = 0  # one row of a learned class, so that the call's weights are not all zero
    weights = np.where(labels == 7, 0.0, 1.0)
    est.partial_fit(X[rows], labels, sample_weight=weights)
    assert np.array_equal(est.classes_, [0, 1, 7])
    assert np.array_equal(est.learned_mask_, [True, True, False])
    assert 7 not in est.predict(_far_rows(10, X.shape[1]))


# --- the projection is fitted on the first call only ------------------------------------


def _shifting_tasks(seed, n_features=12):
    """Three tasks whose rows span different subspaces, so that a refitted PCA moves."""
    rng = np.random.default_rng(seed)
    X, y = [], []
    for task in range(3):
        basis = rng.normal(size=(3, n_features))
        centers = rng.normal(size=(3, 3)) * 3.0
        labels = np.repeat(np.arange(3 * task, 3 * task + 3), 30)
        X.append((centers[labels - 3 * task] + rng.normal(size=(90, 3))) @ basis)
        y.append(labels)
    return X, y


@pytest.mark.parametrize(
    "projection",
    [PCA(n_components=4), GaussianRandomProjection(n_components=4)],
    ids=["pca", "unseeded-random-projection"],
)
@pytest.mark.parametrize("name", ["acil", "vanilla"])
def test_data_dependent_projection_is_fitted_on_the_first_call_only(projection, name):
    tasks, labels = _shifting_tasks(11)
    est = ACILClassifier(projection=projection) if name == "acil" else make_variant(name, projection=projection)
    for X, y in zip(tasks, labels):
        est.partial_fit(X, y, classes=np.arange(9))
    if isinstance(projection, PCA):
        first = PCA(n_components=4).fit(tasks[0])
        assert np.allclose(est.projection_.components_, first.components_, rtol=1e-9, atol=1e-12)
    X_all, y_all = np.vstack(tasks), np.concatenate(labels)
    offsets = np.cumsum([0] + [len(y) for y in labels])
    calls = [np.arange(a, b) for a, b in zip(offsets[:-1], offsets[1:])]
    # Every call's rows through the one projection the estimator holds at the end.
    Z = est.projection_.transform(X_all)
    precision, cross, learned = component_statistics(
        X_all, Z, y_all, calls, Params.of(est), np.arange(9), est.partition_centers_
    )
    expected = single_component_logits(Z, precision[0], cross[0], learned, est.kappa)
    assert _relative(est.decision_function(X_all), expected) < 1e-9
    assert est.projection is projection and not hasattr(projection, "components_")


# --- exact symmetry of the Woodbury state ------------------------------------------------


def _kept_matrices(est):
    """The d x d matrices (R or K = R^-1) the estimator keeps, one or two per component."""
    return [m for s in est._snapshot.components for m in (s.precision, s.inverse) if m is not None]


@pytest.mark.parametrize("name", ["acil", "slam"])
def test_woodbury_state_is_exactly_symmetric_after_many_updates(name):
    rng = np.random.default_rng(12)
    d, n_classes = 16, 5
    centers = rng.normal(size=(n_classes, d))
    solver = "woodbury"
    est = ACILClassifier(solver=solver) if name == "acil" else make_variant(name, solver=solver, random_state=0)
    for call in range(120):
        n_rows = 1 + call % 4
        y = rng.integers(0, n_classes, size=n_rows)
        if call == 0:
            y = np.arange(n_classes)  # a first call wide enough for the partition
        X = centers[y] + rng.normal(size=(len(y), d))
        est.partial_fit(X, y, classes=np.arange(n_classes))
    kept = _kept_matrices(est)
    assert kept and all(m.shape == (d, d) for m in kept)
    for matrix in kept:
        assert np.array_equal(matrix, matrix.T)


# --- the frozen partition ignores rows of zero weight --------------------------------------


def test_zero_weight_rows_never_attract_a_partition_center():
    from sklearn_acil._mixture import fit_partition

    rng = np.random.default_rng(13)
    tight = np.vstack([np.eye(4)[0] + 0.01 * rng.normal(size=(20, 4)), np.eye(4)[1] + 0.01 * rng.normal(size=(20, 4))])
    outliers = np.eye(4)[2] + 0.01 * rng.normal(size=(20, 4))
    X = l2_rows(np.vstack([tight, outliers]))
    weights = np.r_[np.ones(40), np.zeros(20)]
    centers = fit_partition(X, 2, weights, random_state=0)
    means = np.array([X[:20].mean(axis=0), X[20:40].mean(axis=0)])
    order = np.argsort(centers[:, 0])[::-1]
    assert np.allclose(centers[order], means, atol=1e-9)
    # Asked for more components than positive-weight distinct rows: one per such row.
    two_rows = fit_partition(X[[0, 20, 40, 41]], 8, np.array([1.0, 1.0, 0.0, 0.0]), random_state=0)
    assert two_rows.shape == (2, 4)
    one_row = fit_partition(X[[0, 40, 41]], 8, np.array([2.0, 0.0, 0.0]), random_state=0)
    assert np.array_equal(one_row, X[[0]])


# --- row normalization and the teacher's own validation ---------------------------------------


def test_zero_rows_stay_zero_and_others_get_unit_norm():
    from sklearn_acil._targets import l2_rows as package_l2_rows

    X = np.array([[0.0, 0.0], [3.0, 4.0], [1.0, 0.0]])
    np.testing.assert_array_equal(package_l2_rows(X), [[0.0, 0.0], [0.6, 0.8], [1.0, 0.0]])


def test_teacher_fits_in_float64_and_rejects_bad_weights_and_labels():
    rng = np.random.default_rng(14)
    X, y = rng.normal(size=(30, 4)), rng.integers(0, 3, size=30)
    on32 = TaskSpecialistTeacher().fit(X.astype(np.float32), y)
    on64 = TaskSpecialistTeacher().fit(X.astype(np.float32).astype(np.float64), y)
    assert on32.coef_.dtype == np.float64
    np.testing.assert_array_equal(on32.coef_, on64.coef_)
    with pytest.raises(ValueError, match="Negative values"):
        TaskSpecialistTeacher().fit(X, y, sample_weight=-np.ones(30))
    with pytest.raises(ValueError, match="Unknown label type"):
        TaskSpecialistTeacher().fit(X, y + 0.5)
    weighted = TaskSpecialistTeacher().fit(X, y, sample_weight=np.r_[np.full(15, 2.0), np.ones(15)])
    repeated = TaskSpecialistTeacher().fit(np.vstack([X[:15], X]), np.r_[y[:15], y])
    np.testing.assert_allclose(weighted.coef_, repeated.coef_, rtol=1e-10, atol=1e-13)


def test_responsibilities_of_one_feature_rows():
    from sklearn_acil._mixture import responsibilities

    gamma = responsibilities(np.array([[1.0], [-1.0]]), np.array([[1.0], [-1.0]]), temperature=1.0)
    near, far = 1 / (1 + np.exp(-4.0)), np.exp(-4.0) / (1 + np.exp(-4.0))
    np.testing.assert_allclose(gamma, [[near, far], [far, near]], rtol=1e-12)


def test_auto_chooses_the_form_for_the_call_row_count():
    from sklearn_acil import _rls

    d = 64
    stored_k = _rls.initial_state(d, 2, reg=0.1, form="woodbury")
    rng = np.random.default_rng(15)
    one_row = _rls.update_state(stored_k, rng.normal(size=(1, d)), rng.random(size=(1, 2)), 1.0, "auto")
    assert one_row.inverse is not None and one_row.precision is None
