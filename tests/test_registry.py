"""Registry: Table III's test-time evaluations of one training run; several heads of one run
evaluated without changing it; the one source of order."""

import io

import joblib
import numpy as np
import pytest

from benchmarks import predictions, registry
from benchmarks.protocol import run_protocol, stream_from_bunch
from sklearn_acil import SessionAligner, make_incremental_pipeline
from sklearn_acil.datasets import make_lifelong_vpr


@pytest.fixture(scope="module")
def stream():
    return stream_from_bunch(make_lifelong_vpr(preset="small", n_features=64, random_state=0))


def _method(methods, row, da_mode="No DA"):
    (method,) = [m for m in methods if row in m.rows and m.da_mode == da_mode]
    return method


def test_table3_runs_and_their_modes():
    methods = registry.default_registry()
    with_modes = [m.row_id(row) for m in methods if m.test_time and m.in_paper_tables for row in m.rows]
    # every baseline, the reference, the eight variants without DA, SLAM in every training-time DA
    assert len(with_modes) == 9 + 1 + 8 + 3
    assert {"SLAM (Full, Proposed) [Vanilla DA]", "SLAM (Full, Proposed) [Analytic A-DDA]"} <= set(with_modes)
    assert f"SLAM (Full, Proposed) [{registry.DDA_MODE}]" in with_modes
    assert all(m.test_time == registry.TEST_TIME_MODES for m in methods if m.test_time and m.in_paper_tables)
    assert not _method(methods, "HACIL", "Vanilla DA").test_time
    clslam = _method(methods, "CL-SLAM (Expert)")
    assert set(clslam.evaluations(clslam.rows)) == {
        (row, mode) for row in clslam.rows for mode in registry.TEST_TIME_MODES
    }
    assert clslam.row_id("CL-SLAM (Expert)", "causal") == "CL-SLAM (Expert) [test-time causal]"


@pytest.mark.parametrize("row", ["Vanilla", "SLAM (Full, Proposed)", registry.REFERENCE_ROW])
def test_session_aligner_comes_first_and_none_is_the_learner_without_it(stream, row):
    method = _method(registry.default_registry(), row)
    context = registry.BuildContext(random_state=0, n_features=stream.X_train.shape[1], projection_dim=32)
    pipeline = method.build(context)
    assert isinstance(pipeline.steps[0][1], SessionAligner)
    bare = pipeline[1:]
    assert not any(isinstance(step, SessionAligner) for _, step in bare.steps)
    with_aligner = run_protocol(pipeline, stream, predictors=method.evaluations(method.rows))
    without = run_protocol(method.build(context)[-1], stream)[None]  # the classifier alone, as before
    # the aligner's training output is its input: "none" is today's Table I row, bit for bit
    np.testing.assert_array_equal(with_aligner[row, "none"].all, without.all)
    np.testing.assert_array_equal(with_aligner[row, "none"].matrix, without.matrix)
    assert not np.array_equal(with_aligner[row, "session"].all, without.all)


class _ModeRecorder(SessionAligner):
    """A SessionAligner that records the mode of every ``transform`` call."""

    calls = []

    def transform(self, X):
        type(self).calls.append((self.mode, len(X)))
        return super().transform(X)


def test_each_mode_aligns_with_its_own_mode_and_leaves_the_pipeline_unchanged(stream):
    from sklearn.linear_model import RidgeClassifier

    pipeline = make_incremental_pipeline(_ModeRecorder(), RidgeClassifier())
    X, y = stream.X_train, stream.y_train
    pipeline.fit(X, y)
    evaluations = registry.Method(
        rows=("r",), da_mode="No DA", family="baseline", build=None, test_time=registry.TEST_TIME_MODES
    ).evaluations(("r",))
    X_session = stream.tests[stream.sessions[0]][0]
    _ModeRecorder.calls = []
    predictions = {mode: evaluations["r", mode](pipeline, X_session) for mode in registry.TEST_TIME_MODES}
    assert _ModeRecorder.calls == [("session", len(X_session)), ("causal", len(X_session))]
    assert pipeline[0].mode == "session"  # the fitted aligner is not switched
    ridge = pipeline[-1]
    np.testing.assert_array_equal(predictions["none"], ridge.predict(X_session))
    for mode in ("session", "causal"):
        aligned = SessionAligner(mode=mode).fit(X).transform(X_session)
        np.testing.assert_array_equal(predictions[mode], ridge.predict(aligned))


def test_table3_group_selects_the_runs_with_test_time_modes():
    methods = registry.default_registry()
    picked = registry.select_rows(methods, ["table3"])
    assert all(m.test_time for m, _ in picked) and len(picked) == 8 + 1 + 8 + 3
    assert len(registry.select_rows(methods, ["table2"])) == 24


@pytest.fixture(scope="module")
def clslam_run():
    pytest.importorskip("torch")
    (method,) = [m for m in registry.default_registry() if "CL-SLAM (Expert)" in m.rows]
    context = registry.BuildContext(random_state=0, quick=True, n_features=16, projection_dim=8)
    estimator = method.build(context)
    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(120, 16)), np.repeat(np.arange(4), 30)
    for task in (0, 1):  # after the second task the expert knows mostly that task: the heads differ
        rows = (y >= 2 * task) & (y < 2 * task + 2)
        estimator.partial_fit(X[rows], y[rows], classes=np.arange(4))
    return method, estimator, X


def test_clslam_declares_two_heads_of_one_run(clslam_run):
    method, _, _ = clslam_run
    assert method.rows == ("CL-SLAM (Expert)", "CL-SLAM (Generalizer)")
    assert method.heads == {
        "CL-SLAM (Expert)": {"predict_with": "expert"},
        "CL-SLAM (Generalizer)": {"predict_with": "generalizer"},
    }


def test_evaluating_the_heads_changes_nothing(clslam_run):
    method, estimator, X = clslam_run
    final = estimator.steps[-1][1]
    estimator.predict(X)  # a first predict puts the torch modules in eval mode; hash the state after it
    before = joblib.hash(estimator)
    predicted = {key: evaluate(estimator, X) for key, evaluate in method.evaluations(method.rows).items()}
    assert joblib.hash(estimator) == before and final.predict_with == "generalizer"
    # each head predicts as the estimator does with that head chosen (test-time "none": no aligner)
    for row, params in method.heads.items():
        chosen = joblib.load(_dumped(estimator))
        chosen.steps[-1][1].set_params(**params)
        np.testing.assert_array_equal(predicted[row, "none"], chosen[1:].predict(X))
    assert not np.array_equal(predicted["CL-SLAM (Expert)", "none"], predicted["CL-SLAM (Generalizer)", "none"])


def _dumped(estimator):
    buffer = io.BytesIO()
    joblib.dump(estimator, buffer)
    buffer.seek(0)
    return buffer


def test_a_head_with_an_unknown_parameter_is_refused(clslam_run):
    _, estimator, X = clslam_run
    with pytest.raises(ValueError, match=r"CLSLAMClassifier has no parameters \['predict_by'\]"):
        predictions.predict_head(estimator, X, {"predict_by": "expert"})


def test_row_ranks_follow_the_registry():
    methods = registry.default_registry()
    ranks = registry.row_ranks(methods)
    assert list(ranks) == [m.row_id(row, mode) for m in methods for row in m.rows for mode in m.test_time_modes]
    assert ranks["SLAM (Full, Proposed)"] + 1 == ranks["SLAM (Full, Proposed) [test-time session]"]
    assert list(ranks.values()) == list(range(len(ranks)))
