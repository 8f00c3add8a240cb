"""The task-specialist teacher (Eq. 7-9) against a hand computation."""

import numpy as np
import pytest

from sklearn_acil import TaskSpecialistTeacher
from sklearn_acil._call_statistics import CallTeacher, teacher_sums
from sklearn_acil._targets import l2_rows
from sklearn_acil._teacher import teacher_weights


def _call_teacher_logits(X, y_indices, n_classes, sample_weight):
    """The logits of the teacher a call fits (kappa 16, temperature 1: unscaled)."""
    teacher = CallTeacher(np.arange(n_classes), kappa=16.0, temperature=1.0)
    teacher = teacher.solved(teacher_sums(teacher, l2_rows(X), y_indices, sample_weight))
    return teacher.scaled_logits(l2_rows(X))


def test_teacher_by_hand():
    # Orthonormal rows: R = 1.1 I, Tr(R)/D = 1.1, eps_stable = 1.1e-5, so
    # W = I / (1.1 + 1.1e-5); normalized columns are I and the logits 16 I.
    X = np.eye(2)
    weights = teacher_weights(X, np.eye(2), np.ones(2), reg=0.1)
    assert np.allclose(weights, np.eye(2) / (1.1 + 1.1e-5), rtol=1e-14, atol=0)
    logits = _call_teacher_logits(3.0 * X, np.array([0, 1]), 2, np.ones(2))
    assert np.allclose(logits, 16.0 * np.eye(2), rtol=1e-14, atol=0)


def test_eps_stable_enters_the_solve():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(6, 3))
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    Y = np.eye(2)[[0, 1, 0, 1, 1, 0]]
    precision = 0.1 * np.eye(3) + X.T @ X
    eps = 1e-5 * np.trace(precision) / 3
    expected = np.linalg.solve(precision + eps * np.eye(3), X.T @ Y)
    assert np.allclose(teacher_weights(X, Y, np.ones(6), reg=0.1), expected, rtol=1e-12, atol=0)


def test_public_teacher_is_the_teacher_of_a_call():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(40, 5))
    y = rng.choice(["a", "b", "c"], size=40)
    teacher = TaskSpecialistTeacher().fit(X, y)
    local = np.searchsorted(teacher.classes_, y)
    expected = _call_teacher_logits(X, local, 3, np.ones(40))
    assert np.allclose(teacher.decision_function(X), expected)
    assert np.array_equal(teacher.predict(X), teacher.classes_[expected.argmax(axis=1)])


def test_teacher_binary_decision_is_one_dimensional():
    X = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.1]])
    teacher = TaskSpecialistTeacher().fit(X, [0, 1, 0])
    assert teacher.decision_function(X).shape == (3,)
    assert teacher.decision_function(X)[1] > 0


def test_teacher_rejects_nan():
    with pytest.raises(ValueError, match="NaN"):
        TaskSpecialistTeacher().fit([[np.nan, 1.0], [1.0, 0.0]], [0, 1])
