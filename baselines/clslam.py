"""CL-SLAM (Voedisch et al., "Continual SLAM"), its expert/generalizer pair adapted to
class-incremental place recognition on 1-D features.
"""

import numbers

import torch
from sklearn.utils._param_validation import Interval, StrOptions
from torch import nn

from ._base import MLP, BaseContinualClassifier, masked_cross_entropy

__all__ = ["CLSLAMClassifier", "ExpertGeneralizerNet"]


class ExpertGeneralizerNet(nn.Module):
    """Two :class:`~baselines._base.MLP` classifiers of one architecture.

    ``expert`` adapts fast to the current task; ``generalizer`` learns the current
    task with replayed rows. ``forward`` gives the generalizer's logits.

    Parameters
    ----------
    n_features, n_classes, hidden_units : int
    dropout : float
    """

    def __init__(self, n_features, n_classes, hidden_units=256, dropout=0.2):
        super().__init__()
        self.expert = MLP(n_features, n_classes, hidden_units, dropout)
        self.generalizer = MLP(n_features, n_classes, hidden_units, dropout)

    def restart_expert(self):
        """Copy the generalizer's weights into the expert, in place."""
        self.expert.load_state_dict(self.generalizer.state_dict())

    def forward(self, X):
        return self.generalizer(X)


class CLSLAMClassifier(BaseContinualClassifier):
    """CL-SLAM's dual network: a fast-adapting expert and a replaying generalizer.

    Both networks are ``D -> hidden_units -> ReLU -> Dropout -> C`` MLPs. At the start
    of every task (``partial_fit`` call) the expert restarts from the generalizer's
    weights, as CL-SLAM's expert is re-initialized from the generalizer at each new
    deployment; during the task the expert is trained on the current rows only (fast
    adaptation), while each step of the generalizer sees the same batch of current
    rows concatenated with ``replay_batch_size`` rows drawn from a reservoir buffer of
    ``buffer_size`` earlier rows (CL-SLAM's online + replay batches). The task's rows
    enter the buffer at its end. One optimizer steps both networks on the sum of
    their losses; their parameters are disjoint, so this equals two optimizers.

    ``predict_with`` chooses the network that predicts, which gives the paper's two
    rows, CL-SLAM (Expert) and CL-SLAM (Generalizer). It is read at prediction time,
    so one trained estimator gives both rows (``set_params(predict_with="expert")``).

    Parameters
    ----------
    predict_with : {"generalizer", "expert"}, default="generalizer"
        Network used by ``predict``, ``predict_proba`` and ``score``.
    buffer_size : int, default=5000
        Capacity of the reservoir replay buffer (the baselines' ``N_buf``).
    replay_batch_size : int or None, default=None
        Replayed rows per step of the generalizer; None for ``batch_size`` (1:1).
    hidden_units : int, default=256
    dropout : float, default=0.2
    ce_scope : {"seen", "task"}, default="seen"
        Logits of the expert's cross-entropy on the current rows. The generalizer's
        loss on current and replayed rows always covers every learned class.
    lr : float, default=1e-3
        Adam's learning rate.
    max_epochs : int, default=5
    batch_size : int, default=128
    **kwargs
        Other parameters of :class:`~baselines.BaseContinualClassifier` and skorch.

    Attributes
    ----------
    buffer_ : ReplayBuffer
        The generalizer's replay memory.
    module_ : ExpertGeneralizerNet
        ``module_.expert`` and ``module_.generalizer``.

    See Also
    --------
    baselines.BaseContinualClassifier : the task protocol.

    Notes
    -----
    The defaults (5 epochs, batches of 128 current + 128 replayed rows, 256 hidden
    units) are sized for the benchmark's 10 tasks of ~1,500 1024-d rows of
    ``make_lifelong_vpr()``; the tables page of the documentation gives their training time.

    References
    ----------
    N. Voedisch, D. Cattaneo, W. Burgard, A. Valada, "Continual SLAM: Beyond Lifelong
    Simultaneous Localization and Mapping through Continual Learning", ISRR 2022
    (code: github.com/robot-learning-freiburg/CL-SLAM).

    Examples
    --------
    >>> import numpy as np
    >>> from baselines import CLSLAMClassifier
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(120, 8)); y = np.repeat([0, 1, 2, 3], 30); X[:, 0] += 3 * y
    >>> clf = CLSLAMClassifier(hidden_units=16, random_state=0)
    >>> clf.partial_fit(X[y < 2], y[y < 2], classes=[0, 1, 2, 3]).n_tasks_
    1
    >>> clf = clf.partial_fit(X[y >= 2], y[y >= 2])
    >>> clf.set_params(predict_with="expert").predict(X[:3]).shape
    (3,)
    """

    _parameter_constraints = {
        **BaseContinualClassifier._parameter_constraints,
        "hidden_units": [Interval(numbers.Integral, 1, None, closed="left")],
        "predict_with": [StrOptions({"generalizer", "expert"})],
        "buffer_size": [Interval(numbers.Integral, 1, None, closed="left")],
        "replay_batch_size": [None, Interval(numbers.Integral, 1, None, closed="left")],
    }

    def __init__(
        self,
        *,
        predict_with="generalizer",
        buffer_size=5000,
        replay_batch_size=None,
        hidden_units=256,
        dropout=0.2,
        ce_scope="seen",
        lr=1e-3,
        max_epochs=5,
        batch_size=128,
        **kwargs,
    ):
        super().__init__(
            hidden_units=hidden_units,
            dropout=dropout,
            ce_scope=ce_scope,
            lr=lr,
            max_epochs=max_epochs,
            batch_size=batch_size,
            **kwargs,
        )
        self.predict_with = predict_with
        self.buffer_size = buffer_size
        self.replay_batch_size = replay_batch_size

    def build_module(self, n_features, n_classes):
        return ExpertGeneralizerNet(n_features, n_classes, self.hidden_units, self.dropout)

    def remap_classes(self, position, n_classes):
        self.grow_head(self.module_.expert, position, n_classes)
        self.grow_head(self.module_.generalizer, position, n_classes)
        self.buffer_.remap_classes(position, n_classes)

    def begin_task(self, X, y):
        if self.n_tasks_ == 0:
            self.buffer_ = self.make_buffer(self.buffer_size)
        self.module_.restart_expert()

    def end_task(self, X, y):
        self.buffer_.add(X.cpu().numpy(), y.cpu().numpy(), task=self.n_tasks_)

    def train_step_single(self, batch, **fit_params):
        self._set_training(True)
        Xi, yi = batch
        net = self.module_
        loss = self.new_task_loss(net.expert(Xi), yi)
        X_gen, y_gen = Xi, yi
        if len(self.buffer_):
            replay = self.buffer_.sample(self.replay_batch_size or self.batch_size)
            X_gen = torch.cat([Xi, torch.as_tensor(replay["X"], device=Xi.device)])
            y_gen = torch.cat([yi, torch.as_tensor(replay["y"], device=yi.device)])
        gen_logits = net.generalizer(X_gen)
        loss = loss + masked_cross_entropy(gen_logits, y_gen, self.seen_mask_t)
        loss.backward()
        return {"loss": loss, "y_pred": gen_logits[: len(Xi)]}

    def predict_logits(self, X):
        self._set_training(False)
        return getattr(self.module_, self.predict_with)(X)
