"""RanPAC (McDonnell et al., 2023): a frozen random ReLU projection and a streamed ridge classifier."""

from numbers import Integral, Real

import numpy as np
from scipy.linalg import eigh, solve
from scipy.special import softmax
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions

from ._streaming import StreamingClassifier, grow_columns

# The ridge values the authors' code searches (10^-8 .. 10^13).
_REG_GRID = 10.0 ** np.arange(-8, 14)


def _random_features(X, projection):
    """``ReLU(X W)``: the frozen random projection of RanPAC's second phase."""
    return np.maximum(X @ projection, 0.0)


def _gcv_ridge(gram, cross, n_samples, target_sq, grid):
    """Ridge weights for the value of ``grid`` of least generalized cross-validation.

    With ``G = V diag(s) V^T`` and ``B = V^T C``, the ridge weights are
    ``W = V diag(1 / (s + reg)) B``, the residual sum of squares is
    ``||Y||^2 - sum_i ||B_i||^2 (2 / (s_i + reg) - s_i / (s_i + reg)^2)`` and the
    effective degrees of freedom ``tr H = sum_i s_i / (s_i + reg)``; the GCV score
    (Golub, Heath and Wahba, 1979) is ``(RSS / n) / (1 - tr H / n)^2``. All of it needs
    only the streamed ``G``, ``C``, ``n`` and ``||Y||^2``: the choice of a stream equals
    that of the joint rows. Returns ``(weights, reg, scores)``.
    """
    eigenvalues, eigenvectors = eigh(gram, driver="evd")
    eigenvalues = np.maximum(eigenvalues, 0.0)  # G is PSD; rounding gives tiny negatives
    rotated_sq = np.einsum("ik,ik->i", *(2 * [eigenvectors.T @ cross]))
    scores = np.empty(grid.size)
    for j, reg in enumerate(grid):
        shrink = eigenvalues / (eigenvalues + reg)
        rss = target_sq - rotated_sq @ ((2.0 - shrink) / (eigenvalues + reg))
        residual_dof = 1.0 - shrink.sum() / n_samples
        # Every degree of freedom used (n <= rank): no residual left to cross-validate.
        scores[j] = max(rss, 0.0) / n_samples / residual_dof**2 if residual_dof > 1e-6 else np.inf
    best = int(np.argmin(scores))
    reg = grid[best]
    weights = eigenvectors @ ((eigenvectors.T @ cross) / (eigenvalues + reg)[:, None])
    return weights, float(reg), scores


class RanPAC(StreamingClassifier):
    """RanPAC's analytic phase: random ReLU features and a ridge classifier, streamed exactly.

    Each row ``x`` is projected by a random Gaussian matrix ``W`` (``n_features x
    n_components``, drawn once, at the first call, and frozen) and passed through a
    ReLU, ``h = max(x W, 0)``. The classifier is the ridge regression of one-hot
    targets on ``h``, ``(G + reg I)^-1 C``, with ``G = sum h h^T`` and ``C = sum h y^T``
    accumulated over the stream: a stream learned in any number of calls gives the
    weights of all its rows learned at once. ``decision_function`` gives the ridge
    outputs ``h @ coef_``, ``predict_proba`` their softmax.

    The paper's first phase (parameter-efficient fine-tuning of the backbone on the
    first task) is not part of this estimator: it receives fixed features. The paper
    uses ``n_components = 10,000``; the default here is 1024. The state grows as
    ``M^2`` (8 MB at M = 1024, 800 MB at 10,000) and a call of ``n`` rows costs
    ``O(n d M + n M^2)`` for the update plus ``O(M^3)`` for the eigendecomposition that
    chooses ``reg``: at 1024 about a hundredth of the state and of the update at 10,000,
    small enough to stream on a laptop-class CPU.

    Parameters
    ----------
    n_components : int, default=1024
        Dimension M of the random projection.
    reg : float or "gcv", default="gcv"
        The ridge ``lambda``. ``"gcv"``: chosen after every call among the authors'
        grid ``10^-8 .. 10^13`` by generalized cross-validation on the streamed state
        (the authors hold out 20 % of the current task's rows instead; GCV needs no
        rows, so the choice does not depend on how the stream was split). A float
        fixes it.
    random_state : int, RandomState instance or None, default=None
        Seeds the random projection.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted labels, declared or met.
    class_count_ : ndarray of shape (n_classes,)
        Training rows of each class (0 for a declared label not met yet).
    projection_ : ndarray of shape (n_features, n_components)
        The frozen random matrix ``W``.
    gram_ : ndarray of shape (n_components, n_components)
        ``G``, the Gram matrix of the projected rows.
    cross_ : ndarray of shape (n_components, n_classes)
        ``C``, projected rows times one-hot targets.
    coef_ : ndarray of shape (n_components, n_classes)
        Ridge weights, recomputed at the end of each call.
    reg_ : float
        The ridge value used for ``coef_``.
    gcv_scores_ : ndarray of shape (22,)
        GCV score of each grid value at the last call (only with ``reg="gcv"``).
    n_features_in_ : int
        Number of features.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Column names, when ``X`` was a DataFrame with string column names.

    See Also
    --------
    StreamingLDA : A closed-form streaming classifier on the raw features.

    References
    ----------
    McDonnell, Gong, Parvaneh, Abbasnejad and van den Hengel (2023), "RanPAC: Random
    projections and pre-trained models for continual learning", NeurIPS.

    Examples
    --------
    >>> from baselines import RanPAC
    >>> ranpac = RanPAC(n_components=64, random_state=0)
    >>> ranpac = ranpac.partial_fit([[1, 0], [2, 0.1], [1.5, -0.1]], [0, 0, 0])
    >>> ranpac = ranpac.partial_fit([[0, 1], [0.1, 2], [-0.1, 1.5]], [1, 1, 1])
    >>> ranpac.predict([[3, 0], [0, 3]])
    array([0, 1])
    """

    _parameter_constraints: dict = {
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "reg": [Interval(Real, 0, None, closed="neither"), StrOptions({"gcv"})],
        "random_state": ["random_state"],
    }

    def __init__(self, n_components=1024, reg="gcv", random_state=None):
        self.n_components = n_components
        self.reg = reg
        self.random_state = random_state

    def _update(self, X, codes, position, n_classes):
        if hasattr(self, "projection_"):
            projection = self.projection_
            gram = self.gram_
            cross = grow_columns(self.cross_, position, n_classes)
        else:
            rng = check_random_state(self.random_state)
            projection = rng.standard_normal((X.shape[1], self.n_components))
            gram = np.zeros((self.n_components, self.n_components))
            cross = np.zeros((self.n_components, n_classes))
        features = _random_features(X, projection)
        gram = gram + features.T @ features
        targets = np.zeros((codes.size, n_classes))
        targets[np.arange(codes.size), codes] = 1.0
        cross = cross + features.T @ targets
        n_samples = codes.size + (self.class_count_.sum() if hasattr(self, "class_count_") else 0)
        state = {"projection_": projection, "gram_": gram, "cross_": cross}
        if self.reg == "gcv":
            # One-hot targets: ||Y||^2 is the number of rows.
            coef, reg, scores = _gcv_ridge(gram, cross, n_samples, float(n_samples), _REG_GRID)
            state["gcv_scores_"] = scores
        else:
            reg = float(self.reg)
            regularized = gram.copy()
            regularized.flat[:: gram.shape[0] + 1] += reg
            coef = solve(regularized, cross, assume_a="pos")
        state.update(coef_=coef, reg_=reg)
        return state

    def _scores(self, X):
        # The ridge outputs max(x W, 0) @ coef_.
        return _random_features(X, self.projection_) @ self.coef_

    def predict_proba(self, X):
        """Softmax of the ridge outputs over the learned classes; 0 for the others.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query rows.

        Returns
        -------
        ndarray of shape (n_samples, n_classes)
            The row's largest entry is its confidence (max-softmax).
        """
        return softmax(self._query_scores(X), axis=1)
