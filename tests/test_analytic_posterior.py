"""AnalyticClassifier's unlearn, novelty_score, reg at solve time and select_reg.

Each exactness claim is checked on random streams against an estimator that never
saw the rows, or against the closed form assembled from the equations.
"""

import pickle

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.preprocessing import normalize

from sklearn_acil import VARIANT_NAMES, ACILClassifier, AnalyticClassifier, make_variant
from sklearn_acil._mixture import partition_temperature, responsibilities
from sklearn_acil._targets import eta_gmm, eta_hinf
from test_analytic import N_CLASSES, _stream, _teacher_targets

CLASSES = np.arange(N_CLASSES)
SOLVERS = ["auto", "cholesky", "woodbury"]
# Variants whose Gram factor is the same for every call: whole calls unlearn exactly.
CONSTANT_ETA = ["vanilla", "uacil", "hacil", "u+h"]
WITH_ETA_GMM = ["gmm-acil", "u+g", "g+h", "slam"]


def _tasks(y, n_tasks=4):
    """Rows of consecutive class groups: a class-incremental split into calls."""
    return [np.flatnonzero(y // (N_CLASSES // n_tasks) == t) for t in range(n_tasks)]


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _weights(est):
    """The W that predictions use: solved at the estimator's current reg."""
    return est._snapshot.weights(est.reg)


def _assert_same_weights(est, reference, tol=1e-9):
    for got, want in zip(_weights(est), _weights(reference), strict=True):
        assert _relative(got, want) < tol


def _learn(est, X, y, calls, weights=None):
    for rows in calls:
        w = None if weights is None else weights[rows]
        est.partial_fit(X[rows], y[rows], classes=CLASSES, sample_weight=w)
    return est


def _closed_form(est, X, y, calls, etas, reg=None):
    """Per-component W from the equations, each call with the given eta."""
    reg = est.reg if reg is None else reg
    student = normalize(X)
    temperature = partition_temperature(est.T_base, est.delta, len(est.partition_centers_))
    gamma = responsibilities(student, est.partition_centers_, temperature)
    d, n_components = student.shape[1], gamma.shape[1]
    precision = [reg * np.eye(d) for _ in range(n_components)]
    cross = [np.zeros((d, N_CLASSES)) for _ in range(n_components)]
    for rows, eta in zip(calls, etas):
        onehot = np.eye(N_CLASSES)[y[rows]]
        if est.targets == "onehot" and not est.unscented:
            targets = onehot
        else:
            targets = _teacher_targets(est, X[rows], onehot, np.ones(len(rows)))
        for k in range(n_components):
            Z = student[rows] * gamma[rows, k : k + 1]
            precision[k] += eta * Z.T @ student[rows]
            cross[k] += Z.T @ targets
    return [np.linalg.solve(p, q) for p, q in zip(precision, cross)]


def _call_etas(est, y, calls):
    """The eta each call was learned with (Eq. 12-14), C_known counted after the call."""
    learned, etas = set(), []
    for rows in calls:
        learned |= set(np.unique(y[rows]).tolist())
        eta = eta_gmm(len(learned), N_CLASSES) if est.gmm_scaling else 1.0
        etas.append(eta * (1.0 if est.hinf_gamma is None else eta_hinf(est.hinf_gamma)))
    return etas


def _snapshot(est):
    return pickle.dumps(est)


# --- reg at solve time ------------------------------------------------------------


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("name", ["acil", "vanilla", "slam"])
def test_set_reg_after_the_stream_equals_streaming_with_it(solver, name):
    X, y = _stream()
    make = (lambda **p: ACILClassifier(**p)) if name == "acil" else (lambda **p: make_variant(name, **p))
    calls = np.array_split(np.random.default_rng(0).permutation(len(y)), [60, 61, 200])
    est = _learn(make(solver=solver, random_state=0), X, y, calls)
    for reg in (1e-3, 1.0, 30.0):
        reference = _learn(make(solver=solver, random_state=0, reg=reg), X, y, calls)
        _assert_same_weights(est.set_params(reg=reg), reference)
    # ... and the stream goes on as if it had always had the new reg.
    est.set_params(reg=2.0)
    more = _stream(seed=1, n_rows=50)
    est.partial_fit(*more)
    reference = _learn(make(solver=solver, random_state=0, reg=2.0), X, y, calls).partial_fit(*more)
    _assert_same_weights(est, reference)


def test_reg_change_keeps_the_learned_statistics():
    X, y = _stream()
    est = ACILClassifier().fit(X, y)
    before = est.decision_function(X)
    est.set_params(reg=5.0).decision_function(X)
    np.testing.assert_allclose(est.set_params(reg=0.1).decision_function(X), before, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("name", ["acil", "vanilla", "slam"])
def test_select_reg_scores_every_candidate_as_set_params_would(name, solver):
    X, y = _stream()
    X_val, y_val = _stream(seed=3, n_rows=120)
    est = ACILClassifier(solver=solver) if name == "acil" else make_variant(name, solver=solver, random_state=0)
    est = _learn(est, X, y, _tasks(y)[:3])
    regs = np.logspace(-4, 2, 9)
    expected = []
    for reg in regs:
        est.set_params(reg=reg)
        expected.append(est.score(X_val, y_val))
    est.set_params(reg=0.1)
    scores = est.select_reg(X_val, y_val, regs=regs)
    np.testing.assert_allclose(scores, expected, atol=1e-12)
    assert est.reg == regs[int(np.argmax(expected))]


def test_select_reg_breaks_ties_toward_the_first_candidate():
    X, y = _stream()
    est = ACILClassifier().fit(X, y)
    # Rows far from every class boundary: every candidate classifies them all right.
    centers = np.array([X[y == c].mean(axis=0) for c in range(N_CLASSES)])
    scores = est.select_reg(centers, np.arange(N_CLASSES), regs=[0.5, 0.01, 0.1])
    assert np.all(scores == 1.0) and est.reg == 0.5


def test_select_reg_rejects_bad_candidates_and_changes_nothing():
    X, y = _stream()
    est = ACILClassifier().fit(X, y)
    for regs in ([], [0.1, -1.0], [[0.1]]):
        with pytest.raises(ValueError, match="regs"):
            est.select_reg(X, y, regs=regs)
    assert est.reg == 0.1


# --- novelty ---------------------------------------------------------------------


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("n_components", [1, 4])
def test_novelty_score_is_the_predictive_variance(solver, n_components):
    X, y = _stream()
    est = _learn(AnalyticClassifier(solver=solver, n_components=n_components, random_state=0), X, y, _tasks(y)[:2])
    est.set_params(reg=0.5)
    rows = np.concatenate(_tasks(y)[:2])
    queries = _stream(seed=5, n_rows=20)[0]
    student, z = normalize(X[rows]), normalize(queries)
    temperature = partition_temperature(est.T_base, est.delta, len(est.partition_centers_))
    gamma, gamma_q = (responsibilities(s, est.partition_centers_, temperature) for s in (student, z))
    expected = np.zeros(len(queries))
    for k in range(gamma.shape[1]):
        precision = 0.5 * np.eye(10) + (student * gamma[:, k : k + 1]).T @ student
        expected += gamma_q[:, k] * np.einsum("ij,ij->i", z @ np.linalg.inv(precision), z)
    np.testing.assert_allclose(est.novelty_score(queries), expected, rtol=1e-10)


def test_novelty_score_is_highest_off_the_learned_span():
    X, y = _stream(n_features=10)
    X[:, -1] = 0.0
    est = ACILClassifier().fit(X, y)
    off_span = np.zeros((1, 10))
    off_span[0, -1] = 3.0
    scores = est.novelty_score(np.vstack([X[:5], off_span]))
    # A direction no learned row spans keeps the prior variance 1 / reg.
    assert scores[-1] == pytest.approx(1 / est.reg) and np.all(scores[:-1] < 0.1 * scores[-1])


def test_novelty_score_before_fit_raises():
    with pytest.raises(NotFittedError):
        ACILClassifier().novelty_score(np.ones((1, 3)))


# --- unlearning ------------------------------------------------------------------


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("hinf_gamma", [None, 5.0])
def test_unlearning_any_onehot_rows_equals_never_learning_them(solver, hinf_gamma):
    X, y = _stream()
    rng = np.random.default_rng(1)
    weights = rng.integers(1, 4, size=len(y)).astype(float)
    calls = np.array_split(rng.permutation(len(y)), [3, 100, 250])
    forgotten = rng.random(len(y)) < 0.3
    # Part of a row's weight can be forgotten too.
    removed_weight = np.where(forgotten, weights, 0.0)
    removed_weight[~forgotten & (weights > 1)] = 1.0
    touched = removed_weight > 0
    est = _learn(ACILClassifier(solver=solver, hinf_gamma=hinf_gamma), X, y, calls, weights)
    est.unlearn(X[touched], y[touched], sample_weight=removed_weight[touched])
    reference = _learn(ACILClassifier(solver=solver, hinf_gamma=hinf_gamma), X, y, calls, weights - removed_weight)
    _assert_same_weights(est, reference)
    np.testing.assert_allclose(est.class_count_, reference.class_count_)


@pytest.mark.parametrize("solver", SOLVERS)
def test_unlearning_onehot_rows_keeps_the_mixture_partition(solver):
    X, y = _stream()
    calls = _tasks(y)
    est = _learn(ACILClassifier(solver=solver, n_components=3, random_state=0), X, y, calls)
    partition = est.partition_centers_.copy()
    rows = np.concatenate(calls[1:])[::3]
    est.unlearn(X[rows], y[rows])
    assert np.array_equal(est.partition_centers_, partition)
    kept = [np.setdiff1d(c, rows) for c in calls]
    _assert_same_weights(est, _learn(clone(est), X, y, kept))


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("name", CONSTANT_ETA)
@pytest.mark.parametrize("n_components", [1, 3])
def test_unlearning_a_whole_teacher_call_equals_never_learning_it(solver, name, n_components):
    X, y = _stream()
    calls = _tasks(y)
    est = _learn(make_variant(name, solver=solver, n_components=n_components, random_state=0), X, y, calls)
    removed = np.random.default_rng(2).permutation(calls[2])  # in another order
    est.unlearn(X[removed], y[removed])
    reference = _learn(make_variant(name, solver=solver, n_components=n_components, random_state=0), X, y, [calls[i] for i in (0, 1, 3)])
    _assert_same_weights(est, reference)


@pytest.mark.parametrize("name", WITH_ETA_GMM)
def test_unlearning_a_call_with_eta_gmm_removes_it_with_its_own_eta(name):
    X, y = _stream()
    calls = _tasks(y)
    est = _learn(make_variant(name, random_state=0), X, y, calls)
    etas = _call_etas(est, y, calls)
    est.unlearn(X[calls[1]], y[calls[1]])
    # Later calls keep the eta_gmm they were learned with (it counted the removed classes).
    kept = [0, 2, 3]
    expected = _closed_form(est, X, y, [calls[i] for i in kept], [etas[i] for i in kept])
    for got, want in zip(_weights(est), expected, strict=True):
        assert _relative(got, want) < 1e-9
    # Removing the later calls too leaves exactly the estimator of the first call.
    est.unlearn(X[calls[3]], y[calls[3]])
    est.unlearn(X[calls[2]], y[calls[2]])
    _assert_same_weights(est, _learn(make_variant(name, random_state=0), X, y, calls[:1]))


@pytest.mark.parametrize("name", WITH_ETA_GMM)
def test_unlearning_a_call_of_known_classes_with_eta_gmm_equals_never_learning_it(name):
    # A call that brings no new class leaves every later eta_gmm as it was.
    X, y = _stream()
    tasks = _tasks(y)
    first_half, second_half = tasks[0][::2], tasks[0][1::2]
    calls = [first_half, second_half, tasks[1], tasks[2]]
    est = _learn(make_variant(name, random_state=0), X, y, calls)
    est.unlearn(X[second_half], y[second_half])
    reference = _learn(make_variant(name, random_state=0), X, y, [first_half, tasks[1], tasks[2]])
    _assert_same_weights(est, reference)


def test_a_class_whose_rows_are_all_unlearned_is_no_longer_predicted():
    X, y = _stream()
    est = ACILClassifier().fit(X, y)
    assert est.learned_mask_[4]
    est.unlearn(X[y == 4], y[y == 4])
    assert not est.learned_mask_[4] and est.class_count_[4] == 0.0
    assert not np.any(est.predict(X) == 4)
    assert np.all(est.predict_proba(X)[:, 4] == 0.0)
    assert np.all(est.decision_function(X)[:, 4] == 0.0)


def test_a_teacher_class_unlearned_with_its_call_is_no_longer_predicted():
    X, y = _stream()
    calls = _tasks(y)
    est = _learn(make_variant("hacil"), X, y, calls)
    est.unlearn(X[calls[0]], y[calls[0]])
    gone = np.unique(y[calls[0]])
    assert not est.learned_mask_[gone].any()
    assert not np.isin(est.predict(X), gone).any()


@pytest.mark.parametrize("solver", SOLVERS)
def test_unlearning_rows_never_learned_raises_and_changes_nothing(solver):
    X, y = _stream(n_features=10)
    X[:, -1] = 0.0
    est = ACILClassifier(solver=solver).fit(X[:200], y[:200])
    before = _snapshot(est)
    stranger = X[:3].copy()
    stranger[:, -1] = 5.0
    with pytest.raises(ValueError, match="never learned"):
        est.unlearn(stranger, y[:3])
    assert _snapshot(est) == before
    # More weight than the class learned.
    rows = y[:200] == 2
    with pytest.raises(ValueError, match="never learned"):
        est.unlearn(X[:200][rows], y[:200][rows], sample_weight=np.full(rows.sum(), 2.0))
    assert _snapshot(est) == before


def test_a_teacher_call_must_be_unlearned_whole_and_once():
    X, y = _stream()
    calls = _tasks(y)
    est = _learn(make_variant("uacil"), X, y, calls)
    before = _snapshot(est)
    with pytest.raises(ValueError, match="whole calls"):
        est.unlearn(X[calls[1][:-1]], y[calls[1][:-1]])
    both = np.concatenate(calls[1:3])
    with pytest.raises(ValueError, match="whole calls"):
        est.unlearn(X[both], y[both])
    assert _snapshot(est) == before
    est.unlearn(X[calls[1]], y[calls[1]])
    with pytest.raises(ValueError, match="already unlearned"):
        est.unlearn(X[calls[1]], y[calls[1]])
    # A call of classes still learned elsewhere, passed a second time.
    twice = _learn(make_variant("uacil"), X, y, [calls[0][::2], calls[0][1::2]])
    twice.unlearn(X[calls[0][1::2]], y[calls[0][1::2]])
    with pytest.raises(ValueError, match="whole calls"):
        twice.unlearn(X[calls[0][1::2]], y[calls[0][1::2]])


def test_unlearning_every_learned_row_is_refused():
    X, y = _stream()
    est = ACILClassifier().fit(X, y)
    before = _snapshot(est)
    with pytest.raises(ValueError, match="no learned class"):
        est.unlearn(X, y)
    assert _snapshot(est) == before


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda est, X, y: est.unlearn(X[:, :5], y), ValueError, "features"),
        (lambda est, X, y: est.unlearn(X, np.full(len(y), 99)), ValueError, "never learned"),
        (lambda est, X, y: est.unlearn(np.full_like(X, np.nan), y), ValueError, "NaN"),
        (lambda est, X, y: est.unlearn(X[:0], y[:0]), ValueError, "0 sample"),
    ],
)
def test_bad_unlearn_input_raises_and_changes_nothing(call, error, match):
    X, y = _stream()
    est = ACILClassifier().fit(X, y)
    before = _snapshot(est)
    with pytest.raises(error, match=match):
        call(est, X[:10], y[:10])
    assert _snapshot(est) == before


def test_unlearn_before_fit_raises():
    with pytest.raises(NotFittedError):
        ACILClassifier().unlearn(np.ones((2, 3)), [0, 1])


def test_unlearning_survives_pickling_and_merging():
    X, y = _stream()
    calls = _tasks(y)
    first = _learn(make_variant("vanilla"), X, y, calls[:2])
    second = _learn(clone(first), X, y, calls[2:])
    merged = pickle.loads(pickle.dumps(first)).merge(second)
    merged.unlearn(X[calls[3]], y[calls[3]])
    _assert_same_weights(merged, _learn(make_variant("vanilla"), X, y, calls[:3]))


@pytest.mark.parametrize("name", VARIANT_NAMES)
def test_fit_after_unlearn_starts_afresh(name):
    X, y = _stream()
    calls = _tasks(y)
    est = _learn(make_variant(name, random_state=0), X, y, calls)
    est.unlearn(X[calls[1]], y[calls[1]])
    _assert_same_weights(est.fit(X, y), make_variant(name, random_state=0).fit(X, y))
