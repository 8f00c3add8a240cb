"""HAT, hard attention to the task (Serra et al., 2018): the paper's ``PureHATNet``.

The array/torch pieces of the method live here as functions on tensors (gates,
gradient compensation, gradient protection, compactness regularizer, the annealing
schedule of ``s``); the skorch estimator below only decides when each is applied.
"""

import numbers

import torch
from sklearn.utils._param_validation import Interval
from torch import nn

from ._base import BaseContinualClassifier, masked_logits
from ._streaming import grow_rows

__all__ = [
    "HATClassifier",
    "HATNet",
    "anneal_scale",
    "compactness_penalty",
    "compensate_embedding_grad",
    "protection_factor",
]


def anneal_scale(batch_index, n_batches, s_max):
    """Scale ``s`` of the gates for one mini-batch, annealed within an epoch.

    ``s`` grows linearly from ``1 / s_max`` at the first batch of an epoch towards
    ``s_max``, as in the public HAT code (``s = (s_max - 1/s_max) * i / n + 1/s_max``).

    Parameters
    ----------
    batch_index : int
        Index of the batch within the epoch, from 0.
    n_batches : int
        Number of batches in the epoch.
    s_max : float
        Final scale (400 in the paper).

    Returns
    -------
    s : float
    """
    return 1.0 / s_max + (s_max - 1.0 / s_max) * batch_index / max(n_batches, 1)


def compensate_embedding_grad(grad, embedding, s, s_max, clamp=50.0):
    """Gradient compensation of a task embedding (the paper's Appendix, HAT).

    ``q' = s_max [cosh(s e) + 1] / (s [cosh(e) + 1]) * q``, with ``s e`` clamped to
    ``[-clamp, clamp]`` before ``cosh`` so that the factor stays finite in float32.

    Parameters
    ----------
    grad : torch.Tensor
        Gradient ``q`` of the embedding.
    embedding : torch.Tensor
        The embedding ``e`` (same shape).
    s, s_max : float
        Current and maximal gate scale.
    clamp : float, default=50.0
        Bound on ``|s e|`` inside ``cosh``.

    Returns
    -------
    torch.Tensor
        The compensated gradient ``q'``.
    """
    num = torch.cosh(torch.clamp(s * embedding, -clamp, clamp)) + 1.0
    den = torch.cosh(embedding) + 1.0
    return grad * (s_max / s) * num / den


def protection_factor(mask_out, mask_in=None):
    """Factor ``1 - min(a_l[i], a_{l-1}[j])`` that multiplies a weight gradient.

    Parameters
    ----------
    mask_out : torch.Tensor of shape (n_out,)
        Cumulative mask ``a_l^{<=t}`` of the layer's output units.
    mask_in : torch.Tensor of shape (n_in,) or None
        Cumulative mask of the layer's input units; None for the input layer,
        whose inputs (the features) are never gated, i.e. a mask of ones.

    Returns
    -------
    weight_factor : torch.Tensor of shape (n_out, n_in) or (n_out, 1)
        Broadcastable against the weight of ``nn.Linear(n_in, n_out)``.
    bias_factor : torch.Tensor of shape (n_out,)
    """
    if mask_in is None:
        weight_factor = 1.0 - mask_out[:, None]
    else:
        weight_factor = 1.0 - torch.minimum(mask_out[:, None], mask_in[None, :])
    return weight_factor, 1.0 - mask_out


def compactness_penalty(masks, cumulative_masks=None):
    """HAT's attention regularizer: the share of units still free that the task uses.

    ``sum_l sum_i a_{l,i} (1 - a^{<t}_{l,i}) / sum_l sum_i (1 - a^{<t}_{l,i})``; for
    the first task (no cumulative mask) the denominator is the number of units.

    Parameters
    ----------
    masks : list of torch.Tensor
        Current gates, one vector per gated layer.
    cumulative_masks : list of torch.Tensor or None
        Cumulative masks of earlier tasks.

    Returns
    -------
    torch.Tensor
        A scalar.
    """
    if cumulative_masks is None:
        used = sum(m.sum() for m in masks)
        free = sum(m.numel() for m in masks)
        return used / free
    used = sum((m * (1.0 - c)).sum() for m, c in zip(masks, cumulative_masks))
    free = sum((1.0 - c).sum() for c in cumulative_masks)
    # All units taken by earlier tasks: nothing left to keep compact.
    return used / torch.clamp(free, min=1.0)


class HATNet(nn.Module):
    """MLP whose hidden layers are gated by per-task attention ``sigmoid(s e_t)``.

    One embedding vector per task and per hidden layer is added with
    :meth:`add_task`. The task and the scale used by :meth:`forward` are the
    attributes ``task`` and ``s`` (set by the estimator), so that the module keeps
    skorch's ``forward(X)`` signature.

    Parameters
    ----------
    n_features : int
    n_classes : int
    hidden_sizes : tuple of int
    dropout : float
        Dropout after each gated layer (training only).
    """

    def __init__(self, n_features, n_classes, hidden_sizes=(256, 256), dropout=0.2):
        super().__init__()
        sizes = (n_features, *hidden_sizes)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.head = nn.Linear(sizes[-1], n_classes)
        self.dropout = nn.Dropout(dropout)
        # embeddings[t][l]: embedding of task t for hidden layer l.
        self.embeddings = nn.ModuleList()
        self.task = 0
        self.s = 1.0
        self.last_masks = None

    @property
    def n_tasks(self):
        return len(self.embeddings)

    def add_task(self):
        """Append one embedding per hidden layer, ``N(0, 1)`` like ``nn.Embedding``."""
        self.embeddings.append(
            nn.ParameterList(
                nn.Parameter(torch.randn(layer.out_features)) for layer in self.layers
            )
        )
        return self.n_tasks - 1

    def masks(self, task, s):
        """Gates ``a_l = sigmoid(s e_l^task)`` of every hidden layer."""
        return [torch.sigmoid(s * e) for e in self.embeddings[task]]

    def forward(self, X):
        masks = self.masks(self.task, self.s)
        h = X
        for layer, mask in zip(self.layers, masks):
            h = self.dropout(torch.relu(layer(h))) * mask
        # Kept for the compactness term of the training loss (cleared after each step).
        self.last_masks = masks if self.training else None
        return self.head(h)


class HATClassifier(BaseContinualClassifier):
    """Hard attention to the task (HAT), the paper's ``PureHATNet`` baseline.

    An MLP of ``n_layers`` hidden layers of ``hidden_units`` ReLU units; each call of
    :meth:`partial_fit` is a task ``t`` with its own embedding ``e_l^t`` per hidden
    layer and gates ``a_l^t = sigmoid(s e_l^t)`` multiplying the layer's output.
    Within every epoch ``s`` is annealed from ``1 / s_max`` to ``s_max`` (one step per
    batch); the embedding gradients are compensated (``q' = s_max [cosh(s e) + 1] /
    (s [cosh(e) + 1]) q``, ``s e`` clamped to ``±cosh_clamp``) and the embeddings
    clamped to ``±embedding_clamp`` after each step. Weight gradients are multiplied by
    ``1 - min(a_l^{<t}[i], a_{l-1}^{<t}[j])`` with the cumulative masks ``a^{<t}`` (the
    element-wise maximum of the earlier tasks' gates at ``s_max``), so that a weight
    between two units that earlier tasks use is frozen (the features, which are not
    gated, count as used); the loss adds ``c`` times the compactness regularizer.
    The optimizer is plain SGD: momentum or weight decay would move the weights
    whose gradient protection zeroes.

    **Class-incremental inference** (HAT itself needs the task id at test time): the
    network is run once with every learned task's gates at ``s_max``; within task
    ``k`` the log-softmax is taken over task ``k``'s classes only, and each class is
    scored by the log-probability from its task. The predicted class is therefore the
    arg-max of the *most confident task*, the task whose own softmax puts the highest
    probability on one of its classes. ``predict_proba`` is the softmax of these
    scores over the learned classes.

    Parameters
    ----------
    hidden_units : int, default=256
        Width of every gated hidden layer.
    n_layers : int, default=2
        Number of gated hidden layers.
    s_max : float, default=400.0
        Final gate scale ``s_max`` (the paper's 400).
    c : float, default=0.75
        Weight of the compactness regularizer (joansj/hat's 0.75).
    embedding_clamp : float, default=6.0
        Bound on the task embeddings after each step (joansj/hat's ``thres_emb``).
    cosh_clamp : float, default=50.0
        Bound on ``s e`` inside ``cosh`` in the compensation (``thres_cosh``).
    dropout : float, default=0.2
        Dropout after each gated layer.
    scale_inputs : bool, default=True
        Divide every input by ``input_scale_``, the root mean square of the first
        call's rows. The first layer's gradient grows with the input's scale, and the
        change of its pre-activations per SGD step with its square: on raw inputs the
        defaults diverge to NaN once the features are about a thousand times larger
        than unit variance (measured on 32-d Gaussian blobs). Scaled, the estimator
        gives the same predictions whatever the units of ``X``. False feeds the raw
        inputs, as joansj/hat does with its normalized images.
    ce_scope : {"task", "seen"}, default="task"
        Logits of the cross-entropy: ``"task"`` keeps HAT's per-task heads (the rows of
        earlier tasks' classes get no gradient, which the max-confidence inference
        needs); ``"seen"`` trains over all learned classes.
    optimizer : torch optimizer class, default=torch.optim.SGD
    lr : float, default=0.05
        joansj/hat's learning rate.
    max_epochs : int, default=10
    batch_size : int, default=64
    **kwargs
        Other parameters of :class:`~baselines.BaseContinualClassifier` (``classes``,
        ``random_state``...) and of skorch.

    Attributes
    ----------
    cumulative_masks_ : list of torch.Tensor
        ``a_l^{<=t}`` of every hidden layer after the latest task.
    task_class_masks_ : list of ndarray of bool
        Classes learned in each task, over ``classes_``.
    module_ : HATNet
        The network (``module_.embeddings[t][l]`` is ``e_l^t``).

    See Also
    --------
    baselines.BaseContinualClassifier : the task protocol.

    Notes
    -----
    Defaults (10 epochs of batches of 64, two layers of 256 units) are sized for the
    benchmark's 10 tasks of ~1,500 rows of 1024-d features of ``make_lifelong_vpr()``
    (the tables page of the documentation gives their training time). Inference runs the network once per learned task.

    References
    ----------
    J. Serra, D. Suris, M. Miron, A. Karatzoglou, "Overcoming catastrophic forgetting
    with hard attention to the task", ICML 2018 (code: github.com/joansj/hat).

    Examples
    --------
    >>> import numpy as np
    >>> from baselines import HATClassifier
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(120, 8)); y = np.repeat([0, 1, 2, 3], 30); X[:, 0] += 3 * y
    >>> clf = HATClassifier(hidden_units=16, max_epochs=5, random_state=0)
    >>> clf.partial_fit(X[y < 2], y[y < 2], classes=[0, 1, 2, 3]).n_tasks_
    1
    >>> clf.partial_fit(X[y >= 2], y[y >= 2]).predict(X[:3]).shape
    (3,)
    """

    _parameter_constraints = {
        **BaseContinualClassifier._parameter_constraints,
        "hidden_units": [Interval(numbers.Integral, 1, None, closed="left")],
        "n_layers": [Interval(numbers.Integral, 1, None, closed="left")],
        "s_max": [Interval(numbers.Real, 1, None, closed="left")],
        "c": [Interval(numbers.Real, 0, None, closed="left")],
        "embedding_clamp": [Interval(numbers.Real, 0, None, closed="neither")],
        "cosh_clamp": [Interval(numbers.Real, 0, None, closed="neither")],
    }

    def __init__(
        self,
        *,
        hidden_units=256,
        n_layers=2,
        s_max=400.0,
        c=0.75,
        embedding_clamp=6.0,
        cosh_clamp=50.0,
        dropout=0.2,
        scale_inputs=True,
        ce_scope="task",
        optimizer=torch.optim.SGD,
        lr=0.05,
        max_epochs=10,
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
        self.n_layers = n_layers
        self.s_max = s_max
        self.c = c
        self.embedding_clamp = embedding_clamp
        self.cosh_clamp = cosh_clamp

    def build_module(self, n_features, n_classes):
        return HATNet(
            n_features,
            n_classes,
            hidden_sizes=(self.hidden_units,) * self.n_layers,
            dropout=self.dropout,
        )

    # ------------------------------------------------------------------ task protocol

    def begin_task(self, X, y):
        net = self.module_
        for old in net.embeddings:
            old.requires_grad_(False)
        net.task = net.add_task()
        # The new embeddings must reach the optimizer (the base built it before).
        self._initialize_optimizer()
        if self.n_tasks_ == 0:
            self.cumulative_masks_ = None
            self.task_class_masks_ = []
            self._protection = None
        else:
            masks = self.cumulative_masks_
            self._protection = [
                protection_factor(m, masks[i - 1] if i else None) for i, m in enumerate(masks)
            ]

    def end_task(self, X, y):
        net = self.module_
        with torch.no_grad():
            new = [m.detach().clone() for m in net.masks(net.task, self.s_max)]
        if self.cumulative_masks_ is None:
            self.cumulative_masks_ = new
        else:
            self.cumulative_masks_ = [
                torch.maximum(old, m) for old, m in zip(self.cumulative_masks_, new)
            ]
        self.task_class_masks_.append(self.task_mask_.copy())
        del self._protection

    def remap_classes(self, position, n_classes):
        super().remap_classes(position, n_classes)
        self.task_class_masks_ = [
            grow_rows(mask, position, n_classes) for mask in self.task_class_masks_
        ]

    # ------------------------------------------------------------------ one step

    def on_epoch_begin(self, net, dataset_train=None, dataset_valid=None, **kwargs):
        super().on_epoch_begin(net, dataset_train, dataset_valid, **kwargs)
        self._batch_index = 0
        self._n_batches = max(1, -(-len(dataset_train) // self.batch_size))

    def get_loss(self, y_pred, y_true, X=None, training=False):
        loss = super().get_loss(y_pred, y_true, X=X, training=training)
        if training and self.c:
            loss = loss + self.c * compactness_penalty(
                self.module_.last_masks, self.cumulative_masks_
            )
        return loss

    def train_step_single(self, batch, **fit_params):
        net = self.module_
        net.s = anneal_scale(self._batch_index, self._n_batches, self.s_max)
        step = super().train_step_single(batch, **fit_params)
        with torch.no_grad():
            if self._protection is not None:
                for layer, (w_factor, b_factor) in zip(net.layers, self._protection):
                    layer.weight.grad.mul_(w_factor)
                    layer.bias.grad.mul_(b_factor)
            for e in net.embeddings[net.task]:
                if e.grad is not None:
                    e.grad.copy_(
                        compensate_embedding_grad(
                            e.grad, e, net.s, self.s_max, clamp=self.cosh_clamp
                        )
                    )
        self._batch_index += 1
        return step

    def train_step(self, batch, **fit_params):
        step = super().train_step(batch, **fit_params)
        self.module_.last_masks = None
        with torch.no_grad():
            for e in self.module_.embeddings[self.module_.task]:
                e.clamp_(-self.embedding_clamp, self.embedding_clamp)
        return step

    # ------------------------------------------------------------------ inference

    def predict_logits(self, X):
        """Per-task log-softmax scores of the max-confidence rule (see the class doc)."""
        self._set_training(False)
        net = self.module_
        training_task, training_s = net.task, net.s
        scores = torch.full((len(X), len(self.classes_)), float("-inf"), device=X.device)
        try:
            for task, classes in enumerate(self.task_class_masks_):
                net.task, net.s = task, self.s_max
                mask = torch.as_tensor(classes, device=X.device)
                log_p = torch.log_softmax(masked_logits(net(X), mask), dim=1)
                scores = torch.maximum(scores, log_p)
        finally:
            net.task, net.s = training_task, training_s
        return scores
