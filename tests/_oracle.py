"""The analytic classifier's closed form, written from the paper's equations with numpy alone.

An oracle that shares no code with the package: no ``sklearn_acil`` import, no scipy,
no scikit-learn. A bug inside the package's own ``soft_targets``, ``teacher_logits`` or
``eta_gmm`` would leave an oracle built from those functions in agreement with the
estimator; this one would not agree. Test modules import it by name
(``from _oracle import ...``), as they import ``_streams``.

What it computes, for rows ``X`` split into calls, with row weights ``w``:

* the teacher of each call (Eq. 7-9): ridge on the call's L2-normalized rows and the
  one-hot targets of the call's classes (those with rows of positive weight),
  ``R = 0.1 I + X^T diag(w) X``, ``eps = 1e-5 Tr(R) / D``,
  ``W_t = (R + eps I)^{-1} X^T diag(w) Y``, logits ``kappa * x @ W_t / ||W_t||``;
* the targets: ``softmax(S)`` with ``S = logits / T``, or the unscented mix (Eq. 10-11)
  ``l1(0.6 softmax(S) + 0.2 softmax(S + a std(S)) + 0.2 softmax(S - a std(S)))`` with the
  weighted population std over the call's rows, placed in the call's class columns;
* the Gram factor (Eq. 12-14): ``eta = eta_gmm * eta_hinf`` with
  ``eta_gmm = 1 + 0.25 / (1 + 0.5 C_known / C)`` (``C_known`` after the call) and
  ``eta_hinf = 1 - gamma^-2``;
* per component ``k`` of a frozen partition (responsibilities
  ``softmax_k(-||z - c_k||^2 / (T_base (N + delta)))``, all ones for one component):
  ``R_k = reg I + sum_t eta_t Z_t^T diag(w gamma_k) Z_t`` and
  ``Q_k = sum_t Z_t^T diag(w gamma_k) Y_t`` (Eq. 15), ``W_k = R_k^{-1} Q_k``;
* the single-component logits (Eq. 17): ``kappa * l2(z) @ l2cols(W)``, 0 for classes
  not learned.
"""

from dataclasses import dataclass

import numpy as np

TEACHER_REG = 0.1
EPS_STABLE = 1e-5


@dataclass
class Params:
    """The estimator parameters the closed form depends on (AnalyticClassifier's names)."""

    reg: float = 0.1
    teacher: bool = False
    unscented: bool = False
    unscented_alpha: float = 0.6
    temperature: float = 2.0
    hinf_gamma: float | None = None
    gmm_scaling: bool = False
    T_base: float = 0.01
    delta: float = 1.0
    kappa: float = 16.0

    @classmethod
    def of(cls, est):
        """The parameters of a fitted or unfitted AnalyticClassifier."""
        params = est.get_params()
        return cls(
            reg=params["reg"],
            teacher=params["targets"] == "teacher" or params["unscented"],
            unscented=params["unscented"],
            unscented_alpha=params["unscented_alpha"],
            temperature=params["temperature"],
            hinf_gamma=params["hinf_gamma"],
            gmm_scaling=params["gmm_scaling"],
            T_base=params["T_base"],
            delta=params["delta"],
            kappa=params["kappa"],
        )


def l2_rows(X):
    norms = np.sqrt((X * X).sum(axis=1, keepdims=True))
    return X / np.where(norms == 0.0, 1.0, norms)


def l2_columns(W):
    norms = np.sqrt((W * W).sum(axis=0, keepdims=True))
    return W / np.where(norms == 0.0, 1.0, norms)


def softmax(S):
    exp = np.exp(S - S.max(axis=1, keepdims=True))
    return exp / exp.sum(axis=1, keepdims=True)


def teacher_logits(X, labels, weights, kappa):
    """Eq. 7-9 on one call: the call's classes (positive weight) and the teacher's logits."""
    Xn = l2_rows(X)
    classes = np.unique(labels[weights > 0])
    Y = (labels[:, None] == classes[None, :]).astype(float)
    precision = TEACHER_REG * np.eye(X.shape[1]) + Xn.T @ (weights[:, None] * Xn)
    precision += EPS_STABLE * np.trace(precision) / X.shape[1] * np.eye(X.shape[1])
    W = np.linalg.solve(precision, Xn.T @ (weights[:, None] * Y))
    return classes, kappa * Xn @ l2_columns(W)


def call_targets(X, labels, weights, classes, params):
    """Targets of one call over the full label set ``classes`` (B x C)."""
    if not params.teacher:
        return (labels[:, None] == classes[None, :]).astype(float)
    call_classes, logits = teacher_logits(X, labels, weights, params.kappa)
    S = logits / params.temperature
    if params.unscented:
        mean = (weights[:, None] * S).sum(axis=0) / weights.sum()
        std = np.sqrt((weights[:, None] * (S - mean) ** 2).sum(axis=0) / weights.sum())
        spread = params.unscented_alpha * std
        local = 0.6 * softmax(S) + 0.2 * softmax(S + spread) + 0.2 * softmax(S - spread)
        local /= local.sum(axis=1, keepdims=True)
    else:
        local = softmax(S)
    targets = np.zeros((len(labels), len(classes)))
    targets[:, np.searchsorted(classes, call_classes)] = local
    return targets


def call_eta(params, n_known, n_total):
    eta = 1.0
    if params.gmm_scaling:
        eta *= 1.0 + 0.25 / (1.0 + 0.5 * n_known / n_total)
    if params.hinf_gamma is not None:
        eta *= 1.0 - params.hinf_gamma**-2
    return eta


def responsibilities(Z, centers, params):
    if len(centers) == 1:
        return np.ones((len(Z), 1))
    squared = ((Z[:, None, :] - centers[None, :, :]) ** 2).sum(axis=2)
    return softmax(-squared / (params.T_base * (len(centers) + params.delta)))


def component_statistics(X, Z, y, calls, params, classes, centers, weights=None):
    """``(R_k, Q_k)`` of every component after the calls, and the learned-class mask.

    ``X`` are the teacher's rows, ``Z`` the student's (already projected, not yet
    normalized), ``calls`` a list of row-index arrays in call order.
    """
    weights = np.ones(len(y)) if weights is None else np.asarray(weights, dtype=float)
    Z = l2_rows(Z)
    gamma = responsibilities(Z, centers, params)
    d = Z.shape[1]
    precision = [params.reg * np.eye(d) for _ in range(gamma.shape[1])]
    cross = [np.zeros((d, len(classes))) for _ in range(gamma.shape[1])]
    learned = np.zeros(len(classes), dtype=bool)
    for rows in calls:
        w = weights[rows]
        learned |= np.isin(classes, y[rows][w > 0])
        targets = call_targets(X[rows], y[rows], w, classes, params)
        eta = call_eta(params, learned.sum(), len(classes))
        for k in range(gamma.shape[1]):
            wk = (w * gamma[rows, k])[:, None]
            precision[k] += eta * Z[rows].T @ (wk * Z[rows])
            cross[k] += Z[rows].T @ (wk * targets)
    return precision, cross, learned


def single_component_logits(Z_probe, precision, cross, learned, kappa):
    """Eq. 17 with ``W = R^{-1} Q``: cosine logits, 0 for classes not learned."""
    W = np.linalg.solve(precision, cross)
    logits = kappa * l2_rows(Z_probe) @ l2_columns(W)
    logits[:, ~learned] = 0.0
    return logits
