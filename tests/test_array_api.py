"""The analytic core on the array API: torch (CPU here) and array_api_strict inputs.

With ``array_api_dispatch`` on, the state lives in the input's namespace and on its
device, the predictions come back there, and the numbers are the numpy path's: every
variant, solver and stream shape below agrees with numpy to 1e-10 relative on W and
on the logits (float64). sklearn's own array-API checks run in test_common.py.
"""

import pickle

import numpy as np
import pytest
import sklearn
from sklearn.random_projection import GaussianRandomProjection
from sklearn.utils._array_api import get_namespace_and_device

from sklearn_acil import (
    VARIANT_NAMES,
    ACILClassifier,
    AnalyticClassifier,
    TaskSpecialistTeacher,
    make_variant,
)
from sklearn_acil._array_api import to_numpy

torch = pytest.importorskip("torch")
array_api_strict = pytest.importorskip("array_api_strict")

NAMESPACES = {
    "torch-cpu": lambda a: torch.asarray(np.array(a), device="cpu"),
    "array_api_strict": lambda a: array_api_strict.asarray(np.array(a)),
}
VARIANTS = ["acil", *VARIANT_NAMES]
SOLVERS = ["cholesky", "woodbury", "auto"]
PARITY_RTOL = 1e-10


def _estimator(name, **params):
    if name == "acil":
        return ACILClassifier(**params)
    return make_variant(name, random_state=0, **params)


def _stream(seed=0, n_features=12):
    """Five calls of uneven sizes; labels grow, one sorts into the middle of the set."""
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(8, n_features))
    labels = [[0, 2], [2, 5], [1, 5, 7], [3], [0, 1, 2, 3, 5, 7]]
    sizes = [40, 7, 25, 3, 61]
    calls = []
    for call, (classes, size) in enumerate(zip(labels, sizes)):
        y = np.asarray(classes)[rng.integers(0, len(classes), size)]
        X = centers[y] + 0.4 * rng.normal(size=(size, n_features))
        weights = rng.uniform(0.5, 2.0, size) if call == 2 else None
        calls.append((X, y, weights))
    return calls, rng.normal(size=(30, n_features))


def _run(est, calls, convert, predict_after=(1, 3)):
    """Stream the calls; predict after some of them (the predict-ready path)."""
    for call, (X, y, weights) in enumerate(calls):
        weights = None if weights is None else convert(weights)
        est.partial_fit(convert(X), convert(y), sample_weight=weights)
        if call in predict_after:
            est.decision_function(convert(X[:1]))
    return est


def _relative(a, b):
    return float(np.abs(to_numpy(a) - b).max() / np.abs(b).max())


def _max_weight_difference(est, ref):
    return max(
        _relative(w, w_ref) for w, w_ref in zip(est._snapshot.weights(), ref._snapshot.weights())
    )


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("name", VARIANTS)
@pytest.mark.parametrize("namespace", NAMESPACES)
def test_every_variant_equals_the_numpy_path(namespace, name, solver):
    calls, X_test = _stream()
    convert = NAMESPACES[namespace]
    ref = _run(_estimator(name, solver=solver), calls, np.asarray)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(_estimator(name, solver=solver), calls, convert)
        scores = est.decision_function(convert(X_test))
        proba = est.predict_proba(convert(X_test))
        predicted = est.predict(convert(X_test))
    assert _max_weight_difference(est, ref) <= PARITY_RTOL
    assert _relative(scores, ref.decision_function(X_test)) <= PARITY_RTOL
    assert np.abs(to_numpy(proba) - ref.predict_proba(X_test)).max() <= 1e-12
    np.testing.assert_array_equal(to_numpy(predicted), ref.predict(X_test))
    np.testing.assert_array_equal(est.classes_, ref.classes_)
    np.testing.assert_array_equal(est.learned_mask_, ref.learned_mask_)


@pytest.mark.parametrize("namespace", NAMESPACES)
def test_state_and_outputs_stay_in_the_input_namespace_and_device(namespace):
    calls, X_test = _stream()
    convert = NAMESPACES[namespace]
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(make_variant("slam", random_state=0), calls, convert)
        X = convert(X_test)
        expected = get_namespace_and_device(X)
        snapshot = est._snapshot
        state = [snapshot.centers, snapshot.class_mass, *snapshot.weights()]
        for component in snapshot.components:
            state += [a for a in (component.precision, component.inverse, component.cross) if a is not None]
        outputs = [
            est.decision_function(X),
            est.predict(X),
            est.predict_proba(X),
            est.predict_log_proba(X),
            est.novelty_score(X),
        ]
        for array in state + outputs:
            namespace_, _, device_ = get_namespace_and_device(array)
            assert (namespace_, device_) == (expected[0], expected[2])
        for array in state:
            assert array.dtype == expected[0].float64


@pytest.mark.parametrize("namespace", NAMESPACES)
def test_float32_rows_are_learned_in_float64(namespace):
    calls, X_test = _stream()
    calls32 = [(X.astype(np.float32), y, w) for X, y, w in calls]
    convert = NAMESPACES[namespace]
    ref = _run(make_variant("u+h"), calls32, np.asarray)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(make_variant("u+h"), calls32, convert)
        scores = est.decision_function(convert(X_test.astype(np.float32)))
        xp, _, _ = get_namespace_and_device(scores)
    assert scores.dtype == xp.float64
    assert all(w.dtype == xp.float64 for w in est._snapshot.weights())
    assert _max_weight_difference(est, ref) <= PARITY_RTOL
    assert _relative(scores, ref.decision_function(X_test.astype(np.float32))) <= PARITY_RTOL


def test_a_projection_runs_on_the_host_and_its_rows_return_to_the_device():
    calls, X_test = _stream(n_features=20)
    projection = GaussianRandomProjection(8, random_state=0)
    ref = _run(make_variant("slam", projection=projection, random_state=0), calls, np.asarray)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(make_variant("slam", projection=projection, random_state=0), calls, NAMESPACES["torch-cpu"])
        scores = est.decision_function(torch.asarray(X_test))
    assert isinstance(scores, torch.Tensor)
    assert _relative(scores, ref.decision_function(X_test)) <= PARITY_RTOL


def test_string_labels_come_back_as_numpy():
    calls, X_test = _stream()
    names = np.array(["a", "b", "c", "d", "e", "f", "g", "h"])
    with sklearn.config_context(array_api_dispatch=True):
        est = ACILClassifier()
        for X, y, _ in calls:
            est.partial_fit(torch.asarray(X), names[y])
        predicted = est.predict(torch.asarray(X_test))
        scores = est.decision_function(torch.asarray(X_test))
    ref = ACILClassifier()
    for X, y, _ in calls:
        ref.partial_fit(X, names[y])
    assert isinstance(predicted, np.ndarray)
    np.testing.assert_array_equal(predicted, ref.predict(X_test))
    assert isinstance(scores, torch.Tensor)


def test_numpy_rows_for_a_torch_state_are_refused_even_without_dispatch():
    calls, X_test = _stream()
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(ACILClassifier(), calls, NAMESPACES["torch-cpu"])
    with pytest.raises(ValueError, match="must use the same namespace"):
        est.predict(X_test)
    # Without dispatch, scikit-learn's validation turns a tensor into numpy rows.
    with pytest.raises(ValueError, match="array_api_dispatch=True"):
        est.predict(torch.asarray(X_test))
    before = est._snapshot
    with pytest.raises(ValueError, match="must use the same namespace"):
        est.partial_fit(*calls[0][:2])
    assert est._snapshot is before


def test_select_reg_and_novelty_score_equal_the_numpy_path():
    calls, X_test = _stream()
    y_test = np.arange(30) % 8
    ref = _run(make_variant("g+h", solver="woodbury", random_state=0), calls, np.asarray)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(make_variant("g+h", solver="woodbury", random_state=0), calls, NAMESPACES["torch-cpu"])
        novelty = est.novelty_score(torch.asarray(X_test))
        scores = est.select_reg(torch.asarray(X_test), torch.asarray(y_test), regs=[1e-3, 0.1, 10.0])
    assert _relative(novelty, ref.novelty_score(X_test)) <= PARITY_RTOL
    np.testing.assert_array_equal(scores, ref.select_reg(X_test, y_test, regs=[1e-3, 0.1, 10.0]))
    assert est.reg == ref.reg


def test_merge_works_within_one_namespace_and_refuses_across():
    calls, X_test = _stream()
    convert = NAMESPACES["torch-cpu"]
    first, rest = calls[:1], calls[1:]
    ref = _run(ACILClassifier(), first, np.asarray).merge(_run(ACILClassifier(), rest, np.asarray))
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(ACILClassifier(), first, convert).merge(_run(ACILClassifier(), rest, convert))
        scores = est.decision_function(convert(X_test))
        with pytest.raises(ValueError, match="Cannot merge an estimator whose state is in"):
            est.merge(_run(ACILClassifier(), rest, np.asarray))
    assert _relative(scores, ref.decision_function(X_test)) <= PARITY_RTOL


def test_unlearn_and_dask_refuse_a_non_numpy_state_and_change_nothing():
    calls, _ = _stream()
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(ACILClassifier(), calls, NAMESPACES["torch-cpu"])
        before = est._snapshot
        X, y, _ = calls[0]
        with pytest.raises(ValueError, match=r"unlearn\(\) works on a numpy state only"):
            est.unlearn(torch.asarray(X), torch.asarray(y))
    assert est._snapshot is before
    dask_array = pytest.importorskip("dask.array")
    from sklearn_acil.distributed import dask_partial_fit

    with pytest.raises(ValueError, match=r"dask_partial_fit\(\) works on a numpy state only"):
        dask_partial_fit(est, dask_array.from_array(X, chunks=10), dask_array.from_array(y, chunks=10))
    assert est._snapshot is before


@pytest.mark.parametrize("namespace", NAMESPACES)
def test_a_pickled_state_keeps_its_namespace_and_goes_on_learning(namespace):
    calls, X_test = _stream()
    convert = NAMESPACES[namespace]
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(make_variant("slam", random_state=0), calls[:3], convert)
        copy = pickle.loads(pickle.dumps(est))
        for model in (est, copy):
            _run(model, calls[3:], convert, predict_after=())
        scores = est.decision_function(convert(X_test))
        copied = copy.decision_function(convert(X_test))
    assert type(copied) is type(scores)
    np.testing.assert_array_equal(to_numpy(copied), to_numpy(scores))


@pytest.mark.parametrize("namespace", NAMESPACES)
def test_teacher_equals_the_numpy_path(namespace):
    calls, X_test = _stream()
    X, y, weights = calls[2]
    convert = NAMESPACES[namespace]
    ref = TaskSpecialistTeacher().fit(X, y, sample_weight=weights)
    with sklearn.config_context(array_api_dispatch=True):
        teacher = TaskSpecialistTeacher().fit(convert(X), convert(y), sample_weight=convert(weights))
        scores = teacher.decision_function(convert(X_test))
        predicted = teacher.predict(convert(X_test))
    assert _relative(teacher.coef_, ref.coef_) <= PARITY_RTOL
    assert _relative(scores, ref.decision_function(X_test)) <= PARITY_RTOL
    np.testing.assert_array_equal(to_numpy(predicted), ref.predict(X_test))


def test_a_device_without_float64_is_refused():
    from sklearn_acil._array_api import state_dtype

    class Float32Only:
        __name__ = "float32_only"
        float64, float32 = "float64", "float32"

        @staticmethod
        def __array_namespace_info__():
            class Info:
                @staticmethod
                def dtypes(kind=None, device=None):
                    return {"float32": "float32"}

            return Info()

    with pytest.raises(ValueError, match="has no float64"):
        state_dtype(Float32Only(), "mps")
    assert state_dtype(array_api_strict, array_api_strict.Device("CPU_DEVICE")) == array_api_strict.float64


def test_numpy_rows_keep_the_numpy_state_with_dispatch_on():
    calls, X_test = _stream()
    ref = _run(AnalyticClassifier(), calls, np.asarray)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(AnalyticClassifier(), calls, np.asarray)
        scores = est.decision_function(X_test)
    assert isinstance(scores, np.ndarray)
    np.testing.assert_array_equal(scores, ref.decision_function(X_test))


@pytest.mark.parametrize("solver", ["cholesky", "woodbury"])
def test_a_reg_set_mid_stream_equals_the_numpy_path(solver):
    # set_params(reg=...) shifts R (Cholesky form) or solves for the new K (Woodbury form).
    calls, X_test = _stream()
    convert = NAMESPACES["torch-cpu"]
    ref = _run(_estimator("uacil", solver=solver), calls[:3], np.asarray)
    ref.set_params(reg=2.0)
    _run(ref, calls[3:], np.asarray)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(_estimator("uacil", solver=solver), calls[:3], convert)
        est.set_params(reg=2.0)
        _run(est, calls[3:], convert)
        scores = est.decision_function(convert(X_test))
    assert _max_weight_difference(est, ref) <= PARITY_RTOL
    assert _relative(scores, ref.decision_function(X_test)) <= PARITY_RTOL


@pytest.mark.parametrize("namespace", NAMESPACES)
def test_auto_switches_form_as_on_numpy(namespace):
    # Small calls that are each followed by a prediction move "auto" to the Woodbury form.
    rng = np.random.default_rng(3)
    X, y = rng.normal(size=(80, 64)), rng.integers(0, 5, 80)
    calls = [(X[:40], y[:40], None)] + [(X[i : i + 2], y[i : i + 2], None) for i in range(40, 80, 2)]
    predict_after = range(len(calls))
    convert = NAMESPACES[namespace]
    ref = _run(make_variant("hacil"), calls, np.asarray, predict_after)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(make_variant("hacil"), calls, convert, predict_after)
        scores = est.decision_function(convert(X))
    forms = [(s.precision is None, s.inverse is None) for s in est._snapshot.components]
    assert forms == [(s.precision is None, s.inverse is None) for s in ref._snapshot.components]
    assert forms == [(True, False)]
    assert _max_weight_difference(est, ref) <= PARITY_RTOL
    assert _relative(scores, ref.decision_function(X)) <= PARITY_RTOL


@pytest.mark.parametrize("kind", list(NAMESPACES))
def test_coef_is_in_the_namespace_and_on_the_device_of_the_state(kind):
    calls, _ = _stream(seed=3)
    convert = NAMESPACES[kind]
    ref = _run(ACILClassifier(), calls, np.asarray)
    with sklearn.config_context(array_api_dispatch=True):
        est = _run(ACILClassifier(), calls, convert)
        coef, component_coef = est.coef_, est.component_coef_
    xp, _, where = get_namespace_and_device(convert(np.zeros(1)))
    for array in (coef, component_coef):
        assert get_namespace_and_device(array)[0] is xp and get_namespace_and_device(array)[2] == where
    assert _relative(coef, ref.coef_) < PARITY_RTOL
    assert _relative(component_coef, ref.component_coef_) < PARITY_RTOL
