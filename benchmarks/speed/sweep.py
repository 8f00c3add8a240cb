"""The thread sweep: the dense operations of an update on one and on two BLAS threads, alternating.

Its rows are what the library's small-work thresholds (``sklearn_acil._rls``) are
read from: below some size, a second BLAS thread costs more than it brings.
"""

import time

import numpy as np

__all__ = ["thread_sweep"]


def thread_sweep(sizes=(128, 256, 384, 512, 768, 1024, 1536), rounds=5, n_classes=100, progress=True):
    """Time the dense operations of an update on 1 and on 2 BLAS threads, alternating.

    For each d: the Cholesky solve of W (``d^3/3 + 2 d^2 C`` flops), the product
    ``K X^T`` of a 256-row Woodbury step (``2 * 256 d^2``) and the Gram product of
    2048 rows (``2048 d^2``). Returns rows of ``{"d", "operation", "flops",
    "ms 1 thread", "ms 2 threads"}`` (fastest of ``rounds``), from which
    the thresholds of ``sklearn_acil._blas_threads.blas_threads`` are read.
    """
    from scipy import linalg
    from threadpoolctl import ThreadpoolController
    from tqdm.auto import tqdm

    controller = ThreadpoolController()
    rng = np.random.default_rng(2)
    rows = []
    for d in tqdm(sizes, desc="thread sweep", unit="size", disable=not progress):
        A = rng.normal(size=(d, d))
        R = A @ A.T + d * np.eye(d)
        Q = rng.normal(size=(d, n_classes))
        X256, X2048 = rng.normal(size=(256, d)), rng.normal(size=(2048, d))
        operations = {
            "Cholesky solve of W": (lambda: linalg.cho_solve(linalg.cho_factor(R), Q), d**3 / 3 + 2 * d * d * n_classes),
            "K X^T (B=256)": (lambda: R @ X256.T, 2.0 * 256 * d * d),
            "Gram X^T X (B=2048)": (lambda: X2048.T @ X2048, 2048.0 * d * d),
        }
        for operation, (run, flops) in operations.items():
            best = {1: np.inf, 2: np.inf}
            for _ in range(rounds):
                for n_threads in (1, 2):
                    with controller.limit(limits=n_threads, user_api="blas"):
                        started = time.perf_counter()
                        run()
                        best[n_threads] = min(best[n_threads], time.perf_counter() - started)
            rows.append({"d": d, "operation": operation, "flops": flops, "ms 1 thread": 1e3 * best[1], "ms 2 threads": 1e3 * best[2]})
    return rows
