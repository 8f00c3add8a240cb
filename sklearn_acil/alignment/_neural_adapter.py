"""Disentangled Domain Alignment (D-DA): a style-truncating bottleneck adapter.

torch is imported inside the functions that train, so that ``import sklearn_acil``
works without it; inference is plain numpy (the output path is affine).
"""

from numbers import Integral, Real

import numpy as np
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval

from ._base import _TaskAligner

__all__ = ["DisentangledDomainAdapter"]

_PARAMETER_NAMES = (
    "static_weight",
    "static_bias",
    "style_weight",
    "style_bias",
    "decoder_static_weight",
    "decoder_style_weight",
    "decoder_bias",
)


def _reference_statistics(X):
    """Task-1 mean, covariance factor and principal directions.

    Returns ``mean`` (D,), ``factor`` (r, D) with ``factor.T @ factor`` the
    population covariance (ddof=0), and ``directions`` (r, D), the orthonormal
    principal directions in decreasing order of variance, r = min(N, D).
    """
    mean = X.mean(axis=0)
    _, singular_values, directions = np.linalg.svd(
        (X - mean) / np.sqrt(X.shape[0]), full_matrices=False
    )
    return mean, singular_values[:, None] * directions, directions


def _initial_parameters(mean, directions, bottleneck, style_dim, rng):
    """First-call parameters: the static path starts as the task-1 PCA projector.

    The static encoder's rows are the task-1 principal directions, completed to
    an orthonormal set by random directions (the paper's "orthogonal bottleneck
    layer"; rows beyond D, if ``bottleneck > D``, start at zero), the static
    decoder is its transpose and the decoder bias maps the task-1 mean to itself.
    By Eckart-Young this is the best rank-``bottleneck`` affine identity on task
    1, so training starts where the identity term is smallest. The style
    encoder/decoder start small and random.
    """
    n_features = mean.shape[0]
    candidates = np.hstack([directions.T, rng.standard_normal((n_features, n_features))])
    basis = np.linalg.qr(candidates)[0].T
    static = np.zeros((bottleneck, n_features))
    n_rows = min(bottleneck, n_features)
    static[:n_rows] = basis[:n_rows]
    decoder_static = static.T.copy()
    scale = 0.1 / np.sqrt(n_features)
    params = {
        "static_weight": static,
        "static_bias": np.zeros(bottleneck),
        "style_weight": scale * rng.standard_normal((style_dim, n_features)),
        "style_bias": np.zeros(style_dim),
        "decoder_static_weight": decoder_static,
        "decoder_style_weight": scale * rng.standard_normal((n_features, style_dim)),
        "decoder_bias": mean - decoder_static @ (static @ mean),
    }
    return {name: value.astype(np.float32) for name, value in params.items()}


def _style_truncated(X, params):
    """Decoder output with the style code set to zero ("style truncation").

    ``x_out = W_dec,static (W_static x + b_static) + b_dec``: the reconstruction
    from the invariant code alone.
    """
    static = X @ params["static_weight"].T.astype(X.dtype) + params["static_bias"]
    return static @ params["decoder_static_weight"].T.astype(X.dtype) + params["decoder_bias"]


def _cross_correlation_loss(static, style, eps=1e-6):
    """Mean squared cross-correlation between static and style codes (decorrelation)."""
    static = (static - static.mean(dim=0)) / (static.std(dim=0, unbiased=False) + eps)
    style = (style - style.mean(dim=0)) / (style.std(dim=0, unbiased=False) + eps)
    return ((static.T @ style / static.shape[0]) ** 2).mean()


def _moment_matching_loss(static, reference_mean, reference_var, eps=1e-6):
    """Distance between the batch's static-code mean/std and task 1's."""
    mean_gap = (static.mean(dim=0) - reference_mean) ** 2
    std_gap = (
        (static.var(dim=0, unbiased=False) + eps).sqrt() - (reference_var + eps).sqrt()
    ) ** 2
    return mean_gap.mean() + std_gap.mean()


def _reference_terms(params, mean, factor):
    """Identity loss on task 1 and task 1's static-code moments, from its moments.

    The style-truncated path is affine, ``f(x) = A x + c``, so its mean squared
    error against the identity over the task-1 rows depends on their first two
    moments only: ``(||F A^T - F||^2 + ||A mu + c - mu||^2) / D`` with
    ``Sigma = F^T F``. Likewise the static codes of task 1 have mean
    ``W mu + b`` and variance ``diag(W Sigma W^T)``. So the adapter keeps
    ``(mu, F)`` (like the analytic state, O(D^2)) and never any task-1 row.
    """
    codes_of_factor = factor @ params["static_weight"].T
    static_mean = mean @ params["static_weight"].T + params["static_bias"]
    static_var = (codes_of_factor**2).sum(dim=0)
    spread_error = codes_of_factor @ params["decoder_static_weight"].T - factor
    mean_error = static_mean @ params["decoder_static_weight"].T + params["decoder_bias"] - mean
    identity = ((spread_error**2).sum() + (mean_error**2).sum()) / mean.shape[0]
    return identity, static_mean, static_var


def _standard_units(mean, factor):
    """Centre and scale of the standardized units the adapter trains in.

    The centre is the task-1 mean; the scale is the task-1 spread
    ``sqrt(trace(Sigma) / D)`` (the root mean square of the centred task-1 rows), 1
    when task 1 has no spread.
    """
    scale = float(np.sqrt(np.sum(np.square(factor)) / mean.shape[0]))
    return mean, (scale if scale > 0 else 1.0)


def _to_standard_units(params, center, scale):
    """Parameters of the same adapter acting on ``z = (x - center) / scale``.

    The weights do not change; the codes and the output are divided by ``scale``
    (and the output shifted by ``center``), so each bias absorbs its share of the
    centre and is divided by the scale.
    """
    out = dict(params)
    for bias, weight in (("static_bias", "static_weight"), ("style_bias", "style_weight")):
        out[bias] = (params[bias] + params[weight] @ center) / scale
    out["decoder_bias"] = (params["decoder_bias"] - center) / scale
    return out


def _from_standard_units(params, center, scale):
    """Inverse of :func:`_to_standard_units`: the adapter acting on raw rows."""
    out = dict(params)
    for bias, weight in (("static_bias", "static_weight"), ("style_bias", "style_weight")):
        out[bias] = scale * params[bias] - params[weight] @ center
    out["decoder_bias"] = center + scale * params["decoder_bias"]
    return out


def _train_adapter(
    params,
    X,
    mean,
    factor,
    *,
    is_reference,
    lambda_dis,
    lambda_id,
    lr,
    max_epochs,
    batch_size,
    seed,
    device,
):
    """Train the adapter on one call's rows with Adam; return new parameters and losses.

    Loss per minibatch: reconstruction (mean squared error of the full decoder)
    + ``lambda_dis`` * disentanglement (static/style cross-correlation, plus, for
    a later task, moment matching of the static codes to task 1's) +
    ``lambda_id`` * identity (the style-truncated path maps task-1 rows to
    themselves, computed exactly from task-1 moments).

    Training runs in standardized units (:func:`_standard_units`): rows, task-1
    moments and parameters are mapped to ``z = (x - mean_1) / spread_1`` and the
    trained parameters mapped back, so the result does not depend on the units of
    ``X`` and float32 cannot overflow on large inputs. The losses are those of the
    standardized rows. A non-finite loss or parameter raises ``FloatingPointError``.
    """
    try:
        import torch
    except ImportError as exc:
        raise ImportError(
            "DisentangledDomainAdapter trains with torch, which is not installed; "
            "install it with `pip install sklearn-acil[torch]`."
        ) from exc

    center, scale = _standard_units(mean, factor)
    standard = _to_standard_units(
        {name: value.astype(np.float64) for name, value in params.items()}, center, scale
    )
    torch_device = torch.device(device)
    generator = torch.Generator().manual_seed(seed)
    weights = {
        name: torch.tensor(value, dtype=torch.float32, device=torch_device, requires_grad=True)
        for name, value in standard.items()
    }
    optimizer = torch.optim.Adam(weights.values(), lr=lr)
    rows = torch.as_tensor((X - center) / scale, dtype=torch.float32, device=torch_device)
    mean_t = torch.zeros(mean.shape[0], dtype=torch.float32, device=torch_device)
    factor_t = torch.as_tensor(factor / scale, dtype=torch.float32, device=torch_device)
    n_rows = rows.shape[0]
    losses = {}
    for _ in range(max_epochs):
        totals = {"reconstruction": 0.0, "disentanglement": 0.0, "identity": 0.0}
        order = torch.randperm(n_rows, generator=generator).to(torch_device)
        for start in range(0, n_rows, batch_size):
            batch = rows[order[start : start + batch_size]]
            static = batch @ weights["static_weight"].T + weights["static_bias"]
            style = batch @ weights["style_weight"].T + weights["style_bias"]
            reconstruction = (
                static @ weights["decoder_static_weight"].T
                + style @ weights["decoder_style_weight"].T
                + weights["decoder_bias"]
            )
            reconstruction_loss = ((reconstruction - batch) ** 2).mean()
            identity, reference_mean, reference_var = _reference_terms(weights, mean_t, factor_t)
            disentanglement = _cross_correlation_loss(static, style)
            if not is_reference:
                disentanglement = disentanglement + _moment_matching_loss(
                    static, reference_mean, reference_var
                )
            loss = reconstruction_loss + lambda_dis * disentanglement + lambda_id * identity
            if not bool(torch.isfinite(loss)):
                raise FloatingPointError(
                    f"DisentangledDomainAdapter: the training loss became {loss.item()}. "
                    "The likely cause is the input scale or outlying rows far from task "
                    f"1's spread ({scale:.3g}, max |x| of the call: {np.abs(X).max():.3g}); "
                    "rescale the features or lower `lr`. The call changed nothing."
                )
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            share = batch.shape[0] / n_rows
            totals["reconstruction"] += share * reconstruction_loss.item()
            totals["disentanglement"] += share * disentanglement.item()
            totals["identity"] += share * identity.item()
        losses = totals
    trained = {
        name: value.detach().cpu().numpy().astype(np.float64) for name, value in weights.items()
    }
    if not all(np.isfinite(value).all() for value in trained.values()):
        raise FloatingPointError(
            "DisentangledDomainAdapter: a parameter became non-finite in training. The "
            f"likely cause is the input scale (max |x| of the call: {np.abs(X).max():.3g}); "
            "rescale the features or lower `lr`. The call changed nothing."
        )
    raw = _from_standard_units(trained, center, scale)
    return {name: value.astype(np.float32) for name, value in raw.items()}, losses


class DisentangledDomainAdapter(_TaskAligner):
    """Disentangled Domain Alignment (D-DA): split, reconstruct, truncate the style.

    An encoder splits each row into an invariant (static) code of size
    ``bottleneck``, meant to live in the ACIL-D manifold of task 1, and a style
    code; a decoder reconstructs the row from both. At every ``partial_fit``
    (task transition) the adapter is trained with Adam on the call's rows:

    - reconstruction: mean squared error of the decoder output;
    - ``lambda_dis`` * disentanglement: squared cross-correlation between static
      and style codes, plus, for tasks after the first, moment matching of the
      static codes (mean and standard deviation) to those of task 1;
    - ``lambda_id`` * identity: the style-truncated output maps task-1 rows to
      themselves.

    The output is the decoder with the style code set to zero ("style
    truncation"). As for the closed-form aligners, the first call is the
    reference and passes unchanged, later training calls are returned aligned,
    and ``transform`` is the identity unless ``inference="batch"``.

    Parameters
    ----------
    bottleneck : int, default=256
        Size of the static (invariant) code, the paper's ``d_bottleneck``.
    style_dim : int, default=32
        Size of the style code. The paper does not give it; 32 leaves the style
        room for a session's offset and gain pattern while staying much smaller
        than the static code, so it cannot carry the place content.
    lr : float, default=1e-3
        Adam learning rate (paper).
    lambda_dis : float, default=1.0
        Weight of the disentanglement term (paper).
    lambda_id : float, default=0.1
        Weight of the identity term (paper).
    max_epochs : int, default=100
        Epochs over the call's rows at each ``partial_fit`` (the paper does not
        give it).
    batch_size : int, default=2048
        Minibatch size, the paper's training batch size.
    device : str, default="cpu"
        torch device used for training.
    random_state : int, RandomState instance or None, default=None
        Seeds the initial style weights, the random completion of the bottleneck
        basis and the minibatch order. An int makes every call deterministic.
    inference : {"identity", "batch"}, default="identity"
        What ``transform`` does: pass rows unchanged (the paper evaluates
        "without adapter inference") or apply the style-truncated adapter to
        them (row by row).

    Attributes
    ----------
    reference_mean_ : ndarray of shape (n_features,)
        Task-1 mean (float64).
    reference_factor_ : ndarray of shape (min(n_samples, n_features), n_features)
        Factor ``F`` of the task-1 population covariance, ``F.T @ F`` (float64).
    static_weight_, static_bias_ : ndarray
        Static encoder, shapes (bottleneck, n_features) and (bottleneck,).
    style_weight_, style_bias_ : ndarray
        Style encoder, shapes (style_dim, n_features) and (style_dim,).
    decoder_static_weight_, decoder_style_weight_, decoder_bias_ : ndarray
        Decoder, shapes (n_features, bottleneck), (n_features, style_dim) and
        (n_features,).
    training_losses_ : list of dict
        Per call, the last epoch's mean ``reconstruction``, ``disentanglement``
        and ``identity`` losses, in standardized units (rows centred by the task-1
        mean and divided by the task-1 spread).
    n_calls_ : int
        Number of calls learned (tasks seen).
    n_features_in_ : int
        Number of features seen during the first call.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen during the first call, when they are all strings.

    See Also
    --------
    MomentAligner : Closed-form moment matching ("Vanilla DA").
    AnalyticDomainAdapter : Closed-form moment matching and geometric projection.

    Notes
    -----
    The paper describes D-DA in words only (§I, §IV); the choices made here:

    - **Linear static path, orthogonal start.** Static encoder and decoder are
      linear ("orthogonal bottleneck layer"), initialised to the task-1 PCA
      projector, the exact minimiser of the identity term at that rank. The
      style-truncated output is then affine in x, so inference is one numpy
      product and needs no torch.
    - **No stored rows.** The identity term and task 1's static-code moments are
      computed exactly from the task-1 mean and covariance factor (for an affine
      map they depend on nothing else), so the adapter keeps O(D^2) numbers and
      never a raw row, in the spirit of analytic learning.
    - **Warm start, fresh optimiser.** Each call continues from the previous
      call's weights with a new Adam state (a new task is a new landscape).
    - **Disentanglement** is the squared cross-correlation of standardised
      codes (linear decorrelation), as the paper's "linear orthogonal
      constraints" suggest; moment matching compares per-dimension mean and
      standard deviation.
    - The first call trains too (it shapes the style code on task 1), but its
      output is the identity: task 1 defines the reference manifold.
    - **Standardized training.** Every call trains on rows centred by the task-1
      mean and divided by the task-1 spread ``sqrt(trace(Sigma_1) / D)``, the
      parameters being mapped to those units and back (the adapter is affine in
      its biases, so this is exact). Multiplying all inputs by ``c`` multiplies
      the output by ``c`` and changes nothing else; on raw rows the squared
      reconstruction error overflowed float32 (NaN) from about 1e19, and the
      disentanglement term's weight relative to the others depended on the units.
      A non-finite loss raises ``FloatingPointError`` and the call changes nothing.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import DisentangledDomainAdapter
    >>> rng = np.random.default_rng(0)
    >>> task1 = rng.normal(size=(100, 8)).astype(np.float32)
    >>> task2 = task1 + 3.0
    >>> dda = DisentangledDomainAdapter(bottleneck=4, style_dim=2, max_epochs=5,
    ...                                 random_state=0)
    >>> np.array_equal(dda.partial_fit_transform(task1), task1)
    True
    >>> dda.partial_fit_transform(task2).dtype
    dtype('float32')
    """

    _parameter_constraints: dict = {
        **_TaskAligner._parameter_constraints,
        "bottleneck": [Interval(Integral, 1, None, closed="left")],
        "style_dim": [Interval(Integral, 1, None, closed="left")],
        "lr": [Interval(Real, 0, None, closed="neither")],
        "lambda_dis": [Interval(Real, 0, None, closed="left")],
        "lambda_id": [Interval(Real, 0, None, closed="left")],
        "max_epochs": [Interval(Integral, 0, None, closed="left")],
        "batch_size": [Interval(Integral, 1, None, closed="left")],
        "device": [str],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        bottleneck=256,
        style_dim=32,
        lr=1e-3,
        lambda_dis=1.0,
        lambda_id=0.1,
        max_epochs=100,
        batch_size=2048,
        device="cpu",
        random_state=None,
        inference="identity",
    ):
        self.bottleneck = bottleneck
        self.style_dim = style_dim
        self.lr = lr
        self.lambda_dis = lambda_dis
        self.lambda_id = lambda_id
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.device = device
        self.random_state = random_state
        self.inference = inference

    def _params(self):
        return {name: getattr(self, name + "_") for name in _PARAMETER_NAMES}

    def _train(self, params, X, mean, factor, is_reference, seed):
        return _train_adapter(
            params,
            X,
            mean,
            factor,
            is_reference=is_reference,
            lambda_dis=self.lambda_dis,
            lambda_id=self.lambda_id,
            lr=self.lr,
            max_epochs=self.max_epochs,
            batch_size=self.batch_size,
            seed=seed,
            device=self.device,
        )

    def _call_seed(self, n_calls):
        # One draw per call: an int random_state gives each call its own,
        # reproducible seed.
        base = check_random_state(self.random_state).randint(np.iinfo(np.int32).max)
        return (base + n_calls) % np.iinfo(np.int32).max

    def _learn_first_call(self, X, y):
        mean, factor, directions = _reference_statistics(X)
        seed = self._call_seed(0)
        params = _initial_parameters(
            mean, directions, self.bottleneck, self.style_dim, np.random.default_rng(seed)
        )
        trained, losses = self._train(params, X, mean, factor, True, seed)
        fitted = {name + "_": value for name, value in trained.items()}
        fitted.update(
            reference_mean_=mean, reference_factor_=factor, training_losses_=[losses]
        )
        return X, fitted

    def _learn_later_call(self, X, y):
        trained, losses = self._train(
            self._params(),
            X,
            self.reference_mean_,
            self.reference_factor_,
            False,
            self._call_seed(self.n_calls_),
        )
        fitted = {name + "_": value for name, value in trained.items()}
        fitted["training_losses_"] = [*self.training_losses_, losses]
        return _style_truncated(X, trained), fitted

    def _align_batch(self, X):
        return _style_truncated(X, self._params())

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.non_deterministic = self.random_state is None
        return tags
