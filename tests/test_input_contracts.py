"""Input contracts of the array-level estimators: output dtypes, feature counts at
prediction, the binary teacher decision, and merging in the Woodbury form."""

import numpy as np
import pytest
from _oracle import teacher_logits

from sklearn_acil import ACILClassifier, AnalyticDomainAdapter, MomentAligner, TaskSpecialistTeacher

ALIGNERS = [MomentAligner, AnalyticDomainAdapter]


def _two_calls(dtype):
    rng = np.random.default_rng(0)
    X1 = rng.normal(size=(40, 3)) * 4
    X2 = rng.normal(2.0, 3.0, size=(40, 3)) * 4
    y = np.repeat([0, 1], 20)
    return X1.astype(dtype), X2.astype(dtype), y


def _aligned(cls, inference, X1, X2, y):
    """An aligner fed both calls and its outputs: each call's, then the second call's again."""
    aligner = cls(inference=inference)
    outputs = [aligner.partial_fit_transform(X1, y), aligner.partial_fit_transform(X2, y)]
    outputs.append(aligner.transform(X2))
    return aligner, outputs


@pytest.mark.parametrize("cls", ALIGNERS)
@pytest.mark.parametrize("inference", ["identity", "batch"])
def test_integer_input_is_aligned_as_float64(cls, inference):
    X1, X2, y = _two_calls(np.int64)
    _, outputs = _aligned(cls, inference, X1, X2, y)
    assert all(out.dtype == np.float64 for out in outputs)
    np.testing.assert_array_equal(outputs[0], X1.astype(np.float64))


@pytest.mark.parametrize("cls", ALIGNERS)
@pytest.mark.parametrize("inference", ["identity", "batch"])
def test_float32_input_stays_float32_in_every_mode(cls, inference):
    X1, X2, y = _two_calls(np.float32)
    aligner, outputs = _aligned(cls, inference, X1, X2, y)
    assert all(out.dtype == np.float32 for out in outputs)
    # Computed in float64, then rounded once: the same as aligning the float64 copy.
    reference = cls(inference=inference)
    reference.partial_fit_transform(X1.astype(np.float64), y)
    expected = reference.partial_fit_transform(X2.astype(np.float64), y).astype(np.float32)
    np.testing.assert_array_equal(outputs[1], expected)
    assert set(aligner.__sklearn_tags__().transformer_tags.preserves_dtype) == {"float64", "float32"}


@pytest.mark.parametrize("cls", ALIGNERS)
def test_transform_rejects_another_feature_count_and_keeps_the_fitted_one(cls):
    X1, X2, y = _two_calls(np.float64)
    aligner = cls(inference="batch").fit(X1, y)
    with pytest.raises(ValueError, match="features"):
        aligner.transform(np.hstack([X2, X2]))
    assert aligner.n_features_in_ == 3
    assert aligner.transform(X2).shape == X2.shape


def test_teacher_binary_decision_is_the_logit_difference():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(30, 4))
    y = (X[:, 0] > 0).astype(int)
    teacher = TaskSpecialistTeacher(kappa=5.0).fit(X, y)
    _, logits = teacher_logits(X, y, np.ones(len(y)), 5.0)
    np.testing.assert_allclose(teacher.decision_function(X), logits[:, 1] - logits[:, 0], rtol=1e-9, atol=1e-12)


def test_teacher_predicts_in_float64_whatever_the_input_dtype():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(30, 4)).astype(np.float32)
    y = rng.integers(0, 3, size=30)
    teacher = TaskSpecialistTeacher().fit(X, y)
    assert teacher.decision_function(X).dtype == np.float64
    np.testing.assert_array_equal(teacher.decision_function(X), teacher.decision_function(X.astype(np.float64)))


def test_teacher_rejects_another_feature_count_at_prediction():
    rng = np.random.default_rng(3)
    X, y = rng.normal(size=(30, 4)), rng.integers(0, 3, size=30)
    teacher = TaskSpecialistTeacher().fit(X, y)
    with pytest.raises(ValueError, match="features"):
        teacher.predict(X[:, :3])
    assert teacher.n_features_in_ == 4


def test_merge_in_the_woodbury_form_equals_one_stream():
    rng = np.random.default_rng(4)
    X, y = rng.normal(size=(120, 6)), rng.integers(0, 4, size=120)
    whole = ACILClassifier(solver="woodbury").fit(X, y)
    left = ACILClassifier(solver="woodbury").fit(X[:50], y[:50])
    left.merge(ACILClassifier(solver="woodbury").fit(X[50:], y[50:]))
    assert all(state.inverse is not None for state in left._snapshot.components)
    np.testing.assert_allclose(left.decision_function(X), whole.decision_function(X), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(left._snapshot.components[0].cross, whole._snapshot.components[0].cross, rtol=1e-12, atol=1e-15)


def test_adda_needs_labels_on_every_call():
    X1, X2, y = _two_calls(np.float64)
    adda = AnalyticDomainAdapter().fit(X1, y)
    with pytest.raises(ValueError, match="requires y"):
        adda.partial_fit(X2)
    assert adda.n_calls_ == 1


def test_statistics_added_in_the_woodbury_form_keep_the_inverse():
    # The path dask_partial_fit takes: a call's reduced sums added to a stored K.
    from sklearn_acil import _rls

    rng = np.random.default_rng(5)
    X, Y = rng.normal(size=(20, 5)), rng.random(size=(20, 3))
    state = _rls.initial_state(5, 3, reg=0.1, form="woodbury")
    added = _rls.add_statistics(state, X.T @ X, X.T @ Y, 0.96, form="woodbury")
    assert added.precision is None
    np.testing.assert_allclose(added.inverse, np.linalg.inv(0.1 * np.eye(5) + 0.96 * X.T @ X), rtol=1e-10)
    np.testing.assert_allclose(added.cross, X.T @ Y, rtol=1e-12)
