"""Tests of the neural D-DA adapter (style truncation)."""

import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.decomposition import PCA
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.model_selection import cross_val_score

torch = pytest.importorskip("torch")

from sklearn_acil.alignment._neural_adapter import (  # noqa: E402
    DisentangledDomainAdapter,
    _initial_parameters,
    _reference_statistics,
    _reference_terms,
    _style_truncated,
)

from _check_instances import DDA_SMALL as SMALL  # noqa: E402


def _shifted_sessions(seed=0, n_features=64, n_content=12, rows_per_class=60):
    """Ten classes on a 12-d content subspace; session B adds an offset and gains.

    Task 1 = classes 0-4 in session A, task 2 = classes 5-9 in session B. The
    evaluation rows hold every class in both sessions, so the domain gap is
    measured on the same classes.
    """
    rng = np.random.default_rng(seed)
    basis = np.linalg.qr(rng.normal(size=(n_features, n_content)))[0].T
    centres = 3.0 * rng.normal(size=(10, n_content)) @ basis
    offset = rng.normal(size=n_features)
    offset *= 3.0 / np.linalg.norm(offset)
    gains = 1.0 + 0.3 * rng.normal(size=n_features)

    def session(y, shifted):
        X = centres[y] + 0.5 * rng.normal(size=(len(y), n_features))
        return X * gains + offset if shifted else X

    y1 = np.repeat(np.arange(5), rows_per_class)
    y2 = np.repeat(np.arange(5, 10), rows_per_class)
    y_eval = np.repeat(np.arange(10), 40)
    return (
        [(session(y1, False), y1), (session(y2, True), y2)],
        (session(y_eval, False), session(y_eval, True), y_eval),
    )


def _domain_accuracy(A, B):
    """Cross-validated accuracy of a linear classifier telling session A from B."""
    X = np.vstack([A, B])
    domain = np.r_[np.zeros(len(A)), np.ones(len(B))]
    return cross_val_score(LinearDiscriminantAnalysis(), X, domain, cv=5).mean()


def _probe_accuracy(X, y):
    """Cross-validated accuracy of a linear probe on the class labels."""
    return cross_val_score(LinearDiscriminantAnalysis(), X, y, cv=5).mean()


def measure_domain_gap(max_epochs=200, seed=0):
    """Domain gap and probe accuracy before and after style truncation."""
    tasks, (X_a, X_b, y_eval) = _shifted_sessions(seed)
    adapter = DisentangledDomainAdapter(
        bottleneck=16, style_dim=8, max_epochs=max_epochs, random_state=0, inference="batch"
    )
    for X, _ in tasks:
        adapter.partial_fit(X)
    A, B = adapter.transform(X_a), adapter.transform(X_b)
    labels = np.r_[y_eval, y_eval]
    return {
        "domain_accuracy_before": _domain_accuracy(X_a, X_b),
        "domain_accuracy_after": _domain_accuracy(A, B),
        "mean_distance_before": float(np.linalg.norm(X_a.mean(0) - X_b.mean(0))),
        "mean_distance_after": float(np.linalg.norm(A.mean(0) - B.mean(0))),
        "probe_accuracy_before": _probe_accuracy(np.vstack([X_a, X_b]), labels),
        "probe_accuracy_after": _probe_accuracy(np.vstack([A, B]), labels),
    }


def test_style_truncation_reduces_domain_gap_and_keeps_classes():
    result = measure_domain_gap()
    assert result["domain_accuracy_before"] > 0.95
    # Chance is 0.5: the sessions become much harder to tell apart...
    assert result["domain_accuracy_after"] < 0.7
    assert result["mean_distance_after"] < 0.7 * result["mean_distance_before"]
    # ...while the classes stay linearly separable.
    assert result["probe_accuracy_after"] > 0.95


def test_import_without_torch():
    # A finder that refuses torch stands in for a machine without it.
    code = (
        "import sys\n"
        "class NoTorch:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] == 'torch':\n"
        "            raise ImportError('torch is not installed')\n"
        "sys.meta_path.insert(0, NoTorch())\n"
        "import sklearn_acil\n"
        "from sklearn_acil import DisentangledDomainAdapter\n"
        "DisentangledDomainAdapter().get_params()\n"
        "assert 'torch' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_first_call_is_identity_and_dtype_is_kept(dtype):
    tasks, (X_a, X_b, _) = _shifted_sessions()
    adapter = DisentangledDomainAdapter(**SMALL)
    X = tasks[0][0].astype(dtype)
    out = adapter.partial_fit_transform(X)
    assert_array_equal(out, X)
    assert out.dtype == dtype
    later = adapter.partial_fit_transform(tasks[1][0].astype(dtype))
    assert later.dtype == dtype
    assert not np.allclose(later, tasks[1][0])
    assert_array_equal(adapter.transform(X_b.astype(dtype)), X_b.astype(dtype))


def test_batch_inference_is_the_style_truncated_decoder():
    tasks, (_, X_b, _) = _shifted_sessions()
    adapter = DisentangledDomainAdapter(inference="batch", **SMALL)
    for X, _ in tasks:
        adapter.partial_fit(X)
    expected = _style_truncated(X_b, adapter._params())
    assert_allclose(adapter.transform(X_b), expected)
    # The training output of a later call is the same map on the call's rows.
    again = DisentangledDomainAdapter(**SMALL)
    again.partial_fit(tasks[0][0])
    assert_allclose(again.partial_fit_transform(tasks[1][0]), adapter.transform(tasks[1][0]))


def test_identity_term_from_moments_equals_the_mean_over_task1_rows():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(50, 6)) @ rng.normal(size=(6, 6)) + rng.normal(size=6)
    mean, factor, directions = _reference_statistics(X)
    params = _initial_parameters(mean, directions, 3, 2, np.random.default_rng(0))
    params = {k: v + 0.1 * rng.normal(size=v.shape) for k, v in params.items()}
    tensors = {k: torch.tensor(v, dtype=torch.float64) for k, v in params.items()}
    identity, static_mean, static_var = _reference_terms(
        tensors, torch.tensor(mean), torch.tensor(factor)
    )
    by_rows = np.mean((_style_truncated(X, params) - X) ** 2)
    assert_allclose(identity.item(), by_rows, rtol=1e-10)
    codes = X @ params["static_weight"].T + params["static_bias"]
    assert_allclose(static_mean.numpy(), codes.mean(axis=0), rtol=1e-10)
    assert_allclose(static_var.numpy(), codes.var(axis=0), rtol=1e-10)


def test_initial_static_path_is_the_task1_pca_projector():
    X = np.random.default_rng(4).normal(size=(80, 10)) * np.arange(1, 11)
    mean, _, directions = _reference_statistics(X)
    params = _initial_parameters(mean, directions, 4, 2, np.random.default_rng(0))
    static = params["static_weight"].astype(np.float64)
    assert_allclose(static @ static.T, np.eye(4), atol=1e-6)
    pca = PCA(4).fit(X)
    assert_allclose(
        _style_truncated(X, params), pca.inverse_transform(pca.transform(X)), atol=1e-4
    )


def test_deterministic_under_random_state():
    tasks, _ = _shifted_sessions()

    def run(seed):
        adapter = DisentangledDomainAdapter(
            bottleneck=8, style_dim=4, max_epochs=5, random_state=seed
        )
        for X, _ in tasks:
            adapter.partial_fit(X)
        return adapter._params()

    first, second, other = run(0), run(0), run(1)
    for name in first:
        assert_array_equal(first[name], second[name])
    assert not np.array_equal(first["style_weight"], other["style_weight"])


def test_training_records_losses_per_call():
    tasks, _ = _shifted_sessions()
    adapter = DisentangledDomainAdapter(bottleneck=16, style_dim=8, max_epochs=20, random_state=0)
    for X, _ in tasks:
        adapter.partial_fit(X)
    assert adapter.n_calls_ == 2
    assert len(adapter.training_losses_) == 2
    assert set(adapter.training_losses_[0]) == {"reconstruction", "disentanglement", "identity"}


def test_failed_call_leaves_state_unchanged():
    tasks, _ = _shifted_sessions()
    adapter = DisentangledDomainAdapter(**SMALL).fit(tasks[0][0])
    before = {k: np.copy(v) if isinstance(v, np.ndarray) else v for k, v in vars(adapter).items()}
    bad = tasks[1][0].copy()
    bad[3, 3] = np.inf
    with pytest.raises(ValueError, match="infinity"):
        adapter.partial_fit(bad)
    with pytest.raises(ValueError, match="features"):
        adapter.partial_fit(tasks[1][0][:, :5])
    assert vars(adapter).keys() == before.keys()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            assert_array_equal(vars(adapter)[key], value)
        else:
            assert vars(adapter)[key] == value


def test_pickle_mid_stream_continues_identically():
    import pickle

    tasks, (_, X_b, _) = _shifted_sessions()
    adapter = DisentangledDomainAdapter(inference="batch", **SMALL).fit(tasks[0][0])
    copy = pickle.loads(pickle.dumps(adapter))
    assert_array_equal(
        adapter.partial_fit_transform(tasks[1][0]), copy.partial_fit_transform(tasks[1][0])
    )
    assert_array_equal(adapter.transform(X_b), copy.transform(X_b))


class _InjectedFault(RuntimeError):
    pass


def _adam_failing_at_step(monkeypatch, exception, step=2):
    """Make the adapter's Adam raise ``exception`` at its ``step``-th step."""
    calls = {"n": 0}

    class FailingAdam(torch.optim.Adam):
        def step(self, *args, **kwargs):
            calls["n"] += 1
            if calls["n"] == step:
                raise exception
            return super().step(*args, **kwargs)

    monkeypatch.setattr(torch.optim, "Adam", FailingAdam)
    return calls


def _state_hash(adapter):
    import joblib

    return joblib.hash({k: v for k, v in vars(adapter).items() if k.endswith("_")})


# Batches of 100 rows: the second call's 300 rows give 3 Adam steps an epoch.
FAULT_PARAMS = dict(SMALL, batch_size=100)


@pytest.mark.parametrize("fault", [_InjectedFault("boom"), KeyboardInterrupt()], ids=repr)
def test_fault_at_second_batch_changes_nothing_and_stream_continues(monkeypatch, fault):
    tasks, (_, X_b, _) = _shifted_sessions()
    adapter = DisentangledDomainAdapter(inference="batch", **FAULT_PARAMS).fit(tasks[0][0])
    before = _state_hash(adapter)
    with monkeypatch.context() as patch:
        calls = _adam_failing_at_step(patch, fault)
        with pytest.raises(type(fault)):
            adapter.partial_fit(tasks[1][0])
    assert calls["n"] == 2
    assert _state_hash(adapter) == before
    out = adapter.partial_fit_transform(tasks[1][0])
    reference = DisentangledDomainAdapter(inference="batch", **FAULT_PARAMS).fit(tasks[0][0])
    assert_array_equal(out, reference.partial_fit_transform(tasks[1][0]))
    assert _state_hash(adapter) == _state_hash(reference)
    assert_array_equal(adapter.transform(X_b), reference.transform(X_b))


@pytest.mark.parametrize("fault", [_InjectedFault("boom"), KeyboardInterrupt()], ids=repr)
def test_fault_in_first_call_leaves_adapter_unfitted(monkeypatch, fault):
    tasks, _ = _shifted_sessions()
    adapter = DisentangledDomainAdapter(**FAULT_PARAMS)
    with monkeypatch.context() as patch:
        _adam_failing_at_step(patch, fault)
        with pytest.raises(type(fault)):
            adapter.partial_fit(tasks[0][0])
    assert not [k for k in vars(adapter) if k.endswith("_")]


@pytest.mark.parametrize("scale", [1e6, 1e20])
def test_training_is_scale_equivariant_and_finite(scale):
    tasks, (_, X_b, _) = _shifted_sessions()
    params = dict(SMALL, inference="batch", max_epochs=10)
    unit = DisentangledDomainAdapter(**params).fit(tasks[0][0])
    large = DisentangledDomainAdapter(**params).fit(tasks[0][0] * scale)
    expected = unit.partial_fit_transform(tasks[1][0])
    out = large.partial_fit_transform(tasks[1][0] * scale)
    assert np.isfinite(out).all()
    # Training runs in task-1 standardized units: the units of X do not matter.
    assert_allclose(out / scale, expected, atol=1e-4 * np.abs(expected).max())
    assert_allclose(large.transform(X_b * scale) / scale, unit.transform(X_b), atol=1e-3)


def test_non_finite_loss_raises_and_changes_nothing():
    tasks, _ = _shifted_sessions()
    adapter = DisentangledDomainAdapter(**SMALL).fit(tasks[0][0])
    before = _state_hash(adapter)
    # One row 1e30 times task 1's spread: its squared error overflows float32.
    outlier = tasks[1][0].copy()
    outlier[0] = 1e30
    with pytest.raises(FloatingPointError, match="input scale"):
        adapter.partial_fit(outlier)
    assert _state_hash(adapter) == before
