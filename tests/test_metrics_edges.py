"""Metrics at their smallest inputs: two tasks, and a task with a single test row."""

import numpy as np
import pytest

from benchmarks.metrics import average_forgetting, backward_transfer, task_accuracies


def test_two_tasks_already_have_forgetting_and_transfer():
    a = [[0.9, 0.0], [0.4, 0.8]]
    assert average_forgetting(a) == pytest.approx(0.5)
    assert backward_transfer(a) == pytest.approx(-0.5)


def test_a_task_with_one_test_row_has_an_accuracy():
    result = task_accuracies([0, 1, 1], [0, 1, 0], [[0], [1]])
    np.testing.assert_array_equal(result, [1.0, 0.5])
