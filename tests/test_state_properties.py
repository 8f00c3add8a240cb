"""Properties of the fitted snapshot (:mod:`sklearn_acil._state`) that its users rely on."""

import numpy as np
import pytest
from sklearn.random_projection import GaussianRandomProjection

from sklearn_acil import AnalyticClassifier, _rls, _state, _unlearning


def test_read_only_keeps_only_a_frozen_c_ordered_array_of_its_own():
    frozen = np.arange(6.0)
    frozen.setflags(write=False)
    assert _state._read_only(frozen) is frozen
    for array in (
        np.arange(6.0),  # writeable
        np.arange(12.0).reshape(3, 4)[:, ::2],  # not contiguous
        np.asfortranarray(np.arange(6.0).reshape(2, 3)),  # Fortran-ordered
        frozen[1:],  # a view of another array's memory
    ):
        if array.base is not None:
            array.setflags(write=False)
        result = _state._read_only(array)
        assert result is not array and not np.shares_memory(result, array)
        assert not result.flags.writeable and result.flags.c_contiguous and result.base is None
        np.testing.assert_array_equal(result, array)


def _stream(seed, n_rows=120, n_features=8, n_classes=6):
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(n_classes, n_features))
    y = rng.integers(0, n_classes, size=n_rows)
    return centers[y] + 0.7 * rng.normal(size=(n_rows, n_features)), y


def test_snapshot_arrays_are_read_only_copies_of_their_inputs():
    classes, learned = np.arange(3), np.array([True, False, True])
    class_mass, centers = np.ones((1, 3)), np.zeros((1, 4))
    records = (np.ones((2, 1 + _unlearning.FINGERPRINT_SIZE)),)
    state = _state.AnalyticState(
        classes, learned, (_rls.initial_state(4, 3, 0.1, "cholesky"),), class_mass, None, centers,
        n_calls=2, reg=0.1, call_records=records,
    )
    given = {"classes": classes, "learned_mask": learned, "class_mass": class_mass, "centers": centers}
    for name, array in given.items():
        kept = getattr(state, name)
        assert not kept.flags.writeable, name
        assert not np.shares_memory(kept, array), name
        np.testing.assert_array_equal(kept, array)
    assert not state.call_records[0].flags.writeable and not np.shares_memory(state.call_records[0], records[0])
    assert all(not a.flags.writeable for a in state.components[0].arrays())
    # What the caller does with its arrays afterwards does not reach the snapshot.
    learned[:] = False
    class_mass[:] = 7.0
    assert state.learned_mask.tolist() == [True, False, True] and np.all(state.class_mass == 1.0)


def test_a_snapshot_freezes_the_mirrors_its_components_already_made():
    # Triangles only, as the numpy updates leave them; the full matrices mirrored
    # before the snapshot is made must be frozen with the rest.
    lower = np.tril(np.arange(16.0).reshape(4, 4)) + 10 * np.eye(4)
    component = _rls.RLSState(None, None, np.zeros((4, 3)), precision_lower=lower, inverse_lower=lower.copy())
    mirrors = component.precision, component.inverse
    assert all(mirror.flags.writeable for mirror in mirrors)
    state = _state.AnalyticState(
        np.arange(3), np.ones(3, dtype=bool), [component], np.ones((1, 3)), None, np.zeros((1, 4)),
        n_calls=1, reg=0.1, call_records=(),
    )
    assert isinstance(state.components, tuple)
    assert state.components[0] is component
    assert not any(mirror.flags.writeable for mirror in mirrors)
    assert all(not a.flags.writeable for a in component.arrays())


def test_a_fitted_snapshot_is_frozen():
    X, y = _stream(0)
    est = AnalyticClassifier(gmm_scaling=True).fit(X, y)
    snapshot = est._snapshot
    for array in (snapshot.classes, snapshot.learned_mask, snapshot.class_mass, snapshot.centers,
                  *snapshot.call_records, *snapshot.components[0].arrays()):
        assert not array.flags.writeable


def test_a_state_with_no_calls_has_no_call_record():
    state = _state.AnalyticState.initial(np.arange(3), None, np.zeros((1, 4)), reg=0.1, solver="auto")
    assert state.n_calls == 0 and state.call_records == ()
    assert state.call_etas.shape == (0,)
    assert state.call_fingerprints.shape == (0, _unlearning.FINGERPRINT_SIZE)
    component = state.components[0]
    assert component.has_precision and component.has_inverse  # "auto" starts with both, free here
    np.testing.assert_array_equal(state.class_counts, np.zeros(3))
    assert state.learned_mask.dtype == bool and state.learned_mask.shape == (3,) and not state.learned_mask.any()
    # Feature statistics only when asked for, and then the sums over no row.
    assert state.feature_gram is None and state.feature_class_sums is None
    kept = _state.AnalyticState.initial(np.arange(3), None, np.zeros((2, 4)), reg=0.1, solver="auto", keep_features=True)
    np.testing.assert_array_equal(kept.feature_gram, np.zeros((4, 4)))
    np.testing.assert_array_equal(kept.feature_class_sums, np.zeros((4, 3)))


def test_mixture_class_shares_sum_to_one_for_fractional_masses():
    # Column norms: expert 1 (5, 0), expert 2 (2, 0); class 0 masses 0.2 and 0.6, so its
    # shares are 0.25 and 0.75 and its norm 0.25 * 5 + 0.75 * 2 = 2.75. Class 1 has no
    # mass (never learned): a zero norm, scale 1.
    weights = [np.array([[3.0, 0.0], [4.0, 0.0]]), np.array([[0.0, 0.0], [2.0, 0.0]])]
    class_mass = np.array([[0.2, 0.0], [0.6, 0.0]])
    kept, scale = _state._logit_weights(weights, class_mass)
    assert kept[0] is weights[0] and kept[1] is weights[1]
    np.testing.assert_allclose(scale, [1 / 2.75, 1.0], rtol=1e-15)
    # One expert: its own column norms (Eq. 17).
    _, scale = _state._logit_weights(weights[:1], class_mass[:1])
    np.testing.assert_allclose(scale, [0.2, 1.0], rtol=1e-15)


@pytest.mark.parametrize("solver, stored", [("cholesky", "precision"), ("auto", "precision"), ("woodbury", "inverse")])
def test_merge_keeps_the_fitted_projection_and_the_solvers_form(solver, stored):
    X, y = _stream(1, n_features=10)

    def make():
        return AnalyticClassifier(solver=solver, projection=GaussianRandomProjection(5, random_state=0))

    left, right, whole = make(), make(), make()
    left.partial_fit(X[y < 3], y[y < 3], classes=np.arange(6))
    right.partial_fit(X[y >= 3], y[y >= 3], classes=np.arange(6))
    for rows in (y < 3, y >= 3):
        whole.partial_fit(X[rows], y[rows], classes=np.arange(6))
    projection = left._snapshot.projection
    left.merge(right)
    assert left._snapshot.projection is projection
    component = left._snapshot.components[0]
    assert (component.has_precision, component.has_inverse) == (stored == "precision", stored == "inverse")
    np.testing.assert_allclose(left.decision_function(X), whole.decision_function(X), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(left._snapshot.call_etas, whole._snapshot.call_etas)
    assert left.n_calls_ == 2


def test_the_initial_snapshot_is_on_the_device_of_the_partition():
    torch = pytest.importorskip("torch")
    import sklearn

    with sklearn.config_context(array_api_dispatch=True):
        centers = torch.zeros((2, 4), dtype=torch.float64, device="meta")
        state = _state.AnalyticState.initial(
            np.arange(3), None, centers, reg=0.1, solver="cholesky", keep_features=True
        )
    assert state.class_mass.device.type == "meta" and tuple(state.class_mass.shape) == (2, 3)
    assert all(c.precision.device.type == "meta" and c.cross.device.type == "meta" for c in state.components)
    assert all(not c.has_inverse for c in state.components)
    # The sums are float64 whatever torch's default dtype (float32): exact sums, as numpy's.
    for array, shape in [(state.class_mass, (2, 3)), (state.feature_gram, (4, 4)), (state.feature_class_sums, (4, 3))]:
        assert array.device.type == "meta" and array.dtype == torch.float64 and tuple(array.shape) == shape


def test_predictive_variance_defaults_to_the_states_reg():
    # One call of rows X: R = reg I + X^T X; the variance of z is z^T R^{-1} z.
    X = np.random.default_rng(2).normal(size=(10, 4))
    est = AnalyticClassifier(solver="cholesky", reg=0.3).fit(X, np.arange(10) % 2)
    snapshot = est._snapshot
    student = X[:3] / np.linalg.norm(X[:3], axis=1, keepdims=True)
    gamma = np.ones((3, 1))
    rows = X / np.linalg.norm(X, axis=1, keepdims=True)
    precision = 0.3 * np.eye(4) + rows.T @ rows
    expected = np.einsum("ij,ij->i", student, np.linalg.solve(precision, student.T).T)
    np.testing.assert_allclose(snapshot.predictive_variance(student, gamma), expected, rtol=1e-10)
    np.testing.assert_allclose(snapshot.predictive_variance(student, gamma, reg=0.3), expected, rtol=1e-10)


def test_logit_weights_default_to_the_states_reg():
    X, y = _stream(3)
    snapshot = AnalyticClassifier(reg=0.2).fit(X, y)._snapshot
    weights, scale = snapshot.logit_weights()
    weights_at_reg, scale_at_reg = snapshot.logit_weights(0.2)
    np.testing.assert_array_equal(scale, scale_at_reg)
    assert all(np.array_equal(a, b) for a, b in zip(weights, weights_at_reg))
