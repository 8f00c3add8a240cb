"""The public ACIL code's forms of the update, the contestants we are compared with.

:func:`naive_woodbury_step` is Eq. 16 as the public code writes it, in numpy (an
explicit B x B inverse per call, ``K`` and ``Q`` kept); :class:`PublicRecursiveForm`
is the public code's whole recursive form, ``K`` and ``W`` kept ready to predict, in
torch (float64 or float32, on any torch device).
"""

import numpy as np

__all__ = ["naive_woodbury_step", "PublicRecursiveForm"]


def naive_woodbury_step(K, Q, X, Y):
    """One call of Eq. 16 as the public ACIL code writes it: an explicit B x B inverse.

    ``K`` is the inverse precision ``R^{-1}`` (d x d), ``Q`` the cross-correlation
    (d x C); rows of ``X`` are L2-normalized first, as Eq. 15-16 do. Returns the
    updated ``(K, Q)``; cost ``O(B d^2 + B^2 d + B^3)`` per call against the Gram
    form's ``O(B d^2)``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X, Y = rng.normal(size=(5, 3)), np.eye(2)[[0, 1, 0, 1, 1]]
    >>> K, Q = naive_woodbury_step(np.eye(3) / 0.1, np.zeros((3, 2)), X, Y)
    >>> Xn = X / np.linalg.norm(X, axis=1, keepdims=True)
    >>> bool(np.allclose(K, np.linalg.inv(0.1 * np.eye(3) + Xn.T @ Xn)))
    True
    """
    X = X / np.linalg.norm(X, axis=1, keepdims=True)
    KX = K @ X.T
    inner = np.linalg.inv(np.eye(X.shape[0]) + X @ KX)
    K = K - KX @ inner @ KX.T
    return K, Q + X.T @ Y


class PublicRecursiveForm:
    """The public ACIL code's recursive form, re-implemented in torch from its description.

    The public code (ZHUANGHP/Analytic-continual-learning, ``RecursiveLinear.fit``)
    keeps ``K = R^{-1}`` and ``W`` and, for every batch, inverts the B x B matrix
    ``I + X K X^T`` explicitly, updates ``K`` with it (Eq. 16) and updates ``W`` with
    the new ``K``: ``W += K X^T (Y - X W)``. So its model is ready to predict after
    every batch. Its ``K X^T Gamma X K`` written left to right costs one more d^3 product
    a batch; this re-implementation groups it as ``(K X^T) (Gamma (X K))``, the cheaper
    reading, so that the comparison does not flatter us. ``dtype`` is
    ``torch.float64`` (the public code's default) or ``torch.float32``; ``device``
    is the torch device of its state (default: torch's default device).

    Examples
    --------
    >>> import numpy as np, torch
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(6, 3))
    >>> X /= np.linalg.norm(X, axis=1, keepdims=True)
    >>> Y = np.eye(2)[[0, 1, 0, 1, 1, 0]]
    >>> form = PublicRecursiveForm(3, 2, dtype=torch.float64)
    >>> form.partial_fit(torch.from_numpy(X[:4]), torch.from_numpy(Y[:4]))
    >>> form.partial_fit(torch.from_numpy(X[4:]), torch.from_numpy(Y[4:]))
    >>> ridge = np.linalg.solve(0.1 * np.eye(3) + X.T @ X, X.T @ Y)
    >>> bool(np.allclose(form.weights.numpy(), ridge))
    True
    """

    def __init__(self, n_features, n_classes, reg=0.1, dtype=None, device=None):
        import torch

        self._torch = torch
        dtype = torch.float64 if dtype is None else dtype
        self.inverse = torch.eye(n_features, dtype=dtype, device=device) / reg
        self.weights = torch.zeros((n_features, n_classes), dtype=dtype, device=device)
        self._eyes = {}

    def partial_fit(self, X, Y):
        """One batch: ``X`` (B x d, L2-normalized rows) and ``Y`` (B x C) tensors of the form's dtype."""
        torch = self._torch
        n_rows = X.shape[0]
        if n_rows not in self._eyes:
            self._eyes[n_rows] = torch.eye(n_rows, dtype=X.dtype, device=X.device)
        K = self.inverse
        gamma = torch.inverse(self._eyes[n_rows] + X @ K @ X.T)
        k_xt = K @ X.T
        K -= k_xt @ (gamma @ k_xt.T)
        self.weights += K @ X.T @ (Y - X @ self.weights)

    def decision_function(self, X):
        """``X @ W``: the form's logits."""
        return X @ self.weights
