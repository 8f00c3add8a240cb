"""make_place_recognizer: exact streaming, a label-free hyper-parameter rule, pickling mid-stream; select_place_recognizer."""

import pickle

import numpy as np
import pytest

from sklearn_acil import (
    HashedSubclassClassifier,
    IncrementalPipeline,
    SessionAligner,
    make_place_recognizer,
    select_place_recognizer,
)
from sklearn_acil.datasets import make_lifelong_vpr


@pytest.fixture(scope="module")
def stream():
    """The small lifelong-VPR stream: training rows, their tasks, and the test sessions."""
    bunch = make_lifelong_vpr("small", random_state=0)
    frame = bunch.frame
    train = ((frame["session"] == bunch.train_session) & (frame["split"] == "train")).to_numpy()
    X, y = np.asarray(bunch.data, dtype=np.float64), np.asarray(bunch.target)
    tests = {
        name: (X[mask], y[mask])
        for name in bunch.test_sessions
        if (mask := ((frame["session"] == name) & (frame["split"] == "test")).to_numpy()).any()
    }
    return X[train], y[train], [np.asarray(t) for t in bunch.task_classes], tests


def _learn(recognizer, X, y, tasks, classes):
    for task in tasks:
        rows = np.isin(y, task)
        recognizer.partial_fit(X[rows], y[rows], classes=classes)
    return recognizer


def test_first_step_is_the_session_aligner():
    recognizer = make_place_recognizer()
    assert isinstance(recognizer, IncrementalPipeline)
    assert isinstance(recognizer[0], SessionAligner)
    assert isinstance(recognizer[-1], HashedSubclassClassifier)


# The defaults, and the candidates of select_place_recognizer with more tables
# (Table IV's choice on the default data is 32 x 4 at relative_reg 64).
CONFIGURATIONS = [{}, {"n_codes": 32, "n_tables": 4, "relative_reg": 64.0}, {"n_codes": 16, "n_tables": 8, "relative_reg": 4.0}]


@pytest.mark.parametrize("params", CONFIGURATIONS, ids=["default", "32x4", "16x8"])
def test_streamed_over_uneven_calls_equals_one_call(stream, params):
    X, y, _, tests = stream
    classes = np.unique(y)
    order = np.random.default_rng(0).permutation(len(y))
    bounds = [0, 1, 7, 130, 131, 600, len(y)]
    streamed = make_place_recognizer(**params)
    for start, stop in zip(bounds[:-1], bounds[1:]):
        rows = order[start:stop]
        streamed.partial_fit(X[rows], y[rows], classes=classes)
    joint = make_place_recognizer(**params).partial_fit(X, y, classes=classes)
    assert streamed[-1].reg_ == pytest.approx(joint[-1].reg_, rel=1e-15)
    for X_test, _ in tests.values():
        # Aligned (the whole pipeline) and without alignment (the aligner bypassed).
        np.testing.assert_allclose(
            streamed.decision_function(X_test), joint.decision_function(X_test), rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(
            streamed[1:].decision_function(X_test),
            joint[1:].decision_function(X_test),
            rtol=0,
            atol=1e-9,
        )


def _fitted_parameters(recognizer):
    """Everything the hyper-parameter rule sets, as plain values."""
    classifier = recognizer[-1]
    return {
        "params": recognizer.get_params(deep=True).__repr__(),
        "reg": classifier.reg_,
        "directions": classifier.directions_.copy(),
        "reference_mean": recognizer[0].mean_.copy(),
        "reference_var": recognizer[0].var_.copy(),
    }


def _protocol(X, y, tasks, tests):
    """Learn the stream, then predict each test session (labels passed, as a benchmark holds them)."""
    classes = np.unique(y)
    recognizer = _learn(make_place_recognizer(), X, y, tasks, classes)
    predictions = {name: recognizer.predict(X_test) for name, (X_test, _) in tests.items()}
    return _fitted_parameters(recognizer), predictions


def test_rule_is_deterministic_and_reads_no_test_label(stream):
    X, y, tasks, tests = stream
    rng = np.random.default_rng(1)
    poisoned = {name: (X_test, rng.permutation(y_test) + 1000) for name, (X_test, y_test) in tests.items()}
    first, predictions = _protocol(X, y, tasks, tests)
    again, predictions_again = _protocol(X, y, tasks, poisoned)
    assert first["params"] == again["params"]
    assert first["reg"] == again["reg"]
    for key in ("directions", "reference_mean", "reference_var"):
        np.testing.assert_array_equal(first[key], again[key])
    for name in tests:
        np.testing.assert_array_equal(predictions[name], predictions_again[name])
    # The rule reads the training rows only: relative_reg times rows (once per
    # hash table) over features.
    n_tables = make_place_recognizer()[-1].n_tables
    assert first["reg"] == pytest.approx(16.0 * n_tables * len(y) / X.shape[1], rel=1e-15)


@pytest.mark.parametrize("params", CONFIGURATIONS[:2], ids=["default", "32x4"])
def test_pickled_mid_stream_goes_on_as_the_original(stream, params):
    X, y, tasks, tests = stream
    classes = np.unique(y)
    original = _learn(make_place_recognizer(**params), X, y, tasks[:2], classes)
    restored = pickle.loads(pickle.dumps(original))
    _learn(original, X, y, tasks[2:], classes)
    _learn(restored, X, y, tasks[2:], classes)
    X_test = next(iter(tests.values()))[0]
    np.testing.assert_array_equal(original.decision_function(X_test), restored.decision_function(X_test))


def test_recognizes_test_sessions_far_above_chance(stream):
    X, y, tasks, tests = stream
    recognizer = _learn(make_place_recognizer(), X, y, tasks, np.unique(y))
    aligned = np.mean([np.mean(recognizer.predict(Xt) == yt) for Xt, yt in tests.values()])
    bypassed = np.mean([np.mean(recognizer[1:].predict(Xt) == yt) for Xt, yt in tests.values()])
    chance = 1 / len(np.unique(y))
    assert aligned > 5 * chance and bypassed > 5 * chance


def test_loads_with_skops_and_the_trusted_list(stream):
    sio = pytest.importorskip("skops.io")
    from sklearn_acil.persistence import trusted_types

    X, y, tasks, tests = stream
    recognizer = _learn(make_place_recognizer(), X, y, tasks[:2], np.unique(y))
    loaded = sio.loads(sio.dumps(recognizer), trusted=trusted_types())
    X_test = next(iter(tests.values()))[0]
    np.testing.assert_array_equal(loaded.decision_function(X_test), recognizer.decision_function(X_test))


def test_user_guide_blocks_run_alone():
    pytest.importorskip("sklearn_acil.metrics", reason="the page uses sklearn_acil.metrics")
    import re
    from pathlib import Path

    page = Path(__file__).resolve().parents[1] / "docs" / "user_guide" / "recognizing_places.md"
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, str(page), "exec"), {})


SMALL_GRID = {"codes_and_tables": ((8, 1), (4, 2)), "relative_reg": (1.0, 16.0)}


def test_selection_scores_are_the_streamed_recognizers_accuracies(stream):
    X, y, tasks, tests = stream
    name, (X_val, y_val) = next(iter(tests.items()))
    selection = select_place_recognizer(X, y, X_val, y_val, **SMALL_GRID)
    results = selection.results
    assert list(zip(results["n_codes"], results["n_tables"], results["relative_reg"])) == [
        (8, 1, 1.0), (8, 1, 16.0), (4, 2, 1.0), (4, 2, 16.0)
    ]
    for i in range(4):
        # built with the candidate's constants and streamed over the tasks, not fitted once
        recognizer = make_place_recognizer(
            n_codes=int(results["n_codes"][i]), n_tables=int(results["n_tables"][i]),
            relative_reg=float(results["relative_reg"][i]), random_state=0,
        )
        _learn(recognizer, X, y, tasks, np.unique(y))
        assert results["accuracy_none"][i] == np.mean(recognizer[1:].predict(X_val) == y_val)
        assert results["accuracy_session"][i] == np.mean(recognizer.predict(X_val) == y_val)
    np.testing.assert_array_equal(results["score"], (results["accuracy_none"] + results["accuracy_session"]) / 2)
    best = int(np.argmax(results["score"]))
    assert selection.best_params == {
        "n_codes": int(results["n_codes"][best]), "n_tables": int(results["n_tables"][best]),
        "relative_reg": float(results["relative_reg"][best]), "random_state": 0,
    }
    assert make_place_recognizer(**selection.best_params)[-1].n_codes == selection.best_params["n_codes"]


def test_selection_depends_on_the_validation_labels_only(stream):
    X, y, _, tests = stream
    (_, (X_val, y_val)), (_, (X_other, y_other)) = list(tests.items())[:2]
    first = select_place_recognizer(X, y, X_val, y_val, **SMALL_GRID)
    again = select_place_recognizer(X, y, X_val, y_val, **SMALL_GRID)
    assert first.best_params == again.best_params
    for key in first.results:
        np.testing.assert_array_equal(first.results[key], again.results[key])
    # another validation session can change the scores: the rule reads the session it is given
    other = select_place_recognizer(X, y, X_other, y_other, **SMALL_GRID)
    assert not np.array_equal(first.results["score"], other.results["score"])


def test_selection_ties_go_to_the_first_candidate(stream):
    X, y, _, tests = stream
    X_val, _ = next(iter(tests.values()))
    # labels no candidate predicts: every score is 0, the first candidate wins
    selection = select_place_recognizer(X, y, X_val, np.full(len(X_val), -1), **SMALL_GRID)
    assert np.all(selection.results["score"] == 0)
    assert selection.best_params == {"n_codes": 8, "n_tables": 1, "relative_reg": 1.0, "random_state": 0}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"X_validation": np.zeros((20, 3))}, "features"),
        ({"y_validation": np.zeros(3)}, "one label per validation row"),
        ({"codes_and_tables": ()}, "at least one"),
        ({"relative_reg": ()}, "at least one"),
    ],
)
def test_selection_refuses_bad_input(stream, change, message):
    X, y, _, tests = stream
    X_val, y_val = next(iter(tests.values()))
    arguments = {"X_validation": X_val, "y_validation": y_val} | change
    with pytest.raises(ValueError, match=message):
        select_place_recognizer(X, y, arguments["X_validation"], arguments["y_validation"],
                                codes_and_tables=change.get("codes_and_tables", ((8, 1),)),
                                relative_reg=change.get("relative_reg", (16.0,)))
