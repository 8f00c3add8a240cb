"""Metrics of the benchmark against hand-computed values."""

import numpy as np
import pytest

from benchmarks.metrics import (
    all_accuracy,
    average_forgetting,
    average_incremental_accuracy,
    backward_transfer,
    mean_and_spread,
    seen_accuracy,
    task_accuracies,
)

# After task t (row), accuracy on task j's classes (column). Each entry that a
# plausible slip would read instead of the right one differs from it:
# - task 0: the best earlier accuracy, 0.8 after task 1, is neither the accuracy when
#   it was learned (0.5, the diagonal that backward transfer uses) nor the last
#   earlier one (0.6, after task 2);
# - task 1: the final accuracy 0.95 beats every earlier one, so a maximum that
#   wrongly includes the last row gives 0 instead of a negative forgetting;
# - task 2: 0.75 was reached before task 2 was learned (row 1) and must not count.
A = np.array(
    [
        [0.5, 0.0, 0.0, 0.0],
        [0.8, 0.6, 0.75, 0.0],
        [0.6, 0.9, 0.7, 0.0],
        [0.4, 0.95, 0.2, 0.9],
    ]
)


def test_average_forgetting_uses_best_earlier_accuracy():
    # task 0: max(0.5, 0.8, 0.6) - 0.4 = 0.4; task 1: max(0.6, 0.9) - 0.95 = -0.05;
    # task 2: max(0.7) - 0.2 = 0.5; mean 0.85 / 3
    assert average_forgetting(A) == pytest.approx(0.85 / 3)


def test_backward_transfer_uses_diagonal():
    # (0.4 - 0.5 + 0.95 - 0.6 + 0.2 - 0.7) / 3 = -0.25 / 3
    assert backward_transfer(A) == pytest.approx(-0.25 / 3)


def test_forgetting_and_transfer_undefined_for_one_task():
    assert np.isnan(average_forgetting([[0.7]]))
    assert np.isnan(backward_transfer([[0.7]]))


def test_non_square_matrix_is_rejected():
    with pytest.raises(ValueError, match="square"):
        average_forgetting(np.zeros((2, 3)))


def test_average_incremental_accuracy_includes_first_step():
    assert average_incremental_accuracy([0.9, 0.6, 0.3]) == pytest.approx(0.6)


def test_seen_excludes_unlearned_classes_and_all_counts_them_wrong():
    # classes 0, 1 learned (task 0), class 2 and 3 not yet
    y_true = np.array([0, 0, 1, 1, 2, 2, 3, 3])
    y_pred = np.array([0, 1, 1, 1, 0, 0, 1, 0])
    assert seen_accuracy(y_true, y_pred, [0, 1]) == pytest.approx(3 / 4)
    assert all_accuracy(y_true, y_pred) == pytest.approx(3 / 8)


def test_seen_is_nan_without_learned_rows():
    assert np.isnan(seen_accuracy([2, 3], [2, 3], seen_classes=[0, 1]))


def test_accuracy_matrix_rows_from_predictions():
    # Three tasks of one class each; predictions after each task, hand-checked.
    y_true = np.array([0, 0, 1, 1, 2, 2])
    tasks = [[0], [1], [2]]
    after = [
        np.array([0, 0, 0, 0, 0, 0]),  # task 0 learned: task 0 perfect
        np.array([0, 1, 1, 1, 1, 1]),  # task 0 half forgotten, task 1 perfect
        np.array([1, 1, 1, 2, 2, 2]),  # task 0 lost, task 1 half, task 2 perfect
    ]
    matrix = np.array([task_accuracies(y_true, pred, tasks) for pred in after])
    expected = np.array([[1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.0, 0.5, 1.0]])
    np.testing.assert_allclose(matrix, expected)
    assert average_forgetting(matrix) == pytest.approx(((1.0 - 0.0) + (1.0 - 0.5)) / 2)
    assert backward_transfer(matrix) == pytest.approx(((0.0 - 1.0) + (0.5 - 1.0)) / 2)


def test_mean_and_spread_over_seeds():
    mean, spread = mean_and_spread([[0.2, 0.5], [0.4, 0.5]])
    np.testing.assert_allclose(mean, [0.3, 0.5])
    np.testing.assert_allclose(spread, [np.std([0.2, 0.4], ddof=1), 0.0])


def test_spread_of_a_single_seed_is_zero():
    mean, spread = mean_and_spread([[0.2, 0.5]])
    np.testing.assert_allclose(mean, [0.2, 0.5])
    np.testing.assert_allclose(spread, [0.0, 0.0])


def test_task_accuracies_match_seen_accuracy_per_task():
    rng = np.random.default_rng(0)
    y_true = rng.integers(0, 12, size=500)
    y_pred = np.where(rng.random(500) < 0.6, y_true, rng.integers(0, 12, size=500))
    tasks = [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9]]  # classes 10, 11 in no task
    expected = [seen_accuracy(y_true, y_pred, classes) for classes in tasks]
    np.testing.assert_allclose(task_accuracies(y_true, y_pred, tasks), expected)


def test_task_accuracies_with_string_labels_and_empty_task():
    y_true = np.array(["a", "a", "b", "c"])
    y_pred = np.array(["a", "b", "b", "a"])
    result = task_accuracies(y_true, y_pred, [["a"], ["b", "c"], ["z"]])
    np.testing.assert_allclose(result[:2], [0.5, 0.5])
    assert np.isnan(result[2])


@pytest.mark.parametrize(
    "module_name", ["benchmarks.metrics", "benchmarks.predictions", "benchmarks.protocol", "benchmarks.registry", "benchmarks.speed"]
)
def test_benchmark_docstring_examples_run(module_name):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module_name), optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted > 0
