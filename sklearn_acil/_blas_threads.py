"""How many BLAS threads the analytic core's dense work runs on: one when it is small.

Multi-threaded OpenBLAS on small matrices spends its time synchronizing its threads
and, on a busy machine, waiting for a core; :func:`blas_threads` runs work below a
size threshold on one thread and leaves larger work to the libraries' own thread
count. The thresholds are module constants, so that a test (or a measurement,
``python -m tools.blas_threads_speed``) can set them.

Results depend on the thread count, at the rounding level only: OpenBLAS splits a
product's sums differently on one thread and on several, and the Gram update takes
another path for small work (:func:`is_small_work`). Streaming the same calls with
every threshold at infinity (one thread, the small-work paths) and at 0 (the
libraries' threads, 2 here) gave weights ``W`` that differ by at most 2.1e-11 of
their largest entry over d = 16 to 400 features, B = 8 to 1500 rows a call, three
calls, both forms, predicting or not (most in the Woodbury form, whose downdate of
K cancels digits); bit-identical where the work is too small for OpenBLAS to split.
``tests/test_blas_threads.py`` holds that difference below 1e-10.
"""

import contextlib
import math
import os
import time

import numpy as np
from threadpoolctl import ThreadpoolController

# Below these sizes (flops) dense work runs on one BLAS thread. Measured with
# `python -m benchmarks speed --thread-sweep` (1 against 2 OpenBLAS threads, alternating,
# fastest of 5) on the project's 2-core machine, shared (load average 12 to 20):
# general products (K X^T) gained from 2 threads only from about 3e8 flops (d >= 768,
# B = 256: 0.57-0.91 of the 1-thread time) and lost up to 160x below; the symmetric
# Gram product X^T X (SYRK), Cholesky factorizations and triangular solves lost on 2
# threads at almost every size measured, up to d = 1536 (Cholesky solve 1.7e9 flops:
# 1.56x slower; Gram 4.8e9 flops: 1.22x), and the streaming benchmark's Gram update at
# d = 384, B = 2048 ran 4x slower on 2 threads than on one.
SMALL_PRODUCT_FLOPS = 3e8
SMALL_SYMMETRIC_FLOPS = 2e9
# On an idle machine (load average 0.3) the sweep's symmetric work gained from 2
# threads too: the Gram product of 2048 rows from d = 384 (3e8 flops: 0.66 of the
# 1-thread time; d = 256, 1.3e8: 1.31, a loss), and the streaming benchmark's Gram
# update at d = 384, B = 2048 went from 0.63 to 0.85 of the 2-thread GEMM bound.
# Everything smaller stays on one thread even then: a call's small operations
# alternate between numpy's and scipy's OpenBLAS (each wheel ships its own), and with
# both on 2 threads their idle workers spin on the cores the other needs
# (`python -m tools.blas_threads_speed`; figures on the docs' speed page).
IDLE_SMALL_SYMMETRIC_FLOPS = 3e8

_blas_libraries = None
# (time of the reading, whether a core was idle): the load average is read at most once a second.
_idle_reading = (-math.inf, False)


def machine_has_idle_core():
    """Whether the last minute's load average leaves a core idle (``os.getloadavg``).

    Read at most once a second (a ``/proc`` read costs microseconds a call); where
    the load average is unavailable the machine is taken as busy.
    """
    global _idle_reading
    now = time.monotonic()
    if now - _idle_reading[0] >= 1.0:
        try:
            idle = os.getloadavg()[0] < (os.cpu_count() or 1)
        except OSError:
            idle = False
        _idle_reading = (now, idle)
    return _idle_reading[1]


def is_small_work(flops, symmetric=False):
    """Whether work of ``flops`` runs on one BLAS thread (see :func:`blas_threads`)."""
    if symmetric:
        return flops < (IDLE_SMALL_SYMMETRIC_FLOPS if machine_has_idle_core() else SMALL_SYMMETRIC_FLOPS)
    return flops < SMALL_PRODUCT_FLOPS


def blas_threads(flops, symmetric=False, xp=np):
    """A context running numpy's BLAS on one thread when the work is small, else a no-op.

    ``flops`` is the work's size; it is small below ``SMALL_PRODUCT_FLOPS`` for a
    general product, below ``SMALL_SYMMETRIC_FLOPS`` for ``symmetric`` work (a Gram
    product, a Cholesky factor, triangular solves), which OpenBLAS parallelizes
    worse, or below ``IDLE_SMALL_SYMMETRIC_FLOPS`` for those when the machine has
    an idle core (:func:`machine_has_idle_core`). Multi-threaded OpenBLAS on small
    matrices spends its time synchronizing its threads, and on a busy machine
    waiting for a core (figures on the documentation's speed page). Larger
    work keeps the libraries' own thread count. The BLAS libraries are found once
    with ``threadpoolctl`` (a scan of the loaded libraries); the
    context then only sets those that run more than one thread and restores them
    (about 2 us when all run one already, against 17 us for a ``threadpoolctl``
    limit). Arrays of another namespace (``xp``: torch...) keep their library's
    own threads.
    """
    global _blas_libraries
    if xp is not np or not is_small_work(flops, symmetric):
        return contextlib.nullcontext()
    if _blas_libraries is None:
        _blas_libraries = ThreadpoolController().select(user_api="blas").lib_controllers
    return _OneBlasThread(_blas_libraries)


class _OneBlasThread:
    """Runs its block with every library of ``libraries`` on one thread (a context made per use)."""

    def __init__(self, libraries):
        self._libraries = libraries
        self._restore = ()

    def __enter__(self):
        self._restore = [(library, n) for library in self._libraries if (n := library.num_threads) != 1]
        for library, _ in self._restore:
            library.set_num_threads(1)
        return self

    def __exit__(self, *exc_info):
        for library, n_threads in self._restore:
            library.set_num_threads(n_threads)
