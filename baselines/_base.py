"""Shared base of the neural continual-learning baselines: a skorch classifier with a task protocol.

skorch's own ``NeuralNetClassifier.partial_fit`` runs ``max_epochs`` epochs on the call's
rows, but it ignores ``classes``, overwrites ``classes_`` with the labels of the latest call
and predicts raw column indices. :class:`BaseContinualClassifier` fixes the three, and adds
what every class-incremental method needs:

- sklearn validation (``validate_data``: ``n_features_in_``, ``feature_names_in_``, finite
  input, sklearn's error messages), labels of one type (``Mix of label input types``) and
  ``_parameter_constraints``;
- all or nothing: a call that fails, for any exception or a ``KeyboardInterrupt`` (which
  propagates: skorch's own ``partial_fit`` swallows it), leaves the estimator exactly as it
  was (:func:`rollback_on_error`); a non-finite loss or weight raises ``FloatingPointError``
  naming the likely cause (the input scale) and rolls the call back;
- a label encoder: ``classes_`` holds the real labels, sorted; the module's output ``j`` is
  ``classes_[j]``; ``predict`` returns real labels;
- a head over the declared classes (``classes`` of the first ``partial_fit`` call, the
  constructor's ``classes``, and every label met), grown when a new label arrives (the
  columns are re-indexed when it sorts between known ones);
- the masked head: logits of classes not learned yet are masked (set to ``-inf``) in the
  loss and in ``predict`` / ``predict_proba``, so they are never predicted and get
  probability 0;
- ``begin_task`` / ``end_task`` hooks around the ``max_epochs`` epochs of each call;
- determinism on the CPU: a seed drawn from ``random_state`` at the first call, one torch
  seed per call derived from it (inside ``torch.random.fork_rng``, so the caller's global
  torch generator is left alone), and a ``torch.Generator`` for the shuffling;
- float32 inside, whatever the input dtype; with ``scale_inputs`` every input is divided by
  the root mean square of the first call's rows (``input_scale_``) before anything sees it.

How a method plugs in
---------------------
Subclass :class:`BaseContinualClassifier`; give ``__init__`` the method's own parameters as
keyword arguments, store them unchanged, forward the rest (``**kwargs``) to
``super().__init__``, and extend ``_parameter_constraints``
(``{**BaseContinualClassifier._parameter_constraints, "lam": [Interval(...)]}``).
Override only what is the method's own:

``begin_task(self, X, y)`` / ``end_task(self, X, y)``
    Called before / after the epochs of every ``partial_fit`` call (from skorch's
    ``on_train_begin`` / ``on_train_end``) with the call's rows as torch tensors (float32
    ``X``, encoded int64 ``y``). They may change any state: if the call fails later, the
    rollback undoes it. Inside them, and during training,
    ``self.task_mask_`` (classes of this call), ``self.old_mask_`` (classes learned before
    this call) and ``self.seen_mask_`` (their union) are boolean numpy arrays over
    ``classes_``; ``self.n_tasks_`` counts the calls finished before this one. Typical
    uses: snapshot a teacher (``self.snapshot_module()``), fill a replay buffer
    (``self.make_buffer()`` gives a :class:`~baselines.ReplayBuffer` seeded from
    ``random_state``), compute SVD bases, calibrate a bias layer.
``get_loss(self, y_pred, y_true, X=None, training=False)``
    Loss of one batch of the call's rows. The base returns the masked cross-entropy over
    the classes chosen by ``ce_scope`` (see :meth:`new_task_loss`); extend it with
    ``super().get_loss(...) + ...`` for a regularizer that needs only the new rows (LwF).
``train_step_single(self, batch, **fit_params)``
    One optimization step (forward, loss, ``backward``; skorch then calls the optimizer).
    Override it for methods that mix replayed rows into each step (CLEAR, DER): draw them
    from the buffer, build the total loss, call ``loss.backward()`` and return
    ``{"loss": loss, "y_pred": y_pred}``. ``self.current_lr`` sets the learning rate of
    every parameter group (for schedules such as ELRD).
``initialize_module(self)``
    Builds ``self.module_`` with ``self.build_module(n_features, n_classes)``; the default
    module is :class:`MLP` (``n_features -> hidden_units -> ReLU [-> Dropout] ->
    n_classes``), a module class given as ``module`` is called as
    ``module(n_features=..., n_classes=..., **module__params)``. Modules must expose their
    last layer as ``head`` (an ``nn.Linear``): head growth and :meth:`grow_head` use it.
    Register extra trainable torch modules here, as skorch requires (set them while
    ``self.init_context_ == "module"`` so that they are trained and saved); frozen ones
    (snapshots) go through :meth:`set_frozen`.
``predict_logits(self, X)``
    Raw logits (n_rows, n_classes) of a float32 tensor at inference; the base masks them.
    Override it for inference-time corrections (BiC, logit calibration, task gates).
``remap_classes(self, position, n_classes)``
    Called after the label set grew, with the new index of each old class; extend it to
    re-index the method's own state (buffers, snapshots). The base grows ``module_.head``.

Helpers for subclasses: :func:`masked_logits`, :func:`masked_cross_entropy`,
:func:`grow_linear`, ``self.seen_mask_t`` / ``self.task_mask_t`` / ``self.old_mask_t``
(the masks as torch tensors).
"""

import copy
import numbers
from contextlib import contextmanager

import numpy as np
import torch
from skorch import NeuralNet, NeuralNetClassifier
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import (
    Interval,
    StrOptions,
    validate_parameter_constraints,
)
from sklearn.utils.multiclass import check_classification_targets, unique_labels
from sklearn.utils.validation import validate_data
from sklearn.exceptions import NotFittedError
from torch import nn
from torch.nn import functional as F

from ._buffer import ReplayBuffer
from ._streaming import grow_rows

__all__ = [
    "BaseContinualClassifier",
    "MLP",
    "grow_linear",
    "masked_cross_entropy",
    "masked_logits",
    "rollback_on_error",
]

# Instance attributes that skorch's own machinery keeps across fits; everything else that
# ends with "_" is learned state and is dropped by ``fit``.
_SKORCH_KEEP = ("history_", "initialized_", "virtual_params_", "init_context_")
_SKORCH_REGISTRIES = ("_modules", "_criteria", "_optimizers")
# Callbacks are the user's objects (skorch uses the given instances): a failed call keeps
# them, not copies of them.
_ROLLBACK_SHALLOW = ("callbacks_",)


def _is_state(name):
    """Learned attributes (``name_``) and private bookkeeping (``_name``), not parameters."""
    return name.endswith("_") or name.startswith("_")


@contextmanager
def rollback_on_error(estimator):
    """Restore the learned state of ``estimator`` if the block raises, KeyboardInterrupt too.

    The idea of the analytic core's ``rollback_on_error`` (a copy of the state, put back
    on failure), for estimators whose state changes in place: optimizers step the
    network's tensors, replay buffers overwrite their slots. So the copy is deep, taken in
    one ``copy.deepcopy`` call, which keeps shared references shared (the copied optimizer
    steps the copied parameters). Every attribute that is not a constructor parameter is
    saved: fitted ``name_`` attributes (modules, optimizer, history, buffers, snapshots,
    masks, labels, counters) and private ``_name`` bookkeeping (skorch's registries). On
    failure the attributes the block added are removed and the saved ones put back; the
    exception propagates.
    """
    state = {k: v for k, v in vars(estimator).items() if _is_state(k)}
    shallow = {k: copy.copy(state.pop(k)) for k in _ROLLBACK_SHALLOW if k in state}
    saved = {**copy.deepcopy(state), **shallow}
    try:
        yield
    except BaseException:
        attributes = vars(estimator)
        for name in [k for k in attributes if _is_state(k)]:
            del attributes[name]
        attributes.update(saved)
        raise


def root_mean_square(X):
    """``sqrt(mean(X**2))`` in float64, 1 for an all-zero ``X`` (a scale to divide by).

    The root mean square, not the features' spread: what drives an SGD step is the
    inputs' magnitude, offset included (rows of ``100 + noise`` have spread 1).
    """
    rms = float(np.sqrt(np.mean(np.square(X, dtype=np.float64)))) if np.size(X) else 0.0
    return rms if np.isfinite(rms) and rms > 0 else 1.0


def _scale_hint(X_max):
    return (
        f"The likely cause is the input scale (max |x| of the call: {X_max:.3g}); "
        "standardize the features (e.g. sklearn's StandardScaler) or lower `lr`."
    )


class MLP(nn.Module):
    """Default module: ``n_features -> hidden_units -> ReLU [-> Dropout] -> n_classes``.

    Parameters
    ----------
    n_features, n_classes : int
        Input and output widths.
    hidden_units : int or None, default=256
        Width of the hidden layer; None gives a linear classifier.
    dropout : float, default=0.0
        Dropout after the ReLU (CLEAR's 0.2); none when 0.
    """

    def __init__(self, n_features, n_classes, hidden_units=256, dropout=0.0):
        super().__init__()
        if hidden_units is None:
            self.body = nn.Identity()
            width = n_features
        else:
            layers = [nn.Linear(n_features, hidden_units), nn.ReLU()]
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
            self.body = nn.Sequential(*layers)
            width = hidden_units
        self.head = nn.Linear(width, n_classes)

    def features(self, x):
        """Input of the head (the representation that replay and gates act on)."""
        return self.body(x)

    def forward(self, x):
        return self.head(self.body(x))


def masked_logits(logits, mask):
    """Logits with the columns where ``mask`` is False set to ``-inf``.

    A softmax over the result gives those columns probability exactly 0 and no gradient.
    """
    return logits.masked_fill(~mask, float("-inf"))


def masked_cross_entropy(logits, target, mask, reduction="mean"):
    """Cross-entropy of ``target`` over the columns where ``mask`` is True only.

    Every target must lie in the mask (the caller picks the mask that contains them).
    """
    return F.cross_entropy(masked_logits(logits, mask), target, reduction=reduction)


def grow_linear(layer, position, n_out):
    """A copy of ``layer`` with ``n_out`` outputs, old output ``i`` moved to ``position[i]``.

    The new rows keep PyTorch's default initialization (drawn from the global torch
    generator, which the estimators seed per call).
    """
    wider = nn.Linear(layer.in_features, n_out, bias=layer.bias is not None)
    wider = wider.to(device=layer.weight.device, dtype=layer.weight.dtype)
    with torch.no_grad():
        wider.weight[position] = layer.weight
        if layer.bias is not None:
            wider.bias[position] = layer.bias
    return wider


class BaseContinualClassifier(NeuralNetClassifier):
    """skorch classifier whose ``partial_fit`` learns one class-incremental task.

    Read the module docstring for how a method subclass plugs in.

    Parameters
    ----------
    module : torch module class or None, default=None
        None for :class:`MLP`; otherwise called as ``module(n_features=, n_classes=,
        **module__params)`` and must expose its last ``nn.Linear`` as ``head``.
    hidden_units : int or None, default=256
        Hidden width of the default :class:`MLP` (None: linear).
    dropout : float, default=0.0
        Dropout of the default :class:`MLP`.
    scale_inputs : bool, default=False
        Divide every input (training, replay, inference) by ``input_scale_``, the root mean
        square of the first call's rows: the network then sees inputs of unit magnitude
        whatever the units of ``X``
        (multiplying all inputs by ``c > 0`` changes nothing) and plain SGD cannot be
        driven to divergence by large inputs. One scalar, so the geometry of the rows
        (directions and relative norms) is kept.
    ce_scope : {"seen", "task"}, default="seen"
        Which logits the cross-entropy on the new task's rows covers: ``"seen"``, every
        class learned so far including the current task's (Mammoth's class-IL setting,
        restricted to seen outputs); ``"task"``, only the current task's classes (the
        "labels trick" of LwF implementations and of Avalanche's ``LwF``, which leaves old
        logits to the method's own regularizer).
    criterion : torch criterion class, default=torch.nn.CrossEntropyLoss
        Kept for skorch; the base's loss is the masked cross-entropy.
    optimizer : torch optimizer class, default=torch.optim.Adam
        Re-created at the start of every task (fresh moments, and the head may have
        grown).
    lr : float, default=1e-3
        Learning rate.
    max_epochs : int, default=5
        Epochs per ``partial_fit`` call (per task).
    batch_size : int, default=128
        Rows of the current task per step.
    classes : array-like or None, default=None
        Labels declared up front (as ``classes`` of the first ``partial_fit`` call).
    train_split : None or callable, default=None
        skorch's validation split; off by default, as every row of a task is training data.
    verbose : int, default=0
        skorch's epoch log.
    random_state : int, RandomState instance or None, default=None
        Seeds the module's initialization, dropout, shuffling and the replay buffers.
    **kwargs
        Other skorch parameters (``device``, ``iterator_train__*``, ``optimizer__*``,
        ``module__*``, ``callbacks``...).

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Known labels, sorted; the module's output width.
    n_features_in_ : int
        Number of features seen at the first call.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Column names, when the first call's X had string column names.
    seen_mask_ : ndarray of bool, shape (n_classes,)
        Classes learned by some call so far.
    task_mask_ : ndarray of bool, shape (n_classes,)
        Classes of the latest call.
    old_mask_ : ndarray of bool, shape (n_classes,)
        Classes learned before the latest call.
    n_tasks_ : int
        Number of ``partial_fit`` calls learned.
    n_samples_seen_ : int
        Number of rows learned.
    input_scale_ : float
        What inputs are divided by: the root mean square of the first call's rows with
        ``scale_inputs``, else 1.
    seed_ : int
        Seed drawn from ``random_state`` at the first call; call ``t`` runs under a torch
        seed derived from ``(seed_, t)``.
    module_ : torch.nn.Module
        The trained network.

    See Also
    --------
    FineTuneClassifier, LwFClassifier, CLEARClassifier, DERClassifier : methods built on it.
    ReplayBuffer : the shared replay memory.

    Examples
    --------
    A method that adds an L2 penalty on the logits, to show where a subclass plugs in:

    >>> import numpy as np
    >>> from baselines import BaseContinualClassifier
    >>> class LogitPenalty(BaseContinualClassifier):
    ...     def get_loss(self, y_pred, y_true, X=None, training=False):
    ...         loss = super().get_loss(y_pred, y_true, X=X, training=training)
    ...         return loss + 1e-3 * y_pred[:, self.seen_mask_t].pow(2).mean()
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(90, 5)) + np.repeat(np.eye(5)[:3] * 4, 30, axis=0)
    >>> y = np.repeat(["a", "b", "c"], 30)
    >>> clf = LogitPenalty(hidden_units=16, max_epochs=10, random_state=0)
    >>> clf = clf.partial_fit(X[:60], y[:60], classes=["a", "b", "c"])
    >>> clf.classes_.tolist(), clf.seen_mask_.tolist()
    (['a', 'b', 'c'], [True, True, False])
    >>> np.unique(clf.predict(X)).tolist()
    ['a', 'b']
    """

    _parameter_constraints = {
        "module": [None, type],
        "hidden_units": [None, Interval(numbers.Integral, 1, None, closed="left")],
        "dropout": [Interval(numbers.Real, 0, 1, closed="left")],
        "scale_inputs": ["boolean"],
        "ce_scope": [StrOptions({"seen", "task"})],
        "criterion": "no_validation",
        "optimizer": "no_validation",
        "lr": [Interval(numbers.Real, 0, None, closed="neither")],
        "max_epochs": [Interval(numbers.Integral, 1, None, closed="left")],
        "batch_size": [Interval(numbers.Integral, 1, None, closed="left")],
        "classes": [None, "array-like"],
        "train_split": [None, callable],
        "verbose": ["verbose"],
        "random_state": ["random_state"],
        "iterator_train": "no_validation",
        "iterator_valid": "no_validation",
        "dataset": "no_validation",
        "callbacks": "no_validation",
        "predict_nonlinearity": "no_validation",
        "warm_start": ["boolean"],
        "device": "no_validation",
        "compile": "no_validation",
        "use_caching": "no_validation",
        "torch_load_kwargs": "no_validation",
    }

    def __init__(
        self,
        module=None,
        *,
        hidden_units=256,
        dropout=0.0,
        scale_inputs=False,
        ce_scope="seen",
        criterion=torch.nn.CrossEntropyLoss,
        optimizer=torch.optim.Adam,
        lr=1e-3,
        max_epochs=5,
        batch_size=128,
        classes=None,
        train_split=None,
        verbose=0,
        random_state=None,
        **kwargs,
    ):
        super().__init__(
            module,
            criterion=criterion,
            optimizer=optimizer,
            lr=lr,
            max_epochs=max_epochs,
            batch_size=batch_size,
            classes=classes,
            train_split=train_split,
            verbose=verbose,
            **kwargs,
        )
        self.hidden_units = hidden_units
        self.dropout = dropout
        self.scale_inputs = scale_inputs
        self.ce_scope = ce_scope
        self.random_state = random_state
        # skorch sets these three public attributes in __init__; sklearn wants nothing but
        # parameters there. Class-level defaults below give skorch the same values.
        for name in ("history_", "initialized_", "virtual_params_"):
            vars(self).pop(name, None)

    initialized_ = False
    history_ = None
    virtual_params_ = {}

    # ------------------------------------------------------------------ sklearn plumbing

    @property
    def classes_(self):
        # skorch's parent property derives classes_ from the latest call's y; here it is an
        # ordinary fitted attribute, stored in the instance dict under its own name.
        try:
            return vars(self)["classes_"]
        except KeyError:
            raise AttributeError(
                f"'{type(self).__name__}' object has no attribute 'classes_'"
            ) from None

    @classes_.setter
    def classes_(self, value):
        vars(self)["classes_"] = value

    @classes_.deleter
    def classes_(self):
        vars(self).pop("classes_", None)

    def _get_param_names(self):
        # skorch lists every instance attribute not ending with "_"; private bookkeeping
        # (``_params_to_validate``, skorch's registries) is not a parameter.
        return [
            k
            for k in vars(self)
            if not k.endswith("_") and not k.startswith("_")
        ]

    def __sklearn_is_fitted__(self):
        return "classes_" in vars(self) and "module_" in vars(self)

    def check_is_fitted(self, attributes=None, *args, **kwargs):
        if not self.__sklearn_is_fitted__():
            raise NotFittedError(
                f"This {type(self).__name__} instance is not fitted yet. Call 'fit' or "
                "'partial_fit' with appropriate arguments before using this estimator."
            )

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.sparse = False
        tags.non_deterministic = False
        return tags

    def check_data(self, X, y=None):
        # skorch's classifier infers classes_ here; labels are encoded before training.
        pass

    def _check_params(self):
        # skorch's NeuralNet defines its own ``_validate_params`` (kwargs names), which
        # hides sklearn's; call sklearn's constraint validation directly.
        validate_parameter_constraints(
            self._parameter_constraints,
            self.get_params(deep=False),
            caller_name=type(self).__name__,
        )

    # ------------------------------------------------------------------ masks and helpers

    @property
    def seen_mask_t(self):
        return torch.as_tensor(self.seen_mask_, device=self.device)

    @property
    def task_mask_t(self):
        return torch.as_tensor(self.task_mask_, device=self.device)

    @property
    def old_mask_t(self):
        return torch.as_tensor(self.old_mask_, device=self.device)

    @property
    def current_lr(self):
        return self.optimizer_.param_groups[0]["lr"]

    @current_lr.setter
    def current_lr(self, value):
        for group in self.optimizer_.param_groups:
            group["lr"] = value

    def make_buffer(self, capacity, policy="reservoir", *, stream=0, **kwargs):
        """A :class:`~baselines.ReplayBuffer` whose generator derives from ``seed_``.

        Methods with several buffers give each its own ``stream`` number, so that their
        generators are independent. Other keyword arguments go to the buffer.
        """
        seed = np.random.SeedSequence([self.seed_, 0x5EED, stream])
        return ReplayBuffer(capacity, policy, random_state=np.random.default_rng(seed), **kwargs)

    def replay_tensors(self, rows):
        """Torch tensors of the ``X``, ``y`` and ``logits`` of rows drawn from a buffer."""
        out = {
            "X": torch.as_tensor(rows["X"], device=self.device),
            "y": torch.as_tensor(rows["y"], device=self.device),
        }
        if rows["logits"] is not None:
            out["logits"] = torch.as_tensor(rows["logits"], device=self.device)
        return out

    def snapshot_module(self):
        """A frozen deep copy of ``module_`` in eval mode (teacher for distillation)."""
        teacher = copy.deepcopy(self.module_)
        teacher.eval()
        for param in teacher.parameters():
            param.requires_grad_(False)
        return teacher

    def set_frozen(self, name, module):
        """Store a frozen torch module as ``self.<name>`` (name ends with ``_``).

        skorch refuses torch modules set outside ``initialize_*``; this registers it for
        saving and device moves without handing its parameters to the optimizer.
        """
        with self._current_init_context("frozen"):
            setattr(self, name, module)

    def build_module(self, n_features, n_classes):
        """Instantiate the network for ``n_features`` inputs and ``n_classes`` outputs."""
        params = self.get_params_for("module")
        if self.module is None:
            return MLP(
                n_features, n_classes, hidden_units=self.hidden_units, dropout=self.dropout,
                **params,
            )
        return self.module(n_features=n_features, n_classes=n_classes, **params)

    def initialize_module(self):
        self.module_ = self.build_module(self.n_features_in_, len(self.classes_))
        return self

    def grow_head(self, module, position, n_classes):
        """Widen ``module.head`` to ``n_classes`` outputs, old column ``i`` to ``position[i]``."""
        module.head = grow_linear(module.head, torch.as_tensor(position), n_classes)

    def remap_classes(self, position, n_classes):
        """Hook after the label set grew; the base re-indexes the head of ``module_``."""
        self.grow_head(self.module_, position, n_classes)

    # ------------------------------------------------------------------ the task protocol

    def begin_task(self, X, y):
        """Hook before the epochs of a call (``X`` float32, ``y`` encoded, torch tensors)."""

    def end_task(self, X, y):
        """Hook after the epochs of a call (``X`` float32, ``y`` encoded, torch tensors)."""

    def new_task_loss(self, y_pred, y_true, reduction="mean"):
        """Masked cross-entropy of the current task's rows over the ``ce_scope`` classes."""
        mask = self.task_mask_t if self.ce_scope == "task" else self.seen_mask_t
        return masked_cross_entropy(y_pred, y_true, mask, reduction=reduction)

    def get_loss(self, y_pred, y_true, X=None, training=False):
        y_true = torch.as_tensor(y_true, device=y_pred.device)
        return self.new_task_loss(y_pred, y_true)

    def get_iterator(self, dataset, training=False):
        if training:
            kwargs = self.get_params_for("iterator_train")
            kwargs.setdefault("batch_size", self.batch_size)
            kwargs.setdefault("shuffle", True)
            kwargs.setdefault("generator", self._shuffle_generator)
            return self.iterator_train(dataset, **kwargs)
        return super().get_iterator(dataset, training=False)

    def _drop_state(self):
        """Forget everything learned (``fit`` starts from scratch)."""
        state = vars(self)
        for name in [k for k in state if k.endswith("_") and k not in _SKORCH_KEEP]:
            del state[name]
        for name in _SKORCH_REGISTRIES:
            state.pop(name, None)
        self.initialized_ = False

    def _declared_classes(self, y, classes, first_call):
        """The label set after this call; raises before anything is changed.

        Labels of the call, declared ``classes`` and known labels must be of one type:
        :func:`sklearn.utils.multiclass.unique_labels` rejects a mix of strings and
        numbers (``Mix of label input types (string and number)``), as the analytic
        estimators do.
        """
        parts = [np.asarray(y)]
        if classes is not None:
            parts.append(np.asarray(classes))
        if first_call and self.classes is not None:
            parts.append(np.asarray(self.classes))
        if not first_call:
            parts.append(self.classes_)
        labels = unique_labels(*parts)
        if classes is not None and not first_call:
            missing = np.setdiff1d(self.classes_, np.asarray(classes))
            if missing.size:
                raise ValueError(
                    f"`classes={classes!r}` drops labels learned before: "
                    f"{missing.tolist()!r}. The label set can only grow."
                )
        return labels

    def _partial_fit(self, X, y, classes, reset):
        self._check_params()
        first_call = reset or not self.__sklearn_is_fitted__()
        with rollback_on_error(self):
            X, y = validate_data(
                self, X, y, reset=first_call, dtype=(np.float64, np.float32)
            )
            check_classification_targets(y)
            new_classes = self._declared_classes(y, classes, first_call)
            # Kept for the error message of a call that diverges.
            self._input_max = float(np.abs(X).max()) if X.size else 0.0
            if first_call:
                validated = {
                    k: vars(self)[k]
                    for k in ("n_features_in_", "feature_names_in_")
                    if k in vars(self)
                }
                self._drop_state()
                vars(self).update(validated)
                self.seed_ = int(check_random_state(self.random_state).randint(2**31 - 1))
                self.n_tasks_ = 0
                self.n_samples_seen_ = 0
                self.input_scale_ = root_mean_square(X) if self.scale_inputs else 1.0
            Xt = self._input_tensor(X)
            seed = int(np.random.SeedSequence([self.seed_, self.n_tasks_]).generate_state(1)[0])
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                if first_call:
                    self.classes_ = new_classes
                    self.seen_mask_ = np.zeros(len(new_classes), dtype=bool)
                    self.initialize()
                elif len(new_classes) > len(self.classes_):
                    position = np.searchsorted(new_classes, self.classes_)
                    self.classes_ = new_classes
                    self.seen_mask_ = grow_rows(self.seen_mask_, position, len(new_classes))
                    self.remap_classes(position, len(new_classes))
                y_enc = np.searchsorted(self.classes_, y)
                yt = torch.as_tensor(y_enc, dtype=torch.int64, device=self.device)
                self.task_mask_ = np.bincount(y_enc, minlength=len(self.classes_)) > 0
                self.old_mask_ = self.seen_mask_.copy()
                self.seen_mask_ = self.old_mask_ | self.task_mask_
                self._initialize_optimizer()
                self._shuffle_generator = torch.Generator().manual_seed(seed)
                # begin_task / end_task run in the on_train_begin / on_train_end hooks.
                NeuralNet.partial_fit(self, Xt, yt)
            self.n_tasks_ += 1
            self.n_samples_seen_ += len(y_enc)
        return self

    def _input_tensor(self, X):
        """The validated rows as the float32 tensor every hook and the module see."""
        if self.input_scale_ != 1.0:
            X = np.divide(X, self.input_scale_, dtype=np.float64)
        X32 = np.asarray(X, dtype=np.float32)
        if not np.isfinite(X32).all():
            raise ValueError(
                "Input X has values beyond float32's range (|x| > 3.4e38), the precision "
                f"{type(self).__name__} computes in; rescale the features."
            )
        return torch.as_tensor(X32, device=self.device)

    # ------------------------------------------------------------------ skorch's hooks

    def on_train_begin(self, net, X=None, y=None, **kwargs):
        super().on_train_begin(net, X=X, y=y, **kwargs)
        self.begin_task(X, y)

    def run_single_epoch(self, iterator, training, prefix, step_fn, **fit_params):
        try:
            super().run_single_epoch(iterator, training, prefix, step_fn, **fit_params)
        except KeyboardInterrupt as interrupt:
            # skorch's partial_fit swallows KeyboardInterrupt, because its callbacks
            # (EarlyStopping) raise one in on_epoch_end to stop between epochs. One raised
            # inside an epoch is the user's Ctrl-C: on_train_end raises it again.
            self._interrupt = interrupt
            raise

    def on_batch_end(self, net, batch=None, training=False, **kwargs):
        super().on_batch_end(net, batch=batch, training=training, **kwargs)
        if not training:
            return
        loss = kwargs.get("loss")
        if loss is not None and not bool(torch.isfinite(loss)):
            raise FloatingPointError(
                f"{type(self).__name__}: the training loss became {float(loss.detach())} in "
                f"task {self.n_tasks_} (counted from 0): the network diverged. "
                f"{_scale_hint(self._input_max)} The call was rolled back."
            )
        self.check_finite_weights("after an optimizer step")

    def on_train_end(self, net, X=None, y=None, **kwargs):
        super().on_train_end(net, X=X, y=y, **kwargs)
        interrupt = vars(self).pop("_interrupt", None)
        if interrupt is not None:
            raise interrupt
        self.end_task(X, y)
        self.check_finite_weights("at the end of the task")
        del self._shuffle_generator, self._input_max

    def check_finite_weights(self, when):
        """Raise ``FloatingPointError`` if a weight of ``module_`` is NaN or infinite."""
        for name, param in self.module_.named_parameters():
            if not bool(torch.isfinite(param).all()):
                raise FloatingPointError(
                    f"{type(self).__name__}: weight {name!r} became non-finite {when} in "
                    f"task {self.n_tasks_} (counted from 0). {_scale_hint(self._input_max)} "
                    "The call was rolled back."
                )

    def partial_fit(self, X, y, classes=None):
        """Learn one task: the call's rows for ``max_epochs`` epochs.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The task's rows.
        y : array-like of shape (n_samples,)
            Their labels.
        classes : array-like of shape (n_classes,), default=None
            Labels to declare (output width). On later calls it may add labels but not
            drop any; labels in ``y`` that were never declared extend the set.

        Returns
        -------
        self : object
        """
        return self._partial_fit(X, y, classes, reset=False)

    def fit(self, X, y):
        """Drop all learned state and learn all rows as one task.

        With ``warm_start=True`` a fitted estimator instead learns the rows as one more
        task, like :meth:`partial_fit`.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : array-like of shape (n_samples,)

        Returns
        -------
        self : object
        """
        return self._partial_fit(X, y, None, reset=not self.warm_start)

    # ------------------------------------------------------------------ inference

    def predict_logits(self, X):
        """Raw logits of a float32 tensor, shape (n_rows, n_classes), in eval mode."""
        return self.forward(X, training=False)

    def _validated_logits(self, X):
        self.check_is_fitted()
        X = validate_data(self, X, reset=False, dtype=(np.float64, np.float32))
        Xt = self._input_tensor(X)
        # The DataLoader draws a base seed from the global generator even without
        # shuffling; inference must not move the caller's torch random stream.
        with torch.no_grad(), torch.random.fork_rng(devices=[]):
            logits = self.predict_logits(Xt)
        logits = masked_logits(logits, self.seen_mask_t.to(logits.device))
        # Masked columns are -inf by design; NaN or +inf anywhere is an overflow.
        if bool(torch.isnan(logits).any() | torch.isposinf(logits).any()):
            raise FloatingPointError(
                f"{type(self).__name__}: non-finite logits at inference (max |x|: "
                f"{float(np.abs(X).max()):.3g}); the input scale is far from the training "
                "data's: rescale the features."
            )
        return logits

    def predict_proba(self, X):
        """Softmax over the learned classes; classes not learned yet get 0.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        proba : ndarray of shape (n_samples, n_classes)
            Columns ordered as ``classes_``.
        """
        nonlin = self._get_predict_nonlinearity()
        return nonlin(self._validated_logits(X)).cpu().numpy()

    def predict(self, X):
        """Most probable learned class of each row (a real label).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        y_pred : ndarray of shape (n_samples,)
        """
        index = self._validated_logits(X).argmax(dim=1).cpu().numpy()
        return self.classes_[index]
