"""DER, DER++ and ER with the Bag of Tricks (Buzzega et al. 2020) on one estimator."""

import numbers

import numpy as np
import torch
from skorch.dataset import unpack_data
from sklearn.utils._param_validation import Interval, StrOptions
from torch.nn import functional as F

from ._base import BaseContinualClassifier, _scale_hint, masked_cross_entropy
from ._streaming import grow_rows

__all__ = ["DERClassifier", "bias_correct", "independent_buffer_augmentation"]


def independent_buffer_augmentation(x, noise_std, drop_rate):
    """IBA for 1-D features: Gaussian noise relative to each row's RMS, then random masking.

    The replayed rows get their own augmentation, independent of the stream's (which has
    none here): the image transforms of the Bag of Tricks become, on feature vectors,
    additive noise of standard deviation ``noise_std * rms(x)`` and zeroing of each
    feature with probability ``drop_rate`` (no rescaling: a masked descriptor, not
    dropout).
    """
    if noise_std > 0:
        rms = x.pow(2).mean(dim=1, keepdim=True).sqrt()
        x = x + noise_std * rms * torch.randn_like(x)
    if drop_rate > 0:
        x = x * (torch.rand_like(x) >= drop_rate)
    return x


def bias_correct(logits, mask, scale, bias):
    """BiC (Wu et al. 2019): ``scale * logit + bias`` on the columns in ``mask``, others kept."""
    corrected = logits * scale + bias
    return torch.where(mask, corrected, logits)


class DERClassifier(BaseContinualClassifier):
    """Dark Experience Replay (DER, DER++) and ER with the Bag of Tricks, each part switchable.

    During each training step the new rows are offered to a replay buffer together with
    the network's logits on them at that moment (the "dark knowledge", never refreshed) and
    their cross-entropy (the loss-aware score). Once the buffer holds rows, the loss of a
    batch of new rows is

    ``CE(new rows) + alpha * MSE(f(x'), stored logits) + beta * CE(f(x''), y'')``

    with ``x'`` and ``x''`` two independent draws of ``replay_batch_size`` buffer rows
    (DER: ``beta = 0``; DER++: both; plain ER: ``alpha = 0``). As in Mammoth's ``der`` and
    ``derpp``, the MSE covers every output of the head; the cross-entropies cover the
    classes seen so far (new rows: ``ce_scope``).

    The Bag of Tricks (Buzzega et al., ICPR 2020), as the paper's Appendix adapts it:

    - IBA (``iba``): the replayed rows get Gaussian feature noise and random masking
      (:func:`independent_buffer_augmentation`);
    - BiC (``bic``): at the end of every task after the first, a scale and a bias on the
      newest task's logits (:func:`bias_correct`) are fitted on the buffer rows, the
      network frozen, by minimizing the cross-entropy over the seen classes (convex in the
      two parameters; L-BFGS). They correct ``predict`` / ``predict_proba`` only;
    - ELRD (``elrd``): the learning rate is ``lr * elrd ** n`` with ``n`` the number of
      rows offered to the buffer so far, over the whole stream (not reset per task), as
      Mammoth's ``er_tricks`` computes it;
    - BRS and LARS (``buffer_policy``): which buffer row makes room for a new one; see
      :class:`~baselines.ReplayBuffer`. "hybrid" is the paper's ``S = alpha_s * S_loss +
      S_balance`` (LARS + BRS); the scores are refreshed with each replayed row's latest
      cross-entropy.

    The defaults are the paper's "DER/ER++" row: DER++ (Mammoth's ``alpha=0.3``,
    ``beta=0.5``) with all five tricks on, a 5000-row buffer. Other configurations:

    ============ =================================================================
    DER          ``beta=0, iba=False, bic=False, elrd=None, buffer_policy="reservoir"``
    DER++        ``iba=False, bic=False, elrd=None, buffer_policy="reservoir"``
    ER           ``alpha=0, beta=1, iba=False, bic=False, elrd=None, buffer_policy="reservoir"``
    ER-BoT       ``alpha=0, beta=1`` (tricks as by default)
    ============ =================================================================

    Parameters
    ----------
    module : torch module class or None, default=None
        As in :class:`~baselines.BaseContinualClassifier` (None: MLP
        ``D -> hidden_units -> ReLU -> C``).
    buffer_size : int, default=5000
        Buffer capacity ``N_buf``.
    alpha : float, default=0.3
        Weight of the logit-matching MSE (DER).
    beta : float, default=0.5
        Weight of the cross-entropy on the second buffer batch (DER++ / ER).
    replay_batch_size : int or None, default=None
        Rows per buffer draw; None uses ``batch_size``.
    buffer_policy : {"reservoir", "balanced", "loss_aware", "hybrid"}, default="hybrid"
        Eviction policy: plain reservoir, BRS, LARS, or both.
    lars_weight : float, default=1.0
        ``alpha_s`` of the hybrid score.
    iba : bool, default=True
        Augment replayed rows.
    iba_noise : float, default=0.1
        Noise standard deviation of IBA, relative to each row's RMS.
    iba_drop : float, default=0.1
        Probability of masking each feature in IBA.
    bic : bool, default=True
        Fit and apply the bias correction.
    bic_init_scale : float, default=1.0
        Initial BiC scale. 1 starts from the identity (Wu et al.); Mammoth's
        ``er_tricks`` starts its scale at 0.
    bic_max_iter : int, default=100
        L-BFGS iterations of the BiC fit.
    elrd : float or None, default=0.99999
        Per-row decay factor of ELRD; None (or 1) keeps the learning rate constant.
    scale_inputs : bool, default=True
        Divide every input by ``input_scale_``, the root mean square of the first
        call's rows. The stored logits, and with them the logit-matching MSE and the
        BiC fit, grow with the input's scale while the cross-entropy saturates: on raw
        inputs a thousand times larger than unit variance the defaults still trained
        without error but ended at 0.12 accuracy on six Gaussian blobs (1.00 at unit
        scale), and overflowed to NaN above about 1e19. Scaled, the estimator gives
        the same predictions whatever the units of ``X``. False feeds the raw inputs.
    **kwargs
        Other parameters of :class:`~baselines.BaseContinualClassifier` (``hidden_units``,
        ``ce_scope``, ``lr``, ``max_epochs``, ``batch_size``, ``random_state``...).

    Attributes
    ----------
    buffer_ : ReplayBuffer
        The memory, with logits at insertion and loss scores.
    bic_scale_, bic_bias_ : float
        The fitted correction (1 and 0 until the second task ends, or with
        ``bic=False``).
    bic_mask_ : ndarray of bool, shape (n_classes,)
        Classes the correction applies to (the latest task's).
    classes_, n_features_in_, seen_mask_, task_mask_, old_mask_, n_tasks_, module_
        As in :class:`~baselines.BaseContinualClassifier`.

    References
    ----------
    P. Buzzega, M. Boschini, A. Porrello, D. Abati and S. Calderara, "Dark Experience for
    General Continual Learning: a Strong, Simple Baseline", NeurIPS 2020.
    P. Buzzega, M. Boschini, A. Porrello and S. Calderara, "Rethinking Experience Replay:
    a Bag of Tricks for Continual Learning", ICPR 2020.
    Y. Wu et al., "Large Scale Incremental Learning", CVPR 2019 (BiC).

    Examples
    --------
    >>> import numpy as np
    >>> from baselines import DERClassifier
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(120, 8)) + np.repeat(np.eye(8)[:4] * 4, 30, axis=0)
    >>> y = np.repeat([0, 1, 2, 3], 30)
    >>> clf = DERClassifier(hidden_units=16, buffer_size=40, max_epochs=20, random_state=0)
    >>> clf = clf.partial_fit(X[:60], y[:60], classes=[0, 1, 2, 3]).partial_fit(X[60:], y[60:])
    >>> clf.buffer_.logits.shape
    (40, 4)
    """

    _parameter_constraints = {
        **BaseContinualClassifier._parameter_constraints,
        "buffer_size": [Interval(numbers.Integral, 1, None, closed="left")],
        "alpha": [Interval(numbers.Real, 0, None, closed="left")],
        "beta": [Interval(numbers.Real, 0, None, closed="left")],
        "replay_batch_size": [None, Interval(numbers.Integral, 1, None, closed="left")],
        "buffer_policy": [StrOptions({"reservoir", "balanced", "loss_aware", "hybrid"})],
        "lars_weight": [Interval(numbers.Real, 0, None, closed="left")],
        "iba": ["boolean"],
        "iba_noise": [Interval(numbers.Real, 0, None, closed="left")],
        "iba_drop": [Interval(numbers.Real, 0, 1, closed="left")],
        "bic": ["boolean"],
        "bic_init_scale": [Interval(numbers.Real, None, None, closed="neither")],
        "bic_max_iter": [Interval(numbers.Integral, 1, None, closed="left")],
        "elrd": [None, Interval(numbers.Real, 0, 1, closed="right")],
    }

    def __init__(
        self,
        module=None,
        *,
        buffer_size=5000,
        alpha=0.3,
        beta=0.5,
        replay_batch_size=None,
        buffer_policy="hybrid",
        lars_weight=1.0,
        iba=True,
        iba_noise=0.1,
        iba_drop=0.1,
        bic=True,
        bic_init_scale=1.0,
        bic_max_iter=100,
        elrd=0.99999,
        scale_inputs=True,
        **kwargs,
    ):
        super().__init__(module, scale_inputs=scale_inputs, **kwargs)
        self.buffer_size = buffer_size
        self.alpha = alpha
        self.beta = beta
        self.replay_batch_size = replay_batch_size
        self.buffer_policy = buffer_policy
        self.lars_weight = lars_weight
        self.iba = iba
        self.iba_noise = iba_noise
        self.iba_drop = iba_drop
        self.bic = bic
        self.bic_init_scale = bic_init_scale
        self.bic_max_iter = bic_max_iter
        self.elrd = elrd

    def begin_task(self, X, y):
        if self.n_tasks_ == 0:
            self.buffer_ = self.make_buffer(
                self.buffer_size, self.buffer_policy, alpha=self.lars_weight
            )
            self.bic_scale_, self.bic_bias_ = 1.0, 0.0
            self.bic_mask_ = np.zeros(len(self.classes_), dtype=bool)

    def remap_classes(self, position, n_classes):
        super().remap_classes(position, n_classes)
        self.buffer_.remap_classes(position, n_classes)
        self.bic_mask_ = grow_rows(self.bic_mask_, position, n_classes)

    def _replay(self):
        """The rows of one buffer draw, augmented when IBA is on."""
        rows = self.buffer_.sample(self.replay_batch_size or self.batch_size)
        tensors = self.replay_tensors(rows)
        if self.iba:
            tensors["X"] = independent_buffer_augmentation(
                tensors["X"], self.iba_noise, self.iba_drop
            )
        tensors["index"] = rows["index"]
        return tensors

    def train_step_single(self, batch, **fit_params):
        self._set_training(True)
        if self.elrd is not None:
            self.current_lr = self.lr * self.elrd**self.buffer_.n_seen
        Xi, yi = unpack_data(batch)
        n_new = len(yi)
        draws = []
        if len(self.buffer_):
            if self.alpha > 0:
                draws.append(("mse", self._replay()))
            if self.beta > 0:
                draws.append(("ce", self._replay()))
        outputs = self.infer(torch.cat([Xi] + [d["X"] for _, d in draws]), **fit_params)
        y_pred = outputs[:n_new]
        loss = self.get_loss(y_pred, yi, X=Xi, training=True)
        start = n_new
        seen = self.seen_mask_t
        for kind, draw in draws:
            out = outputs[start : start + len(draw["y"])]
            start += len(draw["y"])
            if kind == "mse":
                loss = loss + self.alpha * F.mse_loss(out, draw["logits"])
            row_ce = masked_cross_entropy(out, draw["y"], seen, reduction="none")
            if kind == "ce":
                loss = loss + self.beta * row_ce.mean()
            self.buffer_.update_scores(draw["index"], row_ce.detach().cpu().numpy())
        loss.backward()
        with torch.no_grad():
            scores = masked_cross_entropy(y_pred, yi, seen, reduction="none")
        self.buffer_.add(
            Xi.cpu().numpy(),
            yi.cpu().numpy(),
            logits=y_pred.detach().cpu().numpy(),
            scores=scores.cpu().numpy(),
            task=self.n_tasks_,
        )
        return {"loss": loss, "y_pred": y_pred}

    def end_task(self, X, y):
        if self.bic and self.old_mask_.any():
            self.bic_mask_ = self.task_mask_ & ~self.old_mask_
            self.bic_scale_, self.bic_bias_ = self._fit_bias_correction()

    def _fit_bias_correction(self):
        """Scale and bias of the newest task's logits that minimize the buffer's CE."""
        self.module_.eval()
        rows = self.replay_tensors(self.buffer_.get(np.arange(len(self.buffer_))))
        with torch.no_grad():
            logits = self.module_(rows["X"])
        mask = torch.as_tensor(self.bic_mask_, device=logits.device)
        seen = self.seen_mask_t
        params = torch.tensor([self.bic_init_scale, 0.0], requires_grad=True)
        optimizer = torch.optim.LBFGS(
            [params], max_iter=self.bic_max_iter, line_search_fn="strong_wolfe"
        )

        def closure():
            optimizer.zero_grad()
            corrected = bias_correct(logits, mask, params[0], params[1])
            loss = masked_cross_entropy(corrected, rows["y"], seen)
            loss.backward()
            return loss

        optimizer.step(closure)
        scale, bias = params.detach().tolist()
        if not (np.isfinite(scale) and np.isfinite(bias)):
            raise FloatingPointError(
                f"DERClassifier: the BiC correction diverged (scale {scale}, bias {bias}) "
                f"in task {self.n_tasks_} (counted from 0). {_scale_hint(self._input_max)} "
                "The call was rolled back."
            )
        return scale, bias

    def predict_logits(self, X):
        logits = super().predict_logits(X)
        mask = torch.as_tensor(self.bic_mask_, device=logits.device)
        return bias_correct(logits, mask, self.bic_scale_, self.bic_bias_)
