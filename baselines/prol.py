"""PROL, prompt online learning (Ma et al., 2025), adapted to 1-D feature vectors.

The loss terms are module-level functions on tensors; :class:`PROLNet` is the
prompt generator, the class-wise scalers, shifters and keys, and the head.
"""

import numbers

import torch
import torch.nn.functional as F
from sklearn.utils._param_validation import Interval, StrOptions
from torch import nn

from ._base import BaseContinualClassifier

__all__ = [
    "PROLClassifier",
    "PROLNet",
    "class_prototypes",
    "cross_correlation_loss",
    "key_orthogonality_loss",
    "key_similarity_loss",
]


def class_prototypes(X, y, classes):
    """Mean direction of each class's L2-normalized rows, the keys' starting point.

    ``normalize(mean_i x_i / ||x_i||)`` over the rows of class ``c`` maximizes
    ``sum_i cos(K_c, x_i)``: it is where ``L_sim``'s pull term alone would bring the
    key ``K_c`` after a long stream.

    Parameters
    ----------
    X : torch.Tensor of shape (B, D)
    y : torch.Tensor of shape (B,)
        Encoded labels.
    classes : torch.Tensor of int
        Classes whose prototypes are wanted (each must have rows in ``y``).

    Returns
    -------
    torch.Tensor of shape (len(classes), D), unit rows
    """
    X_n = F.normalize(X, dim=1)
    means = torch.stack([X_n[y == c].mean(dim=0) for c in classes.tolist()])
    return F.normalize(means, dim=1)


def key_similarity_loss(x, keys, y, old_keys=None):
    """``L_sim``: pull each row's class key towards the row, push it from old keys.

    ``mean_i [1 - cos(K_{y_i}, x_i)] + mean_i max(0, cos(K_{y_i}, K_{o(i)}))`` where
    ``K_{o(i)}`` is the old key most similar to ``x_i``. PROL's code subtracts the raw
    cosine of the pull and adds the raw cosine of the push; the constant 1 makes the
    pull zero at alignment and the hinge stops the push at orthogonality, where
    ``L_ortho`` already wants the keys.

    Parameters
    ----------
    x : torch.Tensor of shape (B, D)
    keys : torch.Tensor of shape (C, D)
        Keys of all classes (rows of ``y`` index it).
    y : torch.Tensor of shape (B,)
        Encoded labels.
    old_keys : torch.Tensor of shape (C_old, D) or None
        Keys of earlier tasks' classes (held fixed by the caller).

    Returns
    -------
    torch.Tensor
        A scalar, 0 when every key points along its rows and no key leans
        towards the old key nearest its rows.
    """
    x_n = F.normalize(x, dim=1)
    k_y = F.normalize(keys[y], dim=1)
    loss = (1.0 - (k_y * x_n).sum(dim=1)).mean()
    if old_keys is not None and len(old_keys):
        old_n = F.normalize(old_keys, dim=1)
        nearest = (x_n @ old_n.T).argmax(dim=1)
        loss = loss + torch.relu((k_y * old_n[nearest]).sum(dim=1)).mean()
    return loss


def key_orthogonality_loss(keys):
    """``L_ortho = mean((K^ K^T - I)^2)`` over the normalized keys ``K^``.

    Zero exactly when the keys are pairwise orthogonal.
    """
    k = F.normalize(keys, dim=1)
    gram = k @ k.T
    return ((gram - torch.eye(len(k), dtype=k.dtype, device=k.device)) ** 2).mean()


def cross_correlation_loss(raw, prompted, off_diagonal_weight=1.0, eps=1e-5):
    """``L_gen``: the cross-correlation of raw and prompted features kept at identity.

    Both inputs are standardized column-wise over the batch; with
    ``C = Z_raw^T Z_prompted / B`` (D x D), the loss is
    ``mean_j (1 - C_jj)^2 + off_diagonal_weight * sum_{j != k} C_jk^2 / (D (D - 1))``,
    the form of PROL's generalization-preserving term (whose code intends this
    off-diagonal term but computes ``GM - GM @ I``, which is zero). The off-diagonal
    sum is computed from two B x B Gram matrices, so the cost is ``O(B^2 D)``, not
    ``O(B D^2)``.

    Parameters
    ----------
    raw, prompted : torch.Tensor of shape (B, D)
    off_diagonal_weight : float, default=1.0
    eps : float, default=1e-5
        Added to the batch variance.

    Returns
    -------
    torch.Tensor
        A scalar; its diagonal part is 0 when ``prompted`` equals ``raw``.
    """
    n, d = raw.shape
    z_raw = (raw - raw.mean(0)) / torch.sqrt(raw.var(0, unbiased=False) + eps)
    z_pro = (prompted - prompted.mean(0)) / torch.sqrt(prompted.var(0, unbiased=False) + eps)
    diag = (z_raw * z_pro).sum(0) / n
    loss = ((1.0 - diag) ** 2).mean()
    if off_diagonal_weight and d > 1:
        total = ((z_raw @ z_raw.T) * (z_pro @ z_pro.T)).sum() / n**2
        off = torch.clamp(total - (diag**2).sum(), min=0.0)
        loss = loss + off_diagonal_weight * off / (d * (d - 1))
    return loss


class PROLNet(nn.Module):
    """Prompt generator, class-wise scalers/shifters/keys and a linear head.

    For a row ``x`` (D): ``h = GELU(W_down x)`` (``proj_dim``); the ``top_k`` keys
    among the candidate classes most similar to ``x`` (cosine) give weights
    ``w_c``; the prompt is ``P = W_up sum_c w_c (a^c * h + b^c)`` (D); the prompted
    feature ``f = L2Norm(x + alpha P)`` feeds the head. The candidate classes are
    the boolean buffer ``candidates`` (the current task's classes in training, all
    seen classes at test time), set by the estimator.

    Parameters
    ----------
    n_features : int
    n_classes : int
    proj_dim : int
    alpha : float
    top_k : int
    """

    def __init__(self, n_features, n_classes, proj_dim=64, alpha=1.0, top_k=1):
        super().__init__()
        self.alpha = alpha
        self.top_k = top_k
        self.down = nn.Linear(n_features, proj_dim)
        self.up = nn.Linear(proj_dim, n_features)
        self.scalers = nn.Parameter(torch.ones(n_classes, proj_dim))
        self.shifters = nn.Parameter(torch.zeros(n_classes, proj_dim))
        # PROL's 'uniform' key initialization.
        self.keys = nn.Parameter(torch.empty(n_classes, n_features).uniform_(-1.0, 1.0))
        self.head = nn.Linear(n_features, n_classes)
        self.register_buffer("candidates", torch.ones(n_classes, dtype=torch.bool))
        self.last_features = None

    def prompt(self, X):
        """Prompt ``P`` (B x D) for the rows of ``X`` over the candidate keys."""
        sim = F.normalize(X, dim=1) @ F.normalize(self.keys, dim=1).T
        sim = sim.masked_fill(~self.candidates, float("-inf"))
        k = min(self.top_k, int(self.candidates.sum()))
        weights, idx = torch.topk(sim, k=k, dim=1)
        h = F.gelu(self.down(X))
        modulated = self.scalers[idx] * h[:, None, :] + self.shifters[idx]
        code = (weights[..., None] * modulated).sum(1)
        return self.up(code)

    def forward(self, X):
        features = F.normalize(X + self.alpha * self.prompt(X), dim=1)
        # Kept for L_gen of the training loss (cleared after each step).
        self.last_features = features if self.training else None
        return self.head(features)

    def grow_classes(self, position, n_classes):
        """Re-index the class-wise parameters after the label set grew."""
        def grown(old, fill):
            new = fill(n_classes, *old.shape[1:]).to(old)
            new[torch.as_tensor(position)] = old.detach()
            return nn.Parameter(new)

        with torch.no_grad():
            self.scalers = grown(self.scalers, torch.ones)
            self.shifters = grown(self.shifters, torch.zeros)
            self.keys = grown(self.keys, lambda *shape: torch.empty(shape).uniform_(-1.0, 1.0))
        self.candidates = torch.zeros(n_classes, dtype=torch.bool)


class PROLClassifier(BaseContinualClassifier):
    """Prompt online learning (PROL) on 1-D feature vectors, the paper's adaptation.

    A lightweight generator ``G`` (``D -> proj_dim -> GELU``, then ``proj_dim -> D``)
    produces a sample-specific prompt; class-wise learnable scalers ``a^c``,
    shifters ``b^c`` (both in the ``proj_dim`` code space) and keys ``K_c`` (in the
    feature space, matched to ``x`` by cosine) decide its allocation: with the
    ``top_k`` most similar keys and their similarities ``w_c``,
    ``P = G_up(sum_c w_c (a^c * G_down(x) + b^c))`` and the prompted feature
    ``f = L2Norm(x + alpha P)`` feeds a linear head. The loss is
    ``L_CE + a_sim L_sim + a_ortho L_ortho + a_gen L_gen``:

    - ``L_CE``: cross-entropy over the ``ce_scope`` classes (PROL: the current
      task's);
    - ``L_sim`` (:func:`key_similarity_loss`): pulls each row's class key to the row
      and pushes it away from the old key nearest the row;
    - ``L_ortho`` (:func:`key_orthogonality_loss`): orthogonality of all seen keys;
    - ``L_gen`` (:func:`cross_correlation_loss`): keeps the cross-correlation of the
      raw (L2-normalized) and prompted features at identity, so that the prompts do
      not destroy the raw features' structure.

    In training the keys are matched among the current task's classes only; at test
    time among all seen classes. Keys, scalers and shifters of earlier tasks get no
    gradient (they appear in ``L_sim`` and ``L_ortho`` detached); with
    ``freeze_generator`` the generator is trained on the first task only, as in the
    public PROL code, which freezes the first task's prompt generators. The optimizer
    is re-created at each task, so a parameter without gradient does not move.

    The keys of a task's new classes start at their class prototypes
    (:func:`class_prototypes`, ``key_init="prototype"``), the point ``L_sim``'s pull
    converges to, instead of PROL's ``uniform(-1, 1)`` draw. Adam moves a key by
    about ``lr`` per coordinate and step, so within the few dozen steps of a task
    uniform keys stay where they were drawn: the test-time matching then routes rows
    to the prompts of random classes. Measured on sklearn's digits (5 tasks of 2
    classes): with uniform keys the matching accuracy was 0.50 after the first task
    (chance) and 0.085 after the fifth, and every test row was predicted as class 0
    (accuracy on the seen classes after each task: 0.936, 0.249, 0.166, 0.124,
    0.100); with prototype keys it is 1.00 and 0.60, and the accuracy 1.0, 0.553,
    0.429, 0.373, 0.346 (Fine-tune: 1.0, 0.424, 0.322, 0.249, 0.176). On the
    generated ``make_lifelong_vpr()`` benchmark, whose descriptors share a large
    common direction (so prototypes are nearly parallel), the final seen-class
    accuracy is lower with prototype keys: 15.27 against 19.77 with uniform keys
    (``python -m benchmarks --methods prol``); ``key_init="uniform"`` gives PROL's
    own start.

    Departures from PROL (``anwarmaxsum/PROL``), which works on ViT token maps: the
    generator is an MLP on the vector instead of per-head 1-D convolutions; the
    prompt is added to the feature instead of being prefixed to attention keys and
    values; ``L_sim``'s pull is ``1 - cos`` and its push a hinge at 0 (PROL: raw
    cosines); ``L_gen``'s off-diagonal term is computed (PROL's code computes
    ``GM - GM @ I``, zero); the scalers and shifters are not clamped to
    ``[0.999, 1.001]`` and ``[-1e-4, 1e-4]``; training runs ``max_epochs`` epochs
    per task instead of one online pass; the keys start at the class prototypes.

    Parameters
    ----------
    proj_dim : int, default=64
        Width ``d_proj`` of the generator's code (scalers and shifters live there).
    alpha : float, default=1.0
        Prompt strength in ``L2Norm(x + alpha P)``.
    top_k : int, default=1
        Keys used per row (PROL's ``top_k_l`` = 1).
    a_sim, a_ortho, a_gen : float, default=1.0, 0.1, 0.1
        Weights of the three regularizers (PROL: pull and push coefficients 1.0,
        generalization term 0.1).
    off_diagonal_weight : float, default=1.0
        Weight of the off-diagonal part of ``L_gen``.
    freeze_generator : bool, default=True
        Train the generator on the first task only.
    key_init : {"prototype", "uniform"}, default="prototype"
        Starting point of a new class's key: its prototype, the mean direction of the
        class's rows in the task that brings it (:func:`class_prototypes`), or PROL's
        ``uniform(-1, 1)`` draw.
    ce_scope : {"task", "seen"}, default="task"
    lr : float, default=0.01
        Adam's learning rate (PROL's 0.01).
    max_epochs : int, default=5
    batch_size : int, default=128
    **kwargs
        Other parameters of :class:`~baselines.BaseContinualClassifier` and skorch.

    Attributes
    ----------
    module_ : PROLNet
        Generator (``down``, ``up``), ``scalers``, ``shifters``, ``keys``, ``head``.

    See Also
    --------
    baselines.BaseContinualClassifier : the task protocol.

    Notes
    -----
    The defaults (5 epochs of batches of 128, ``proj_dim=64``) are sized for the
    benchmark's 10 tasks of ~1,500 1024-d rows of ``make_lifelong_vpr()``; the tables page of the documentation gives their training time.

    References
    ----------
    M. A. Ma'sum et al., "PROL: Rehearsal Free Continual Learning in Streaming Data
    via Prompt Online Learning", ICCV 2025 (code: github.com/anwarmaxsum/PROL).

    Examples
    --------
    >>> import numpy as np
    >>> from baselines import PROLClassifier
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(120, 8)); y = np.repeat([0, 1, 2, 3], 30); X[:, 0] += 3 * y
    >>> clf = PROLClassifier(proj_dim=8, random_state=0)
    >>> clf.partial_fit(X[y < 2], y[y < 2], classes=[0, 1, 2, 3]).n_tasks_
    1
    >>> clf.partial_fit(X[y >= 2], y[y >= 2]).predict(X[:3]).shape
    (3,)
    """

    _parameter_constraints = {
        **BaseContinualClassifier._parameter_constraints,
        "proj_dim": [Interval(numbers.Integral, 1, None, closed="left")],
        "alpha": [Interval(numbers.Real, 0, None, closed="left")],
        "top_k": [Interval(numbers.Integral, 1, None, closed="left")],
        "a_sim": [Interval(numbers.Real, 0, None, closed="left")],
        "a_ortho": [Interval(numbers.Real, 0, None, closed="left")],
        "a_gen": [Interval(numbers.Real, 0, None, closed="left")],
        "off_diagonal_weight": [Interval(numbers.Real, 0, None, closed="left")],
        "freeze_generator": ["boolean"],
        "key_init": [StrOptions({"prototype", "uniform"})],
    }

    def __init__(
        self,
        *,
        proj_dim=64,
        alpha=1.0,
        top_k=1,
        a_sim=1.0,
        a_ortho=0.1,
        a_gen=0.1,
        off_diagonal_weight=1.0,
        freeze_generator=True,
        key_init="prototype",
        ce_scope="task",
        lr=0.01,
        max_epochs=5,
        batch_size=128,
        **kwargs,
    ):
        super().__init__(
            ce_scope=ce_scope, lr=lr, max_epochs=max_epochs, batch_size=batch_size, **kwargs
        )
        self.proj_dim = proj_dim
        self.alpha = alpha
        self.top_k = top_k
        self.a_sim = a_sim
        self.a_ortho = a_ortho
        self.a_gen = a_gen
        self.off_diagonal_weight = off_diagonal_weight
        self.freeze_generator = freeze_generator
        self.key_init = key_init

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        # The defaults (5 epochs of batches of 128) are sized for tasks of about 1,500
        # rows: on sklearn's 300-row blobs they give 15 optimizer steps, and the
        # prompted head reaches about 0.72 there, short of the checks' 0.83 bar
        # (20 epochs reach 0.93). The score is poor on tiny data, not wrong.
        tags.classifier_tags.poor_score = True
        return tags

    def build_module(self, n_features, n_classes):
        return PROLNet(n_features, n_classes, self.proj_dim, self.alpha, self.top_k)

    def remap_classes(self, position, n_classes):
        super().remap_classes(position, n_classes)
        self.module_.grow_classes(position, n_classes)

    def begin_task(self, X, y):
        net = self.module_
        net.candidates = self.task_mask_t.clone()
        if self.freeze_generator and self.n_tasks_ > 0:
            net.down.requires_grad_(False)
            net.up.requires_grad_(False)
        new = torch.as_tensor(self.task_mask_ & ~self.old_mask_, device=X.device)
        if self.key_init == "prototype" and bool(new.any()):
            classes = torch.nonzero(new).flatten()
            with torch.no_grad():
                net.keys[classes] = class_prototypes(X, y, classes).to(net.keys)

    def get_loss(self, y_pred, y_true, X=None, training=False):
        loss = super().get_loss(y_pred, y_true, X=X, training=training)
        if not training:
            return loss
        net = self.module_
        old = self.old_mask_t
        # Earlier tasks' keys enter the regularizers as constants.
        keys = torch.where(old[:, None], net.keys.detach(), net.keys)
        y_true = torch.as_tensor(y_true, device=y_pred.device)
        old_keys = keys[old] if bool(old.any()) else None
        loss = loss + self.a_sim * key_similarity_loss(X, keys, y_true, old_keys)
        loss = loss + self.a_ortho * key_orthogonality_loss(keys[self.seen_mask_t])
        raw = F.normalize(X, dim=1)
        return loss + self.a_gen * cross_correlation_loss(
            raw, net.last_features, off_diagonal_weight=self.off_diagonal_weight
        )

    def train_step(self, batch, **fit_params):
        step = super().train_step(batch, **fit_params)
        self.module_.last_features = None
        return step

    def predict_logits(self, X):
        """Logits with the keys of all seen classes as candidates."""
        self._set_training(False)
        net = self.module_
        training_candidates = net.candidates
        net.candidates = self.seen_mask_t.clone()
        try:
            return net(X)
        finally:
            net.candidates = training_candidates
