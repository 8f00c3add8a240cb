"""DualLoRA on 1-D features: SVD bases, projected orthogonal adapter, dynamic memory."""

from functools import partial

import numpy as np
import pytest
import torch

from baselines import DualLoRAClassifier
from baselines.duallora import (
    DualLoRALinear,
    energy_basis,
    extend_basis,
    project_out,
)

from _check_instances import DUALLORA_SMALL
from _streams import (
    blobs,
    check_learns_at_any_input_scale,
    check_pickle_mid_stream_continues_identically,
    check_seeded_runs_are_identical,
)


small = partial(DualLoRAClassifier, **DUALLORA_SMALL)


stream = partial(blobs, n_classes=8, n_features=24, scale=2.0, noise=0.5)


def energy_share(X, basis):
    X = torch.as_tensor(X, dtype=torch.float64)
    return float(((X @ basis) ** 2).sum() / (X**2).sum())


def test_energy_basis_keeps_the_energy_with_the_fewest_directions():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 8)) @ rng.normal(size=(8, 20)) + 0.1 * rng.normal(size=(60, 20))
    basis = energy_basis(X, 0.95)
    assert energy_share(X, basis) >= 0.95
    assert energy_share(X, basis[:, :-1]) < 0.95
    torch.testing.assert_close(basis.T @ basis, torch.eye(basis.shape[1], dtype=torch.float64))
    # The same subspace as numpy's SVD.
    vt = np.linalg.svd(X, full_matrices=False)[2][: basis.shape[1]].T
    np.testing.assert_allclose(vt @ vt.T, (basis @ basis.T).numpy(), atol=1e-8)


def test_extend_basis_keeps_the_energy_of_each_new_task():
    rng = np.random.default_rng(1)
    first = rng.normal(size=(50, 6)) @ rng.normal(size=(6, 30))
    second = rng.normal(size=(50, 6)) @ rng.normal(size=(6, 30))
    phi = extend_basis(energy_basis(first), second)
    assert energy_share(first, phi) >= 0.95 and energy_share(second, phi) >= 0.95
    torch.testing.assert_close(phi.T @ phi, torch.eye(phi.shape[1], dtype=torch.float64))
    # Rows already kept add nothing.
    assert extend_basis(phi, first).shape == phi.shape


def test_project_out_removes_the_basis_component():
    rng = np.random.default_rng(2)
    phi = energy_basis(rng.normal(size=(5, 12)), 1.0)
    G = torch.as_tensor(rng.normal(size=(3, 12)))
    assert (project_out(G, phi) @ phi).abs().max() < 1e-12


def test_orthogonal_update_of_task_two_has_no_component_in_task_one_basis():
    X, y = stream()
    clf = small(max_epochs=10)
    clf.partial_fit(X[y < 4], y[y < 4], classes=np.arange(8))
    lora = clf.module_.lora
    phi_1 = clf.orthogonal_basis_.clone().float()
    merged_1 = lora.merged.clone()
    assert energy_share(X[y < 4], clf.orthogonal_basis_) >= 0.95
    assert 0 < phi_1.shape[1] < X.shape[1]
    clf.partial_fit(X[y >= 4], y[y >= 4])
    update = lora.merged - merged_1
    assert update.norm() > 1e-3
    assert (update @ phi_1).norm() <= 1e-6 * update.norm()
    # Every task's rows keep at least 95% of their energy in the grown basis...
    for rows in (y < 4, y >= 4):
        assert energy_share(X[rows], clf.orthogonal_basis_) >= 0.95
    # ...and in their own residual basis.
    for task, rows in enumerate((y < 4, y >= 4)):
        assert energy_share(X[rows], lora.task_basis(task).double()) >= 0.95


def test_base_weight_and_earlier_residual_adapters_are_frozen_after_task_one():
    X, y = stream()
    clf = small()
    clf.partial_fit(X[y < 4], y[y < 4])
    lora = clf.module_.lora
    frozen = [t.detach().clone() for t in (lora.weight, lora.bias, lora.res_B[0], lora.res_C[0])]
    clf.partial_fit(X[y >= 4], y[y >= 4])
    for before, now in zip(frozen, (lora.weight, lora.bias, lora.res_B[0], lora.res_C[0])):
        assert torch.equal(before, now)
    assert lora.n_tasks == 2 and not torch.equal(lora.res_B[1], torch.zeros_like(lora.res_B[1]))


def test_memory_weights_pick_the_task_whose_subspace_holds_the_input():
    torch.manual_seed(0)
    layer = DualLoRALinear(6, 3, rank=2, memory_temperature=50.0)
    layer.add_task(torch.eye(6)[:, :3])
    layer.add_task(torch.eye(6)[:, 3:])
    X = torch.zeros(2, 6)
    X[0, :3] = torch.tensor([1.0, 2.0, -1.0])
    X[1, 4] = 3.0
    w = layer.memory_weights(X)
    torch.testing.assert_close(w.sum(1), torch.ones(2))
    assert w[0, 0] > 0.99 and w[1, 1] > 0.99


def test_inference_is_the_memory_weighted_residual_with_calibrated_logits():
    X, y = stream()
    clf = small()
    for task in range(2):
        rows = (y >= 4 * task) & (y < 4 * (task + 1))
        clf.partial_fit(X[rows], y[rows], classes=np.arange(8))
    net = clf.module_.eval()
    lora = net.lora
    # The layer sees the inputs divided by input_scale_ (scale_inputs=True by default).
    Xt = torch.as_tensor(X / clf.input_scale_, dtype=torch.float32)
    with torch.no_grad():
        w = lora.memory_weights(Xt)
        h = Xt @ (lora.weight + lora.merged + lora.orth_B @ lora.orth_A).T + lora.bias
        for t in range(2):
            h = h + w[:, t : t + 1] * (
                (Xt @ lora.task_basis(t)) @ lora.res_C[t].T @ lora.res_B[t].T
            )
        logits = net.head(torch.relu(h))
        calibrated = logits + torch.log(w).repeat_interleave(4, dim=1)
    expected = torch.softmax(calibrated, dim=1).numpy()
    np.testing.assert_allclose(clf.predict_proba(X), expected, rtol=1e-4, atol=1e-6)
    plain = clf.set_params(calibration=0.0).predict_proba(X)
    np.testing.assert_allclose(plain, torch.softmax(logits, dim=1).numpy(), rtol=1e-4, atol=1e-6)


def test_new_label_between_known_ones_keeps_task_classes():
    X, y = stream(n_classes=3)
    labels = np.array([10, 30, 20])[y]
    clf = small()
    clf.partial_fit(X[labels != 20], labels[labels != 20])
    clf.partial_fit(X[labels == 20], labels[labels == 20])
    np.testing.assert_array_equal(clf.classes_, [10, 20, 30])
    np.testing.assert_array_equal(clf.task_class_masks_[0], [True, False, True])
    np.testing.assert_array_equal(clf.task_class_masks_[1], [False, True, False])
    assert set(clf.predict(X)) <= {10, 20, 30}


def test_seeded_runs_are_identical():
    X, y = stream()
    check_seeded_runs_are_identical(small, X, y, [y < 4, y >= 4])


@pytest.mark.parametrize("energy", [0.5, 0.95, 1.0])
def test_basis_energy_threshold(energy):
    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 10))
    assert energy_share(X, energy_basis(X, energy)) >= energy - 1e-12


def test_pickle_mid_stream_continues_identically():
    X, y = stream()
    check_pickle_mid_stream_continues_identically(
        small, X, y, y < 4, [y >= 4], classes=np.arange(8)
    )


def test_input_scaling_lets_the_defaults_learn_at_any_input_scale():
    X, y = stream()
    check_learns_at_any_input_scale(small, X, y, min_score=0.8)
