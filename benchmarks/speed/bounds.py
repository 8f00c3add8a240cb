"""The Gram bound: the GEMM rate measured here, the rows/s it allows the Gram update, what a ratio to it means.

One call's Gram update ``X^T X`` of B rows costs ``2 B d^2`` flops counted as a
general matrix product, so a measured float64 GEMM rate bounds the update at
``rate / (2 d^2)`` rows/s (:func:`gram_bound`). The rate is measured on the same
machine in the same run as the streams it bounds, the fastest of a few products.
"""

import time

import numpy as np

from .timing import _synchronizer

__all__ = ["gemm_rate", "gram_bound"]


def gemm_rate(size=2048, repeats=3, rng=None):
    """Measured float64 GEMM rate in flop/s: best of ``repeats`` square ``size`` products.

    Two different operands, so that BLAS runs a general GEMM (``A.T @ A`` may be
    routed to SYRK, which does half the work).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    A, B = rng.normal(size=(size, size)), rng.normal(size=(size, size))
    A @ B  # warm-up: thread pool start, first-touch of the output
    best = np.inf
    for _ in range(repeats):
        started = time.perf_counter()
        A @ B
        best = min(best, time.perf_counter() - started)
    return 2.0 * size**3 / best


def gram_bound(rate, d):
    """Rows/s of the Gram update ``X^T X`` at width ``d`` that a GEMM ``rate`` (flop/s) allows.

    Examples
    --------
    >>> gram_bound(2e9, 10)
    10000000.0
    """
    return rate / (2.0 * d**2)


def _square_gemm(size, rng, device=None, settle=0.0):
    """A closure timing one ``size`` x ``size`` float64 GEMM, after ``settle`` s of rest; returns its flop/s.

    numpy's without a ``device``; else torch's on that device, synchronised.
    """
    A, B = rng.normal(size=(size, size)), rng.normal(size=(size, size))
    if device is not None:
        import torch

        A, B = torch.from_numpy(A).to(device), torch.from_numpy(B).to(device)
    synchronize = _synchronizer(device)

    def rate():
        time.sleep(settle)
        synchronize()
        started = time.perf_counter()
        A @ B
        synchronize()
        return 2.0 * size**3 / (time.perf_counter() - started)

    return rate


def _bound_reading(value):
    """What a ratio above 1 to the Gram bound means, or None for one at or below it.

    The bound counts a Gram product as a GEMM's 2 B d^2 flops; our update runs BLAS's
    symmetric rank-k update, B d^2 flops at about the GEMM rate, so ratios up to 2
    are possible. Above 2 the bound was measured too low (a busy spell). Either way
    a ratio above 1 is not counted as met: the goal is 0.8 to 1 of the bound.
    """
    if value > 2.0:
        return "above twice the bound: measurement error"
    if value > 1.0:
        return "above the bound, not counted: the symmetric update does half its flops"
    return None
