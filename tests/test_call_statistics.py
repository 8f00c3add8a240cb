"""A call's statistics: each pass's records add over blocks, and both absorb paths agree."""

import numpy as np
import pytest
from sklearn.preprocessing import normalize

from sklearn_acil import make_variant
from sklearn_acil._call_statistics import (
    CallModel,
    LogitMoments,
    absorb,
    call_eta,
    call_targets,
    component_rows,
    in_memory_call,
    learned_positions,
    logit_moments,
    teacher_sums,
)
from sklearn_acil._state import AnalyticState
from _streams import blobs


def _call(seed=0, n_rows=120, n_features=9, n_classes=5):
    rng = np.random.default_rng(seed)
    X, y = blobs(
        n_classes=n_classes, n_rows=n_rows, n_features=n_features, scale=1.0, noise=0.5, seed=rng
    )
    weights = rng.integers(0, 3, size=n_rows).astype(float)
    return X, y, weights


def _model(name, X, n_classes=5, n_components=3):
    centers = normalize(X[:n_components])
    return CallModel.for_call(
        make_variant(name, n_components=n_components, T_base=0.05), np.arange(n_classes), None, centers
    )


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def test_logit_moments_are_the_weighted_population_std_and_add_over_blocks():
    values = np.array([[0.0, 1.0], [2.0, 1.0], [2.0, 4.0], [5.0, -1.0]])
    weights = np.array([1.0, 2.0, 0.0, 1.5])
    whole = logit_moments(values, weights)
    mean = np.average(values, axis=0, weights=weights)
    expected = np.sqrt(np.average((values - mean) ** 2, axis=0, weights=weights))
    assert np.allclose(whole.std(), expected, rtol=1e-14)
    # A weight of 2 counts a row twice.
    repeated = logit_moments(np.repeat(values, [1, 2, 0, 1], axis=0), np.array([1.0, 1, 1, 1.5]))
    assert np.allclose(repeated.std(), whole.std(), rtol=1e-14)
    parts = [logit_moments(values[rows], weights[rows]) for rows in (slice(0, 1), slice(1, 3), slice(3, 4))]
    added = parts[0] + parts[1] + parts[2]
    assert np.allclose(added.std(), whole.std(), rtol=1e-14)
    assert np.isclose(added.weight, weights.sum())
    empty = logit_moments(values[2:3], weights[2:3])
    assert (empty + parts[0]) is parts[0] and (parts[0] + empty) is parts[0]
    assert isinstance(added, LogitMoments)


@pytest.mark.parametrize("name", ["vanilla", "uacil", "slam"])
def test_every_pass_adds_over_blocks(name):
    X, y, weights = _call()
    model = _model(name, X)
    blocks = np.array_split(np.arange(len(y)), [1, 40, 41, 90])
    teacher = None
    if model.uses_teacher:
        teacher = model.teacher(learned_positions(y, weights))
        whole = teacher_sums(teacher, normalize(X), y, weights)
        added = sum((teacher_sums(teacher, normalize(X[b]), y[b], weights[b]) for b in blocks[1:]),
                    teacher_sums(teacher, normalize(X[blocks[0]]), y[blocks[0]], weights[blocks[0]]))
        assert _relative(added.gram, whole.gram) < 1e-12
        assert _relative(added.cross, whole.cross) < 1e-12
        teacher = teacher.solved(whole)

    def sums(rows):
        scaled = None if teacher is None else teacher.scaled_logits(normalize(X[rows]))
        targets = call_targets(model, teacher, y[rows], scaled)
        return component_rows(model, normalize(X[rows]), targets, y[rows], weights[rows]).sums()

    whole = sums(np.arange(len(y)))
    added = sums(blocks[0])
    for rows in blocks[1:]:
        added = added + sums(rows)
    assert added.n_rows == len(y)
    for got, want in zip(added.grams + added.crosses, whole.grams + whole.crosses):
        assert _relative(got, want) < 1e-12
    assert np.allclose(added.class_mass, whole.class_mass, rtol=1e-12)
    # class_mass[k, c] is the sum of w * gamma_k over the rows of class c.
    gamma = model.responsibilities(normalize(X))
    assert np.allclose(whole.class_mass, (gamma * weights[:, None]).T @ np.eye(5)[y], rtol=1e-12)


@pytest.mark.parametrize("solver", ["cholesky", "woodbury", "auto"])
def test_absorbing_rows_or_their_sums_gives_one_state(solver):
    X, y, weights = _call(1)
    model = _model("slam", X)
    start = AnalyticState.initial(model.classes, None, model.centers, reg=0.1, solver=solver)
    call = in_memory_call(model, X, normalize(X), y, weights)
    positions = learned_positions(y, weights)
    from_rows = absorb(start, model, call, positions, solver)
    from_sums = absorb(start, model, call.sums(), positions, solver)
    for a, b in zip(from_rows.weights(), from_sums.weights()):
        assert _relative(a, b) < 1e-10
    for a, b in zip(from_rows.components, from_sums.components):
        assert (a.precision is None) == (b.precision is None)
    assert np.array_equal(from_rows.learned_mask, np.isin(np.arange(5), positions))
    assert from_rows.n_calls == 1 and start.n_calls == 0
    # The state before is untouched, and read-only.
    assert not start.components[0].cross.any()
    with pytest.raises(ValueError, match="read-only"):
        from_rows.components[0].cross[0, 0] = 1.0


def test_call_eta_is_equation_14():
    assert call_eta(False, None, 3, 10) == 1.0
    assert call_eta(True, None, 5, 10) == pytest.approx(1 + 0.25 / 1.25)
    assert call_eta(True, 5.0, 10, 10) == pytest.approx((1 + 0.25 / 1.5) * 0.96)
