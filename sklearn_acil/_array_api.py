"""What the analytic core needs of an array namespace beyond the array API standard.

The estimators accept any array API namespace scikit-learn dispatches to
(``sklearn.set_config(array_api_dispatch=True)``): torch on its device,
``array_api_strict``... The math functions take their namespace from their arrays
with :func:`namespace`; on numpy arrays it is the ``numpy`` module itself, so the
numpy path runs exactly the numpy (and scipy) calls it ran before, with no wrapper
in between. The few operations the standard lacks (Cholesky solves, triangular
solves, an in-place diagonal update) are here, once: on numpy they are the scipy
functions; on torch the torch ones (``torch.linalg.solve_triangular``,
``torch.cholesky_solve``), which run on the tensors' device; on any other namespace
the standard's general ``xp.linalg.solve`` stands in for a triangular solve (same
result to rounding, more flops). What scipy and scikit-learn already run on array
API inputs (``scipy.special.softmax``, ``euclidean_distances``, ``normalize``; array
API dispatch requires ``SCIPY_ARRAY_API=1``) is called directly.
"""

import numpy as np
from scipy import linalg
from scipy.linalg import lapack
from sklearn.utils._array_api import (
    _is_numpy_namespace,
    _is_xp_namespace,
    _max_precision_float_dtype,
    get_namespace,
    move_to,
)


# Namespace of each array type seen with dispatch on. scikit-learn's get_namespace
# re-checks the configuration and the libraries' versions on every call (about 60 us
# for a torch tensor, a tenth of a small call); a type's namespace never changes.
_NAMESPACE_OF_TYPE = {}


def namespace(*arrays):
    """The namespace of ``arrays``: ``numpy`` itself for numpy arrays.

    Numpy arrays (the usual input) are recognized by their type, without asking
    scikit-learn's configuration. Another array's namespace is scikit-learn's
    :func:`~sklearn.utils._array_api.get_namespace` the first time its type is
    seen with array API dispatch on (with dispatch off it is numpy), then
    remembered: a state learned with dispatch on stays in its namespace. ``None``
    entries are ignored; the arrays are assumed to share one namespace.
    """
    # A plain loop: this runs a few times per call on the numpy hot path (0.1 us).
    for array in arrays:
        if array is not None and not isinstance(array, np.ndarray):
            break
    else:
        return np
    xp = _NAMESPACE_OF_TYPE.get(type(array))
    if xp is None:
        xp, _ = get_namespace(array)
        if _is_numpy_namespace(xp):
            return np
        _NAMESPACE_OF_TYPE[type(array)] = xp
    return xp


def input_namespace(X):
    """The namespace ``validate_data`` will put an input in (numpy unless dispatch is on).

    Unlike :func:`namespace`, this follows scikit-learn's configuration at every
    call: with dispatch off a torch tensor is validated into a numpy array.
    """
    if isinstance(X, np.ndarray):
        return np
    xp, _ = get_namespace(X)
    return np if _is_numpy_namespace(xp) else xp


def device(array):
    """The device of an array (the standard's ``array.device``; ``"cpu"`` for numpy)."""
    return array.device


def state_dtype(xp, array_device):
    """The dtype of the analytic state on ``array_device``: float64, whatever the input dtype.

    The state sums every call's statistics, and a float32 recursion builds up
    rounding call after call. A device without float64 (Apple's MPS) therefore
    cannot hold the state: float32 recursions lose 5e-5 relative on W on
    well-conditioned rows and fail on clustered class-incremental streams, so
    this raises rather than silently computing in float32.
    """
    if xp is np or _max_precision_float_dtype(xp, array_device) == xp.float64:
        return xp.float64
    raise ValueError(
        f"The analytic state is float64 (float32 recursions lose accuracy), and the "
        f"device {array_device!r} of {xp.__name__} has no float64. Pass the rows on a "
        "device with float64 (e.g. the CPU)."
    )


def to_numpy(array):
    """A numpy copy on the host of an array of any namespace.

    Numpy arrays, and inputs that are not arrays (lists, data frames), are returned
    as they are.
    """
    if array is None or isinstance(array, np.ndarray) or not hasattr(array, "__dlpack__"):
        return array
    return move_to(array, xp=np, device="cpu")


def to_namespace(array, xp, array_device):
    """``array`` (numpy, or of any namespace) moved to ``xp`` on ``array_device``."""
    if xp is np:
        return to_numpy(array)
    return move_to(array, xp=xp, device=array_device)


def mask_like(mask, like):
    """A host boolean ``mask`` in the namespace and on the device of ``like``.

    ``mask`` itself for numpy; elsewhere a copy moved there (a snapshot's masks
    are read-only, which torch warns about when it wraps them).
    """
    xp = namespace(like)
    if xp is np:
        return mask
    return xp.asarray(mask.copy(), device=device(like))


def _is_torch(xp):
    return _is_xp_namespace(xp, "torch")


def add_to_diagonal(matrix, value, xp):
    """``matrix + value * I``, in place where the namespace can (numpy, torch).

    Returns the result (a new array in namespaces without in-place writes).
    """
    if xp is np:
        matrix.flat[:: matrix.shape[0] + 1] += value
        return matrix
    if _is_torch(xp):
        matrix.diagonal().add_(value)
        return matrix
    return matrix + value * xp.eye(matrix.shape[0], dtype=matrix.dtype, device=device(matrix))


def cholesky(matrix, xp, overwrite=False):
    """The lower Cholesky factor ``L`` of a symmetric positive definite matrix."""
    if xp is np:
        # LAPACK's potrf directly (through scipy's cholesky wrapper a 32 x 32 factor took
        # 15 us against 7.6), on the Fortran-ordered ``matrix.T``: its upper triangle is
        # the row-major lower one, and the upper factor's transpose is L.
        potrf = lapack.spotrf if matrix.dtype == np.float32 else lapack.dpotrf
        factor, info = potrf(matrix.T, lower=0, clean=1, overwrite_a=overwrite)
        if info > 0:
            raise np.linalg.LinAlgError(f"{info}-th leading minor of the array is not positive definite")
        return factor.T
    return xp.linalg.cholesky(matrix)


def solve_triangular(factor, rhs, xp, lower=True, transposed=False, overwrite=False):
    """``A^{-1} B`` for a triangular ``A`` (``A^T`` if ``transposed``)."""
    if xp is np:
        return linalg.solve_triangular(
            factor, rhs, lower=lower, trans="T" if transposed else "N",
            overwrite_b=overwrite, check_finite=False,
        )
    if transposed:
        factor, lower = xp.linalg.matrix_transpose(factor), not lower
    if _is_torch(xp):
        import torch

        return torch.linalg.solve_triangular(factor, rhs, upper=not lower)
    return xp.linalg.solve(factor, rhs)


def cho_factor(matrix, xp):
    """The upper Cholesky factor ``U`` of ``R = U^T U`` (what scipy's ``cho_factor`` keeps)."""
    if xp is np:
        factor, _ = linalg.cho_factor(matrix, lower=False, check_finite=False)
        return factor
    return xp.linalg.matrix_transpose(xp.linalg.cholesky(matrix))


def cho_solve(factor, rhs, xp):
    """``R^{-1} B`` from the upper factor ``U`` of :func:`cho_factor`."""
    if xp is np:
        return linalg.cho_solve((factor, False), rhs, check_finite=False)
    if _is_torch(xp):
        import torch

        return torch.cholesky_solve(rhs, factor, upper=True)
    half = solve_triangular(factor, rhs, xp, lower=False, transposed=True)
    return solve_triangular(factor, half, xp, lower=False)


def place_columns(columns, positions, n_columns, xp):
    """A ``(rows, n_columns)`` array with ``columns`` at ``positions``, zeros elsewhere.

    ``positions`` is a host integer array (sorted or not). On numpy it is a fancy
    assignment; elsewhere a ``take`` from ``columns`` padded with one zero column,
    since the standard has no integer-array assignment. Both copy values exactly.
    """
    if xp is np:
        placed = np.zeros((columns.shape[0], n_columns))
        placed[:, positions] = columns
        return placed
    source = np.full(n_columns, columns.shape[1])
    source[np.asarray(positions)] = np.arange(columns.shape[1])
    zero = xp.zeros((columns.shape[0], 1), dtype=columns.dtype, device=device(columns))
    padded = xp.concat([columns, zero], axis=1)
    return xp.take(padded, xp.asarray(source, device=device(columns)), axis=1)


def labels_at(classes, indices):
    """``classes[indices]``: in the namespace of ``indices`` when the labels are numbers.

    The array API has no string dtype: other labels come back as a host numpy array.
    """
    xp = namespace(indices)
    if xp is np:
        return classes[indices]
    if classes.dtype.kind not in "biuf":
        return classes[to_numpy(indices)]
    return xp.take(xp.asarray(classes.copy(), device=device(indices)), indices, axis=0)
