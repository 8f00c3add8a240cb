"""Recursive least-squares statistics of the analytic classifier (paper Eq. 15-16), and the solve of its W.

The analytic classifier is ridge regression solved recursively. Its state is the
precision ``R = reg * I + sum_t eta_t X_t^T X_t`` (d x d) and the cross-correlation
``Q = sum_t X_t^T Y_t`` (d x C); the weights are ``W = R^{-1} Q``. Two equivalent
representations are kept here:

* the *Cholesky* form stores ``R`` and accumulates Gram products; ``W`` needs one
  Cholesky factorization of ``R`` when it is asked for;
* the *Woodbury* form stores ``K = R^{-1}`` and updates it with the matrix inversion
  lemma (Eq. 16), as the paper and the original ACIL code do; ``W = K Q``.

A stream that predicts after every call needs W after every call. The Woodbury form
then carries W along with K at O(dBC) a call (:func:`woodbury_update`), and the
Cholesky form solves it at the end of the call; either way the next prediction solves
nothing. ``solver="auto"`` picks the form from the per-call costs of both, W included
when the stream predicts (:func:`choose_form`).

Every function here is pure: it returns new arrays and never modifies its inputs, so
that an estimator whose update fails half-way keeps its previous state. Row weights
enter as ``sqrt(w) * X`` so that both forms see ``X^T diag(w) X``.

The state is float64 whatever the rows' dtype, since it sums every call. A call's big
products (the Gram product, or the Woodbury form's ``Z K``, ``Z K Z^T``,
``L^{-1} Z K`` and ``G^T G``) may run in float32 (``compute_dtype="float32"``):
their results are cast to float64 and accumulated into the float64 R or K, Q and W,
so rounding does not build up in the state as it does in a float32 recursion. The
default, ``"float64"``, runs every product in float64.

W is solved in one place, :func:`solve_weights`, at the prior ``reg * I`` that R
contains or at another one: R is the posterior precision of the weights under the
prior precision ``reg * I``, so another ``reg`` only shifts its diagonal
(:func:`shift_precision`, :func:`shift_inverse`), and one eigendecomposition of
``R - reg I`` gives W at every candidate ``reg`` at once (:func:`gram_spectrum`).
The same Cholesky factor or K gives the predictive variance ``z^T R^{-1} z`` of a
row (:func:`predictive_variance`).
"""

import functools
import math

import numpy as np
from scipy import linalg, sparse
from scipy.linalg import blas, lapack

from ._array_api import (
    add_to_diagonal,
    cho_factor,
    cho_solve,
    cholesky,
    namespace,
    place_columns,
    solve_triangular,
)
from ._array_api import device as _device

# Small work runs on one BLAS thread (_blas_threads: the policy, its thresholds, and
# `python -m tools.blas_threads_speed`, the measurement behind them).
from ._blas_threads import blas_threads, is_small_work


class RLSState:
    """Sufficient statistics of one analytic component.

    At most one of ``precision`` (R) and ``inverse`` (K = R^{-1}) is None; when
    both are set they describe the same matrix. ``weights`` is ``W = R^{-1} Q`` when
    the update that made the state computed it (a predict-ready stream), else None.
    A state is never modified once made.

    R and K may be given with only their lower triangle up to date
    (``precision_lower``, ``inverse_lower``: what the numpy updates compute,
    :func:`gram_update` and :func:`woodbury_update`, without mirroring the
    triangle, since the next call and the Cholesky solve of W read that triangle
    only). ``precision`` and ``inverse`` are then the full symmetric matrices,
    mirrored on first use and kept; ``has_precision`` and ``has_inverse`` ask
    whether one is stored without making it. Pickles hold each triangle once.
    """

    def __init__(self, precision, inverse, cross, weights=None, inverse_lower=None, precision_lower=None):
        self.cross = cross
        self.weights = weights
        # A full matrix goes in the instance dict: a plain attribute from then on,
        # not the mirroring property.
        if precision is not None:
            self.precision = precision
        if inverse is not None:
            self.inverse = inverse
        self.precision_lower = precision if precision_lower is None else precision_lower
        self.inverse_lower = inverse if inverse_lower is None else inverse_lower

    @functools.cached_property
    def precision(self):
        return _mirrored(self.precision_lower)

    @functools.cached_property
    def inverse(self):
        return _mirrored(self.inverse_lower)

    @property
    def has_precision(self):
        return self.precision_lower is not None

    @property
    def has_inverse(self):
        return self.inverse_lower is not None

    @property
    def n_features(self):
        return self.cross.shape[0]

    def arrays(self):
        """The arrays this state holds (a matrix mirrored from its triangle included, if made)."""
        stored = (
            self.precision_lower, self.__dict__.get("precision"), self.inverse_lower,
            self.__dict__.get("inverse"), self.cross, self.weights,
        )
        return [array for array in stored if array is not None]

    def replaced(self, cross=None, weights=None):
        """The same R and K (as stored) with another Q, or W (None: this state's)."""
        return RLSState(
            self.__dict__.get("precision"),
            self.__dict__.get("inverse"),
            self.cross if cross is None else cross,
            self.weights if weights is None else weights,
            inverse_lower=self.inverse_lower,
            precision_lower=self.precision_lower,
        )

    def __getstate__(self):
        # Each matrix once: its triangle, and whether that is all that is up to date.
        given = [self.__dict__.get(name) is getattr(self, f"{name}_lower") for name in ("precision", "inverse")]
        return {
            "precision_lower": self.precision_lower,
            "inverse_lower": self.inverse_lower,
            "lower_only": [not full for full in given],
            "cross": self.cross,
            "weights": self.weights,
        }

    def __setstate__(self, state):
        if "inverse_lower" not in state:
            # The layout before R and K could be stored as triangles: full matrices or None.
            state = {
                **state, "precision_lower": state.get("precision"), "inverse_lower": state.get("inverse"),
                "lower_only": [False, False],
            }
        precision_only_lower, inverse_only_lower = state["lower_only"]
        self.__init__(
            None if precision_only_lower else state["precision_lower"],
            None if inverse_only_lower else state["inverse_lower"],
            state["cross"],
            state.get("weights"),
            inverse_lower=state["inverse_lower"],
            precision_lower=state["precision_lower"],
        )

    def __repr__(self):
        stored = [
            name for name in ("precision_lower", "inverse_lower", "weights") if getattr(self, name) is not None
        ]
        return f"RLSState(n_features={self.n_features}, n_classes={self.cross.shape[1]}, stored={stored})"


def _mirrored(lower):
    """The full symmetric matrix of a lower triangle (a new array, frozen as ``lower`` is), or None."""
    if lower is None:
        return None
    full = _mirror_lower(lower.copy())
    full.setflags(write=lower.flags.writeable)
    return full


def initial_state(n_features, n_classes, reg, form, xp=np, device=None):
    """The state before any row: ``R = reg * I``, ``Q = 0``.

    ``form`` is ``"cholesky"`` (store R), ``"woodbury"`` (store K = I / reg) or
    ``"both"``: both are free here, so that ``solver="auto"`` can start in either
    form without paying a conversion. The arrays are float64 of namespace ``xp``
    on ``device``.
    """
    eye = xp.eye(n_features, dtype=xp.float64, device=device)
    cross = xp.zeros((n_features, n_classes), dtype=xp.float64, device=device)
    precision = None if form == "woodbury" else eye * reg
    inverse = None if form == "cholesky" else eye / reg
    return RLSState(precision=precision, inverse=inverse, cross=cross)


def _symmetric_inverse(matrix):
    """Inverse of a symmetric positive definite matrix through its Cholesky factor."""
    xp = namespace(matrix)
    with blas_threads(float(matrix.shape[0]) ** 3, symmetric=True, xp=xp):
        eye = xp.eye(matrix.shape[0], dtype=matrix.dtype, device=_device(matrix))
        inverse = cho_solve(cho_factor(matrix, xp), eye, xp)
    # (a + b) / 2 == (b + a) / 2 exactly: the result is exactly symmetric.
    return (inverse + inverse.T) / 2


def precision_of(state):
    """R of a state, computed from K if only K is stored."""
    if state.has_precision:
        return state.precision
    return _symmetric_inverse(state.inverse)


def inverse_of(state):
    """K = R^{-1} of a state, computed from R if only R is stored."""
    if state.has_inverse:
        return state.inverse
    return _symmetric_inverse(state.precision)


COMPUTE_DTYPES = ("float64", "float32")


def in_compute_dtype(array, compute_dtype, xp=np):
    """``array`` itself for ``"float64"``, else a float32 copy (the operand of a float32 product)."""
    if compute_dtype == "float64":
        return array
    if xp is np:
        return array.astype(np.float32)
    return xp.astype(array, xp.float32)


def _as_float64(array, xp=np):
    """A product computed in the compute dtype, as float64 (``array`` itself if it is)."""
    if xp is np:
        return array.astype(np.float64, copy=False)
    return xp.astype(array, xp.float64, copy=False)


def gram(X, compute_dtype="float64"):
    """``X^T X`` (d x d, float64) with the product in ``compute_dtype``.

    numpy computes ``X.T @ X`` with a symmetric rank-k update (in float32 too),
    which fills both triangles with the same numbers: the result is exactly
    symmetric, and stays so through the cast to float64.
    """
    xp = namespace(X)
    rows = in_compute_dtype(X, compute_dtype, xp)
    return _as_float64(rows.T @ rows, xp)


def cross_product(X, Y, compute_dtype="float64"):
    """``X^T Y`` (d x C, float64), dense ``Y`` multiplied in ``compute_dtype``.

    A scipy sparse ``Y`` (one-hot targets, B d flops) is always multiplied in
    float64: its product is too cheap to gain from float32.
    """
    if compute_dtype == "float64" or sparse.issparse(Y):
        return X.T @ Y
    xp = namespace(X)
    return _as_float64(in_compute_dtype(X, compute_dtype, xp).T @ in_compute_dtype(Y, compute_dtype, xp), xp)


def weighted_rows(X, Y, sample_weight):
    """``sqrt(w) * X`` and ``sqrt(w) * Y``: the rows both forms accumulate.

    ``Y`` may be a scipy sparse array (one-hot targets).
    """
    xp = namespace(sample_weight)
    if xp.all(sample_weight == 1.0):
        return X, Y
    root = xp.sqrt(sample_weight)[:, None]
    if sparse.issparse(Y):
        return X * root, Y.multiply(root).tocsr()
    return X * root, Y * root


def add_statistics(state, gram, cross, eta, form="cholesky"):
    """The state plus a call's sums: ``R + eta * gram`` and ``Q + cross``.

    ``gram`` (d x d) and ``cross`` (d x C) are ``X^T diag(w) X`` and
    ``X^T diag(w) Y`` of the call, however they were computed (one array, or
    chunks reduced on a cluster). The result is stored in ``form``; the Woodbury
    form costs one d x d inversion here.
    """
    precision = gram * eta
    precision += precision_of(state)
    added = RLSState(precision=precision, inverse=None, cross=state.cross + cross)
    if form == "woodbury":
        return RLSState(precision=None, inverse=inverse_of(added), cross=added.cross)
    return added


def gram_update(state, X, Y, eta, compute_dtype="float64", cross_dtype=None):
    """Cholesky form of one call: ``R + eta X^T X`` and ``Q + X^T Y`` (Eq. 15).

    ``X`` (B x d) and ``Y`` (B x C) are already weighted by ``sqrt(w)``. The cost is
    the Gram product, B d^2 flops. On numpy it is BLAS's symmetric rank-k update
    (``?syrk``) of R's lower triangle, in place in a copy of it for float64
    products, and the new R is stored as that triangle (``precision_lower``):
    its Cholesky factor reads no more (:func:`solve_weights`). Other namespaces
    add ``X.T @ X`` to the full R. The products run in ``compute_dtype``
    (:func:`gram`), ``X^T Y`` in ``cross_dtype`` (default: ``compute_dtype``);
    R and Q add in float64.
    """
    n_rows, d = X.shape
    xp = namespace(X)
    cross = state.cross + cross_product(X, Y, compute_dtype if cross_dtype is None else cross_dtype)
    flops = float(n_rows) * d * d
    with blas_threads(flops, symmetric=True, xp=xp):
        if xp is np:
            previous = state.precision_lower if state.has_precision else precision_of(state)
            if is_small_work(flops, symmetric=True):
                updated = _plus_gram_of_rows(previous, in_compute_dtype(X, compute_dtype), eta)
            else:
                # On several threads numpy's own X^T X (syrk, then its mirror, a
                # small part of this much work) runs faster than scipy's syrk
                # (measured: the docs' speed page).
                updated = gram(X, compute_dtype)
                if eta != 1.0:
                    updated *= eta
                updated += previous
            return RLSState(precision=None, inverse=None, cross=cross, precision_lower=updated)
        precision = gram(X, compute_dtype)
    if eta != 1.0:
        precision *= eta
    precision += precision_of(state)
    return RLSState(precision=precision, inverse=None, cross=cross)


def _plus_gram_of_rows(matrix, rows, alpha):
    """The lower triangle of ``matrix + alpha rows^T rows`` (numpy, d x d float64; upper one stale).

    ``?syrk`` on lower triangles only (B d^2 flops, half a general product's): in
    place in a copy of ``matrix`` for float64 ``rows``; a float32
    ``alpha rows^T rows`` is added in float64. ``rows.T`` is Fortran-ordered
    (d x B), so BLAS takes it without a copy, and the "upper" triangle of the
    Fortran-ordered ``matrix.T`` is the row-major lower one.
    """
    if rows.dtype == np.float64:
        return blas.dsyrk(alpha, rows.T, beta=1.0, c=matrix.copy().T, lower=0, overwrite_c=1).T
    return matrix + blas.ssyrk(alpha, rows.T, lower=0).T


def woodbury_update(state, X, Y, eta, compute_dtype="float64", cross_dtype=None):
    """Woodbury form of one call, the paper's Eq. 16, and W carried along if known.

    ``K <- K - eta K X^T (I_B + eta X K X^T)^{-1} X K`` and ``Q <- Q + X^T Y``, with
    ``X`` (B x d) and ``Y`` (B x C) already weighted by ``sqrt(w)``. With
    ``Z = sqrt(eta) X`` and the capacitance ``I + Z K Z^T = L L^T`` (one Cholesky
    factor, no B x B inverse), ``G = L^{-1} Z K`` gives the update as the symmetric
    product ``K - G^T G``. Cost: ``Z K`` (2 B d^2), ``Z K Z^T`` (2 B^2 d), ``G``
    (B^2 d), ``G^T G`` (B d^2).

    On numpy both d x d products are BLAS's symmetric ones on K's lower triangle
    (:func:`_rows_times_symmetric`, :func:`_minus_gram_of_rows`), and the new K is
    stored as its lower triangle (``inverse_lower``): the next call reads no more,
    and mirroring the triangle, a transposed copy of d^2 / 2 numbers, costs a
    tenth of a call at d = 384, B = 32. ``inverse`` mirrors it when something else
    asks for the full K. Other namespaces update the full, exactly symmetric K.

    For ``B <= EXPLICIT_FACTOR_INVERSE_ROWS`` the triangular solves go through the
    explicit ``L^{-1}`` (B^3 / 3 flops, then products), which OpenBLAS runs several
    times faster than its triangular solve of a small system; ``L`` is the factor
    of ``I + Z K Z^T``, whose eigenvalues are at least 1, so its inverse is as
    well conditioned as ``L`` itself.

    ``state.weights``, if known, is carried to the new state at O(dBC) instead of
    a d^2 C product: since ``K' Z^T = G^T L^{-1}``,
    ``W' = W + G^T L^{-1} (Y / sqrt(eta) - Z W)``.

    With ``compute_dtype="float32"``, ``Z K``, ``Z K Z^T``, ``G``, ``G^T G`` and the
    products of the W update run on float32 copies of ``Z``, ``K`` and the residual;
    the capacitance is factored in float64 (B^3 / 3 flops, cheap at the B this
    form is chosen for), the residual ``Y / sqrt(eta) - Z W`` is formed in float64,
    and ``K - G^T G`` and ``W + ...`` are float64.
    """
    weights = state.weights
    n_rows, d = X.shape
    xp = namespace(X)
    # On numpy K's lower triangle is all this update reads and writes.
    inverse = state.inverse_lower if xp is np and state.has_inverse else inverse_of(state)
    scaled = X if eta == 1.0 else X * math.sqrt(eta)
    computed = in_compute_dtype(scaled, compute_dtype, xp)
    with blas_threads(3.0 * n_rows * d * (d + n_rows), xp=xp):
        z_k = _rows_times_symmetric(computed, in_compute_dtype(inverse, compute_dtype, xp), xp)
        capacitance = add_to_diagonal(_as_float64(z_k @ computed.T, xp), 1.0, xp)
        factor = cholesky(capacitance, xp, overwrite=True)
        solve = _lower_solver(factor, xp, compute_dtype)
        gain = solve(z_k)
        updated = _minus_gram_of_rows(inverse, gain, xp)
        new_weights = None
        cross_dtype = compute_dtype if cross_dtype is None else cross_dtype
        if weights is not None:
            # Y dense for the residual; X^T Y then multiplies it too (2 B d C flops
            # in one product beat scipy's sparse product, ~2x slower at B = 32),
            # in float64 as the sparse product would be.
            if sparse.issparse(Y):
                Y, cross_dtype = Y.toarray(), "float64"
            residual = Y * (1.0 / math.sqrt(eta))
            residual -= scaled @ weights
            step = gain.T @ solve(in_compute_dtype(residual, compute_dtype, xp))
            new_weights = weights + _as_float64(step, xp)
    cross = state.cross + cross_product(X, Y, cross_dtype)
    if xp is np:
        return RLSState(precision=None, inverse=None, cross=cross, weights=new_weights, inverse_lower=updated)
    return RLSState(precision=None, inverse=updated, cross=cross, weights=new_weights)


def _rows_times_symmetric(rows, matrix, xp=np):
    """``rows @ matrix`` (B x d) for a symmetric ``matrix`` of which only the lower triangle is read on numpy.

    On numpy BLAS's symmetric product (``?symm``, as fast as a general one) forms
    ``matrix rows^T``; ``matrix.T`` and ``rows.T`` are Fortran-ordered views, so
    no operand is copied, and the result's transpose is the C-ordered product.
    """
    if xp is not np:
        return rows @ matrix
    symm = blas.dsymm if rows.dtype == np.float64 else blas.ssymm
    return symm(1.0, matrix.T, rows.T, lower=0).T


def _minus_gram_of_rows(matrix, rows, xp=np):
    """``matrix - rows^T rows`` for a symmetric ``matrix`` (d x d, float64), as a new array.

    On numpy only the lower triangle is computed (:func:`_plus_gram_of_rows`);
    the result's upper triangle is left stale (see :class:`RLSState`). Other
    namespaces subtract their ``rows.T @ rows``, which is exactly symmetric.
    """
    if xp is not np:
        return matrix - _as_float64(rows.T @ rows, xp)
    return _plus_gram_of_rows(matrix, rows, -1.0)


def _mirror_lower(matrix, block=32):
    """Copy the lower triangle of a square array over its upper one, in place; returns it.

    By blocks of ``block`` rows: each block of the lower triangle is copied,
    transposed, onto its mirror image, so that the copy reads and writes memory
    in runs, about as fast as ``np.triu`` alone and faster than a fancy-indexed
    copy of the triangle.
    """
    size = matrix.shape[0]
    for start in range(0, size, block):
        stop = min(start + block, size)
        matrix[start:stop, stop:] = matrix[stop:, start:stop].T
        diagonal = matrix[start:stop, start:stop]
        np.copyto(diagonal, diagonal.T, where=_strict_upper(stop - start))
    return matrix


@functools.lru_cache(maxsize=8)
def _strict_upper(size):
    """The mask of a ``size`` x ``size`` array's strict upper triangle (read-only, shared)."""
    mask = np.triu(np.ones((size, size), dtype=bool), 1)
    mask.flags.writeable = False
    return mask


# Up to this many rows a call's triangular solves multiply by the factor's explicit
# inverse, which is faster than scipy's solve_triangular up to about this size
# (measured: the docs' speed page).
EXPLICIT_FACTOR_INVERSE_ROWS = 256


def _lower_solver(factor, xp=np, compute_dtype="float64"):
    """A function ``M -> L^{-1} M`` for the lower Cholesky factor ``L`` (B x B, float64).

    On another namespace than numpy (``xp``), its own triangular solve. The
    right-hand sides are in ``compute_dtype``, and so is ``L`` (or ``L^{-1}``)
    when it is applied: the factor is float64, its application runs at the
    products' precision.
    """
    if xp is not np:
        factor = in_compute_dtype(factor, compute_dtype, xp)
        return lambda rhs: solve_triangular(factor, rhs, xp)
    if factor.shape[0] <= EXPLICIT_FACTOR_INVERSE_ROWS:
        # On the Fortran-ordered factor.T (upper): no copy; its inverse's transpose is L^{-1}.
        factor_inverse, info = lapack.dtrtri(factor.T, lower=0)
        if info == 0:
            factor_inverse = in_compute_dtype(factor_inverse.T, compute_dtype)
            return lambda rhs: factor_inverse @ rhs
    factor = in_compute_dtype(factor, compute_dtype)
    return lambda rhs: linalg.solve_triangular(factor, rhs, lower=True, check_finite=False)


def update_costs(state, n_rows, predicting=False):
    """Flop estimates of one call of ``n_rows`` rows in each form, as stored.

    The Cholesky form pays the Gram product (B d^2); the Woodbury form pays
    ``K Z^T``, ``Z K Z^T``, the capacitance factor, ``G`` and ``G^T G`` (3 B d^2 +
    3 B^2 d + B^3/3). A ``predicting`` stream needs W after the call: the Cholesky
    form then factors R and solves for W (d^3/3 + 2 d^2 C), the Woodbury form
    carries W along (4 d B C + B^2 C). Conversions are not included
    (:func:`conversion_cost`).
    """
    d, b, c = float(state.n_features), float(n_rows), float(state.cross.shape[1])
    cholesky = b * d**2
    woodbury = 3 * b * d**2 + 3 * b**2 * d + b**3 / 3
    if predicting:
        cholesky += d**3 / 3 + 2 * d**2 * c
        woodbury += 4 * d * b * c + b**2 * c
    return {"cholesky": cholesky, "woodbury": woodbury}


def conversion_cost(state, form):
    """Flops to get the matrix ``form`` stores from ``state``: 0, or a d x d inversion."""
    stored = state.has_inverse if form == "woodbury" else state.has_precision
    return 0.0 if stored else float(state.n_features) ** 3


def choose_form(state, n_rows, solver, predicting=False, horizon=1):
    """The form used for a call: ``solver`` itself, or the cheaper one for "auto".

    "auto" compares the per-call costs of :func:`update_costs` plus the conversion
    cost amortized over ``horizon`` calls. The estimator passes the number of calls
    it has learned: a stream that has run n calls is taken to run about n more, so a
    switch of form pays for itself when it saves more than its cost over the calls
    already seen (the ski-rental rule; a stream that changes its pattern switches
    after a few calls and never oscillates call by call).
    """
    if solver != "auto":
        return solver
    costs = update_costs(state, n_rows, predicting)
    horizon = max(horizon, 1)
    return min(costs, key=lambda form: costs[form] + conversion_cost(state, form) / horizon)


def update_state(state, X, Y, eta, solver, horizon=1, compute_dtype="float64", cross_dtype=None):
    """One call's update in the form ``solver`` chooses (see :func:`choose_form`).

    A state that carries its W (``state.weights``: the estimator attaches it when a
    prediction used it since the last call) marks a predict-ready stream: the
    returned state then carries its own W too (the Woodbury form updates it, the
    Cholesky form solves it), so that the next prediction solves nothing.
    ``horizon`` is passed to :func:`choose_form`; the call's products run in
    ``compute_dtype`` (W, when solved, is solved in float64), ``X^T Y`` in
    ``cross_dtype`` (default: ``compute_dtype``).
    """
    predicting = state.weights is not None
    form = choose_form(state, X.shape[0], solver, predicting, horizon)
    if form == "woodbury":
        return woodbury_update(state, X, Y, eta, compute_dtype, cross_dtype)
    updated = gram_update(state, X, Y, eta, compute_dtype, cross_dtype)
    if predicting:
        updated = updated.replaced(weights=solve_weights(updated))
    return updated


# --- W and the predictive variance, at the state's reg or another -------------------


def solve_weights(state, reg_from=0.0, reg_to=0.0, solver=None):
    """``W = (R + (reg_to - reg_from) I)^{-1} Q`` (d x C): the one solve of W.

    With no shift (the default) that is ``R^{-1} Q`` at the state's own prior, and
    a W the state carries is returned as it is. For an R that contains
    ``reg_from * I``, the shift gives the W of the same rows under the prior
    ``reg_to * I``. ``solver`` is :func:`weights_solver`'s ``(factor, inverse)``
    for these regs, when the caller keeps it for the predictive variance too;
    otherwise it is made here. ``K Q`` is a d x d by d x C product, the Cholesky
    solve two triangular solves.
    """
    if reg_from == reg_to and state.weights is not None:
        return state.weights
    factor, inverse = weights_solver(state, reg_from, reg_to) if solver is None else solver
    with _solve_threads(state, cholesky=inverse is None):
        if inverse is not None:
            return inverse @ state.cross
        return cho_solve(factor, state.cross, namespace(state.cross))


def weights_solver(state, reg_from=0.0, reg_to=0.0):
    """What solving with ``R + (reg_to - reg_from) I`` needs: ``(factor, inverse)``, one of them set.

    K when the state stores it and there is no shift or no stored R (shifted by
    one d x d solve, :func:`shift_inverse`); otherwise the upper Cholesky factor
    ``U`` of the shifted R (``R = U^T U``, as :func:`~._array_api.cho_factor`
    gives it; shifting R costs d additions, :func:`shift_precision`). On numpy
    the factor is made from R's lower triangle, all that the updates keep up to
    date. :func:`solve_weights` and :func:`predictive_variance` take it.
    """
    xp = namespace(state.cross)
    if state.has_inverse and (reg_from == reg_to or not state.has_precision):
        inverse = state.inverse
        if reg_from != reg_to:
            inverse = shift_inverse(inverse, reg_from, reg_to)
        return None, inverse
    precision = state.precision_lower if xp is np else state.precision
    if reg_from != reg_to:
        precision = shift_precision(precision, reg_from, reg_to)
    with _solve_threads(state, cholesky=True):
        if xp is np:
            return _upper_factor_of_lower(precision), None
        return cho_factor(precision, xp), None


def _solve_threads(state, cholesky):
    """The BLAS thread context of solving W: a Cholesky solve's symmetric work, or the product ``K Q``."""
    d, c = state.cross.shape
    xp = namespace(state.cross)
    if cholesky:
        return blas_threads(d**3 / 3.0 + 2.0 * d * d * c, symmetric=True, xp=xp)
    return blas_threads(2.0 * d * d * c, xp=xp)


def _upper_factor_of_lower(matrix):
    """The upper Cholesky factor of a symmetric positive definite numpy ``matrix``, read from its lower triangle.

    LAPACK's ``dpotrf`` on the Fortran-ordered ``matrix.T``, whose "upper"
    triangle is the row-major lower one: one copy of the matrix, none for its
    transpose. The result is what scipy's ``cho_factor`` keeps: ``U`` in the
    upper triangle of a Fortran-ordered array, whose other triangle the solves
    (``dpotrs``, a triangular solve of the upper factor) do not read.
    """
    factor, info = lapack.dpotrf(matrix.T, lower=0, clean=0)
    if info > 0:
        raise np.linalg.LinAlgError(f"The {info}-th leading minor of the matrix is not positive definite.")
    return factor


def predictive_variance(rows, factor=None, inverse=None):
    """``z^T R^{-1} z`` for every row ``z`` (n_samples,): the weights' posterior variance along ``z``.

    From :func:`weights_solver`'s ``factor``, the upper Cholesky factor ``U`` of
    ``R = U^T U`` (n d^2 / 2 flops by a triangular solve), or its ``inverse`` = K
    (n d^2 flops). No d x d factorization or inversion is made here.
    """
    xp = namespace(rows)
    if xp is not np:
        if inverse is not None:
            return xp.sum((rows @ inverse) * rows, axis=1)
        whitened = solve_triangular(factor, rows.T, xp, lower=False, transposed=True)
        return xp.sum(whitened * whitened, axis=0)
    if inverse is not None:
        return np.einsum("ij,ij->i", rows @ inverse, rows)
    whitened = linalg.solve_triangular(factor, rows.T, trans="T", check_finite=False)
    return np.einsum("ij,ij->j", whitened, whitened)


def shift_precision(precision, reg_from, reg_to):
    """``R + (reg_to - reg_from) I``: the precision of the same rows under another prior."""
    return add_to_diagonal(precision + 0.0, reg_to - reg_from, namespace(precision))


def shift_inverse(inverse, reg_from, reg_to):
    """``(K^{-1} + delta I)^{-1} = (I + delta K)^{-1} K`` with ``delta = reg_to - reg_from``.

    ``I + delta K`` has eigenvalues ``(lambda + reg_to) / (lambda + reg_from)``, so
    its condition number is at most ``max(reg_to / reg_from, reg_from / reg_to)``.
    """
    xp = namespace(inverse)
    system = add_to_diagonal((reg_to - reg_from) * inverse, 1.0, xp)
    if xp is np:
        shifted = linalg.solve(system, inverse, assume_a="sym", check_finite=False)
    else:
        shifted = xp.linalg.solve(system, inverse)
    return (shifted + shifted.T) / 2


def gram_spectrum(reg, precision=None, inverse=None):
    """Eigenvalues and eigenvectors of the Gram part ``G = R - reg I``: W at every reg from one decomposition.

    From ``precision`` (R) or ``inverse`` (K, whose eigenvalues are ``1 / (lambda +
    reg)``). Eigenvalues are clipped at 0: G is positive semi-definite and rounding
    must not give a candidate ``r`` a pole. With ``G = V diag(lambda) V^T``,
    ``W(r) = V diag(1 / (lambda + r)) V^T Q`` for every candidate ``r`` at once
    (:func:`weights_at_reg`: a matrix product each, no solve).

    Returns
    -------
    eigenvalues : ndarray of shape (d,)
    eigenvectors : ndarray of shape (d, d)
        Orthonormal columns.
    """
    xp = namespace(precision, inverse)
    if xp is not np:
        if precision is not None:
            values, vectors = xp.linalg.eigh(precision)
            values = values - reg
        else:
            values, vectors = xp.linalg.eigh(inverse)
            values = 1.0 / values - reg
        return xp.clip(values, min=0.0), vectors
    if precision is not None:
        values, vectors = linalg.eigh(precision, check_finite=False)
        values = values - reg
    else:
        values, vectors = linalg.eigh(inverse, check_finite=False)
        values = 1.0 / values - reg
    return np.maximum(values, 0.0), vectors


def weights_at_reg(eigenvalues, rotated_cross, reg):
    """``W(reg)`` in the eigenbasis: ``diag(1 / (lambda + reg)) V^T Q`` (d x C).

    ``V @ weights_at_reg(...)`` is ``(G + reg I)^{-1} Q``.
    """
    return rotated_cross / (eigenvalues + reg)[:, np.newaxis]


def reindex_classes(state, positions, n_classes):
    """The state with its Q (and W) columns moved to ``positions`` in a wider label set.

    The same label set (the usual streaming call) returns ``state`` itself.
    """
    if n_classes == state.cross.shape[1]:
        return state
    xp = namespace(state.cross)
    cross = place_columns(state.cross, positions, n_classes, xp)
    weights = None
    if state.weights is not None:
        weights = place_columns(state.weights, positions, n_classes, xp)
    return state.replaced(cross=cross, weights=weights)


def merge_states(first, second, reg, form):
    """The state that learned the rows of both: R adds, the ``reg * I`` counted once.

    Both states must already share one label set (same Q width and column order).
    """
    precision = precision_of(first) + precision_of(second)
    precision = add_to_diagonal(precision, -reg, namespace(precision))
    merged = RLSState(precision=precision, inverse=None, cross=first.cross + second.cross)
    if form == "woodbury":
        return RLSState(precision=None, inverse=inverse_of(merged), cross=merged.cross)
    return merged
