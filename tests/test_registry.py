"""Registry: Table III's test-time evaluations of one training run."""

import numpy as np
import pytest

from benchmarks import registry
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
    with_modes = [m.row_id(row) for m in methods if m.test_time for row in m.rows]
    # every baseline, the reference, the eight variants without DA, SLAM in every training-time DA
    assert len(with_modes) == 9 + 1 + 8 + 3
    assert {"SLAM (Full, Proposed) [Vanilla DA]", "SLAM (Full, Proposed) [Analytic A-DDA]"} <= set(with_modes)
    assert f"SLAM (Full, Proposed) [{registry.DDA_MODE}]" in with_modes
    assert all(m.test_time == registry.TEST_TIME_MODES for m in methods if m.test_time)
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
