"""DualLoRA (Chen et al., "Replay-Free Continual Low-Rank Adaptation with Dynamic
Memory"), adapted to 1-D feature vectors.

No official code is public. This module is built from the paper's appendix (a
``DualLoRALinear`` on the 1-D embedding, SVD bases at cumulative energy 0.95,
gradients projected as ``g - Phi Phi^T g``, a dynamic memory weighting the residual
features by descriptor similarity, logit calibration at inference) and from the
DualLoRA paper's description (an orthogonal adapter updated in the orthogonal
complement of earlier tasks' input subspace, a residual adapter updated in the span
of task-specific bases without interaction across tasks, task identity predicted
with a confidence that calibrates the outputs). The basis computations are the
module-level functions below.
"""

import math
import numbers

import torch
from sklearn.utils._param_validation import Interval
from torch import nn

from ._base import BaseContinualClassifier
from ._streaming import grow_rows

__all__ = [
    "DualLoRAClassifier",
    "DualLoRALinear",
    "DualLoRANet",
    "energy_basis",
    "extend_basis",
    "project_out",
]


def _leading_directions(G, target):
    """Top eigenvectors of the Gram matrix ``G`` whose eigenvalues sum to ``target``.

    The eigenvalues of ``X^T X`` are the squared singular values of ``X`` and its
    eigenvectors the right singular vectors: an eigendecomposition of the d x d Gram
    matrix gives the SVD basis at a fraction of the cost of an SVD of the n x d
    matrix, and respects torch's thread setting.
    """
    values, vectors = torch.linalg.eigh(G)
    values, vectors = values.flip(0).clamp_min(0.0), vectors.flip(1)
    cumulative = torch.cumsum(values, 0)
    # The (1 - 1e-12) absorbs rounding when the target is the whole energy.
    k = int(torch.searchsorted(cumulative, torch.tensor([target * (1.0 - 1e-12)]))[0]) + 1
    return vectors[:, : min(k, len(values))]


def energy_basis(X, energy=0.95):
    """Leading right singular vectors of ``X`` keeping a share ``energy`` of it.

    ``X = U S V^T``; the basis is the first ``k`` columns of ``V`` with ``k`` the
    smallest number such that ``sum_{i<k} s_i^2 >= energy * sum_i s_i^2``.

    Parameters
    ----------
    X : torch.Tensor or ndarray of shape (n_samples, n_features)
    energy : float, default=0.95

    Returns
    -------
    basis : torch.Tensor of shape (n_features, k), float64, orthonormal columns
    """
    X = torch.as_tensor(X, dtype=torch.float64)
    total = (X**2).sum()
    if total == 0.0:
        return X.new_zeros((X.shape[1], 0))
    return _leading_directions(X.T @ X, energy * float(total))


def extend_basis(basis, X, energy=0.95):
    """Grow an orthonormal basis so that it keeps ``energy`` of the rows of ``X``.

    As in gradient projection memory: the part of ``X`` outside ``span(basis)`` is
    decomposed and its leading directions are appended until
    ``||X Phi||_F^2 >= energy * ||X||_F^2``.

    Parameters
    ----------
    basis : torch.Tensor of shape (n_features, k)
    X : torch.Tensor or ndarray of shape (n_samples, n_features)
    energy : float, default=0.95

    Returns
    -------
    basis : torch.Tensor of shape (n_features, k + k_new), float64
    """
    basis = torch.as_tensor(basis, dtype=torch.float64)
    X = torch.as_tensor(X, dtype=torch.float64)
    total = float((X**2).sum())
    inside = X @ basis
    kept = float((inside**2).sum())
    if total == 0.0 or kept >= energy * total:
        return basis
    residual = X - inside @ basis.T
    new = _leading_directions(residual.T @ residual, energy * total - kept)
    # Re-orthogonalize against the old basis: the residual's directions are
    # orthogonal to it only up to rounding.
    new, _ = torch.linalg.qr(new - basis @ (basis.T @ new))
    return torch.cat([basis, new], dim=1)


def project_out(G, basis):
    """``G - G Phi Phi^T``: the rows of ``G`` without their component in ``span(Phi)``."""
    if basis.shape[1] == 0:
        return G
    return G - (G @ basis) @ basis.T


class DualLoRALinear(nn.Module):
    """Linear layer with an orthogonal and a residual low-rank adapter.

    ``y = (W0 + M + B_o A_o) x + b + sum_t w_t(x) B_t C_t Psi_t^T x``:

    - ``W0, b``: the base weight. It is trained on the first task only (it plays
      the pre-trained weight of the ViT in the DualLoRA paper, which a 1-D feature
      layer does not have) and frozen afterwards.
    - orthogonal adapter ``B_o A_o`` (rank ``rank``): the rows of ``A_o`` live in
      the orthogonal complement of ``Phi`` (earlier tasks' input bases) and its
      gradient is projected as ``g - g Phi Phi^T``, so ``B_o A_o x = 0`` for every
      ``x`` in ``span(Phi)``. At the end of a task it is merged into the buffer
      ``M`` and restarted (``B_o = 0``, ``A_o`` random in the complement).
    - residual adapters ``B_t C_t Psi_t^T`` (rank ``rank``), one per task, in the
      span of the task's own basis ``Psi_t``; trained only during task ``t``.
    - dynamic memory ``w_t(x)``: softmax over tasks of
      ``memory_temperature * ||Psi_t^T x||^2 / ||x||^2``, the share of ``x``'s
      energy in task ``t``'s subspace; during training the current task's residual
      adapter alone is used, with weight 1.

    Parameters
    ----------
    in_features, out_features : int
    rank : int
    memory_temperature : float
    """

    def __init__(self, in_features, out_features, rank=8, memory_temperature=50.0):
        super().__init__()
        self.rank = rank
        self.memory_temperature = memory_temperature
        base = nn.Linear(in_features, out_features)
        self.weight = nn.Parameter(base.weight.detach().clone())
        self.bias = nn.Parameter(base.bias.detach().clone())
        self.orth_A = nn.Parameter(torch.randn(rank, in_features) / math.sqrt(in_features))
        self.orth_B = nn.Parameter(torch.zeros(out_features, rank))
        self.register_buffer("merged", torch.zeros(out_features, in_features))
        self.register_buffer("basis", torch.zeros(in_features, 0))
        self.res_B = nn.ParameterList()
        self.res_C = nn.ParameterList()
        self.training_task = None

    @property
    def n_tasks(self):
        return len(self.res_B)

    def task_basis(self, task):
        """Basis ``Psi_task`` (in_features x k) of a task's residual adapter."""
        return getattr(self, f"res_basis_{task}")

    def add_task(self, task_basis):
        """Open a residual adapter in the span of ``task_basis`` (in_features x k)."""
        task_basis = torch.as_tensor(task_basis, dtype=self.weight.dtype)
        k = task_basis.shape[1]
        self.register_buffer(f"res_basis_{self.n_tasks}", task_basis)
        self.res_C.append(nn.Parameter(torch.randn(self.rank, k) / math.sqrt(max(k, 1))))
        self.res_B.append(nn.Parameter(torch.zeros(self.weight.shape[0], self.rank)))
        self.training_task = self.n_tasks - 1
        return self.training_task

    def end_task(self, orthogonal_basis):
        """Merge the orthogonal adapter, store the grown ``Phi``, restart the adapter."""
        with torch.no_grad():
            self.merged += self.orth_B @ self.orth_A
            self.basis = torch.as_tensor(orthogonal_basis, dtype=self.weight.dtype)
            self.orth_B.zero_()
            self.orth_A.copy_(torch.randn_like(self.orth_A) / math.sqrt(self.orth_A.shape[1]))
            self.project_orthogonal_adapter()
        self.training_task = None

    def project_orthogonal_adapter(self):
        """Keep the rows of ``A_o`` in the complement of ``Phi`` (``A - A Phi Phi^T``)."""
        with torch.no_grad():
            self.orth_A.copy_(project_out(self.orth_A, self.basis))

    def project_orthogonal_gradient(self):
        """Project ``A_o``'s gradient as ``g - g Phi Phi^T``."""
        if self.orth_A.grad is not None:
            self.orth_A.grad.copy_(project_out(self.orth_A.grad, self.basis))

    def _task_projections(self, X):
        """``[Psi_t^T x for every task]`` from one product with all bases side by side."""
        bases = [self.task_basis(t) for t in range(self.n_tasks)]
        return torch.split(X @ torch.cat(bases, dim=1), [b.shape[1] for b in bases], dim=1)

    def _memory_weights(self, X, projections):
        sq = (X**2).sum(1, keepdim=True).clamp_min(1e-12)
        share = torch.cat([(p**2).sum(1, keepdim=True) for p in projections], 1) / sq
        return torch.softmax(self.memory_temperature * share, dim=1)

    def memory_weights(self, X):
        """Dynamic-memory weights ``w_t(x)`` (B x n_tasks), rows summing to 1."""
        return self._memory_weights(X, self._task_projections(X))

    def _residual(self, projection, task):
        return (projection @ self.res_C[task].T) @ self.res_B[task].T

    def forward_with_memory(self, X):
        """Layer output and the memory weights (None while a task trains)."""
        out = X @ (self.weight + self.merged + self.orth_B @ self.orth_A).T + self.bias
        if self.training_task is not None:
            projection = X @ self.task_basis(self.training_task)
            return out + self._residual(projection, self.training_task), None
        if not self.n_tasks:
            return out, None
        projections = self._task_projections(X)
        w = self._memory_weights(X, projections)
        for t, projection in enumerate(projections):
            out = out + w[:, t : t + 1] * self._residual(projection, t)
        return out, w

    def forward(self, X):
        return self.forward_with_memory(X)[0]


class DualLoRANet(nn.Module):
    """``DualLoRALinear`` feature layer, ReLU, dropout, linear head.

    Parameters
    ----------
    n_features, n_classes, hidden_units, rank : int
    memory_temperature, dropout : float
    """

    def __init__(
        self, n_features, n_classes, hidden_units=256, rank=8, memory_temperature=50.0, dropout=0.0
    ):
        super().__init__()
        self.lora = DualLoRALinear(n_features, hidden_units, rank, memory_temperature)
        self.dropout = nn.Dropout(dropout)
        self.head = nn.Linear(hidden_units, n_classes)

    def logits_and_memory(self, X):
        """Logits and the dynamic-memory weights of the feature layer."""
        h, w = self.lora.forward_with_memory(X)
        return self.head(self.dropout(torch.relu(h))), w

    def forward(self, X):
        return self.logits_and_memory(X)[0]


class DualLoRAClassifier(BaseContinualClassifier):
    """DualLoRA on 1-D features: orthogonal and residual low-rank adapters.

    The network is a :class:`DualLoRALinear` layer ``D -> hidden_units``, ReLU and a
    linear head. For each task (``partial_fit`` call):

    1. ``begin_task``: the task-specific basis ``Psi_t`` is the SVD basis of the
       task's layer inputs at cumulative energy ``energy`` (:func:`energy_basis`); a
       residual adapter ``B_t C_t Psi_t^T`` is opened in its span. From the second
       task on, the base weight ``W0`` is frozen.
    2. Training: cross-entropy over the ``ce_scope`` classes; after every backward
       pass the orthogonal adapter's gradient is projected as ``g - g Phi Phi^T``
       onto the complement of the earlier tasks' bases ``Phi``. SGD keeps the update
       in that complement (so does SGD with momentum, ``optimizer__momentum``, a sum
       of projected gradients since the optimizer restarts at each task), which
       Adam's per-coordinate scaling would not; after each step ``A_o`` is
       re-projected so that float32 rounding does not accumulate.
    3. ``end_task``: ``Phi`` grows to keep ``energy`` of the task's inputs
       (:func:`extend_basis`, as gradient projection memory does); the orthogonal
       adapter is merged and restarted.

    At inference the dynamic memory weights each task's residual adapter by the
    input's similarity to that task's basis,
    ``w_t(x) = softmax_t(memory_temperature ||Psi_t^T x||^2 / ||x||^2)``; these
    weights are also the predicted task identity with its confidence, and the logits
    are calibrated with them: ``z_c + calibration * log w_{t(c)}(x)``, ``t(c)`` the
    task that learned class ``c``.

    No official DualLoRA code is public; this is built from the paper's appendix
    and from the DualLoRA paper's description. Assumptions made where they are
    silent: the base weight, which in DualLoRA is a pre-trained ViT weight, is
    trained on the first task and then frozen; the orthogonal adapter is merged and
    restarted after each task (as InfLoRA does) so that its whole update of a later
    task lies in the complement of earlier bases; one residual adapter per task
    (no interaction across tasks), used alone, with weight 1, while its task
    trains; the bases come from the raw (uncentered) layer inputs, as gradient
    projection memory uses them; the memory similarity is the share of the input's
    energy in a task's subspace, turned into weights by a softmax; the logit
    calibration adds the log of the predicted task probability.

    Parameters
    ----------
    hidden_units : int, default=256
        Output width of the ``DualLoRALinear`` layer.
    rank : int, default=8
        Rank of the orthogonal and of each residual adapter.
    energy : float, default=0.95
        Cumulative energy kept by the SVD bases (the paper's ``eta``).
    memory_temperature : float, default=50.0
        Sharpness of the dynamic-memory softmax over tasks.
    calibration : float, default=1.0
        Weight of the log task probability added to the logits (0: no calibration).
    dropout : float, default=0.0
    scale_inputs : bool, default=True
        Divide every input by ``input_scale_``, the root mean square of the first
        call's rows, before the layer, the SVD bases and the memory see it. The SGD
        step on ``W0`` and the adapters grows with the input's scale: on raw inputs the
        defaults diverge to NaN once the features are about a thousand times larger
        than unit variance (measured on 32-d Gaussian blobs). Scaled, the estimator
        gives the same predictions whatever the units of ``X`` (the memory weights
        were already scale-free). False trains on the raw inputs.
    ce_scope : {"task", "seen"}, default="task"
    optimizer : torch optimizer class, default=torch.optim.SGD
    lr : float, default=0.01
        SGD's learning rate. Plain SGD on 1024-d rows of norm about 32 to 40 (the
        benchmark's descriptors, raw or normalized) diverges at 0.1; 0.01 leaves a
        wide margin.
    max_epochs : int, default=5
    batch_size : int, default=64
    **kwargs
        Other parameters of :class:`~baselines.BaseContinualClassifier` and skorch.

    Attributes
    ----------
    task_class_masks_ : list of ndarray of bool
        Classes learned in each task, over ``classes_``.
    orthogonal_basis_ : torch.Tensor of shape (n_features, k), float64
        ``Phi``, the orthonormal basis of all learned tasks' inputs (the layer keeps
        a float32 copy for the projections).
    module_ : DualLoRANet
        ``module_.lora`` holds ``W0``, the adapters, ``merged`` and ``basis`` (Phi).

    See Also
    --------
    baselines.BaseContinualClassifier : the task protocol.

    Notes
    -----
    The defaults (5 epochs of batches of 64, 256 hidden units, rank 8) are sized for
    the benchmark's 10 tasks of ~1,500 1024-d rows of ``make_lifelong_vpr()``
    (the tables page of the documentation gives their training time); each task adds two eigendecompositions of a 1024 x 1024 Gram
    matrix. Inference projects every row onto all task bases.

    References
    ----------
    H. Chen, J. Li, W. Zhuang, C. Chen, L. Lyu, "Replay-Free Continual Low-Rank
    Adaptation with Dynamic Memory" (DualLoRA), arXiv:2411.00623.

    Examples
    --------
    >>> import numpy as np
    >>> from baselines import DualLoRAClassifier
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(120, 8)); y = np.repeat([0, 1, 2, 3], 30); X[:, 0] += 3 * y
    >>> clf = DualLoRAClassifier(hidden_units=16, rank=2, random_state=0)
    >>> clf.partial_fit(X[y < 2], y[y < 2], classes=[0, 1, 2, 3]).n_tasks_
    1
    >>> clf.partial_fit(X[y >= 2], y[y >= 2]).predict(X[:3]).shape
    (3,)
    """

    _parameter_constraints = {
        **BaseContinualClassifier._parameter_constraints,
        "hidden_units": [Interval(numbers.Integral, 1, None, closed="left")],
        "rank": [Interval(numbers.Integral, 1, None, closed="left")],
        "energy": [Interval(numbers.Real, 0, 1, closed="right")],
        "memory_temperature": [Interval(numbers.Real, 0, None, closed="left")],
        "calibration": [Interval(numbers.Real, 0, None, closed="left")],
    }

    def __init__(
        self,
        *,
        hidden_units=256,
        rank=8,
        energy=0.95,
        memory_temperature=50.0,
        calibration=1.0,
        dropout=0.0,
        scale_inputs=True,
        ce_scope="task",
        optimizer=torch.optim.SGD,
        lr=0.01,
        max_epochs=5,
        batch_size=64,
        **kwargs,
    ):
        super().__init__(
            hidden_units=hidden_units,
            dropout=dropout,
            scale_inputs=scale_inputs,
            ce_scope=ce_scope,
            optimizer=optimizer,
            lr=lr,
            max_epochs=max_epochs,
            batch_size=batch_size,
            **kwargs,
        )
        self.rank = rank
        self.energy = energy
        self.memory_temperature = memory_temperature
        self.calibration = calibration

    def build_module(self, n_features, n_classes):
        return DualLoRANet(
            n_features,
            n_classes,
            hidden_units=self.hidden_units,
            rank=self.rank,
            memory_temperature=self.memory_temperature,
            dropout=self.dropout,
        )

    def remap_classes(self, position, n_classes):
        super().remap_classes(position, n_classes)
        self.task_class_masks_ = [
            grow_rows(mask, position, n_classes) for mask in self.task_class_masks_
        ]

    def begin_task(self, X, y):
        lora = self.module_.lora
        if self.n_tasks_ == 0:
            self.task_class_masks_ = []
            self.orthogonal_basis_ = X.new_zeros((X.shape[1], 0), dtype=torch.float64)
        else:
            lora.weight.requires_grad_(False)
            lora.bias.requires_grad_(False)
            for old in (*lora.res_B, *lora.res_C):
                old.requires_grad_(False)
        lora.add_task(energy_basis(X, self.energy))
        # The new residual adapter must reach the optimizer (the base built it before).
        self._initialize_optimizer()

    def end_task(self, X, y):
        lora = self.module_.lora
        self.orthogonal_basis_ = extend_basis(self.orthogonal_basis_, X, self.energy)
        lora.end_task(self.orthogonal_basis_)
        self.task_class_masks_.append(self.task_mask_.copy())

    def train_step_single(self, batch, **fit_params):
        step = super().train_step_single(batch, **fit_params)
        self.module_.lora.project_orthogonal_gradient()
        return step

    def train_step(self, batch, **fit_params):
        step = super().train_step(batch, **fit_params)
        self.module_.lora.project_orthogonal_adapter()
        return step

    def predict_logits(self, X):
        """Logits with the dynamic memory and the task-identity calibration."""
        self._set_training(False)
        logits, w = self.module_.logits_and_memory(X)
        if not self.calibration or w is None:
            return logits
        log_w = torch.log(w.clamp_min(1e-30))
        # A class learned in several tasks takes its most probable task.
        prior = torch.full_like(logits, float("-inf"))
        for task, classes in enumerate(self.task_class_masks_):
            mask = torch.as_tensor(classes, device=X.device)
            prior = torch.where(mask, torch.maximum(prior, log_w[:, task : task + 1]), prior)
        return logits + self.calibration * prior
