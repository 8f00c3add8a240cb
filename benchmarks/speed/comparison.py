"""``python -m benchmarks speed``: streaming throughput and memory of the analytic update (SPEC §6).

Everything is measured in one run on the same machine, so that the ratios mean
something even when the machine is busy. Two parts:

The single-configuration table (:func:`measure`, SPEC §6):

- the float64 GEMM rate (square matrix product, best of a few repeats) and the bound
  it puts on the Gram update ``X^T X`` of one call, ``rows/s = rate / (2 d^2)``;
- rows/s (fastest call) of ``AnalyticClassifier.partial_fit`` for each solver (one-hot targets, the
  core update), and of the full SLAM variant for scale;
- rows/s of the naive form of Eq. 16, `naive_woodbury_step` (an explicit B x B
  inverse per call);
- rows/s of refitting ``RidgeClassifier`` on all rows so far after every call, and of
  ``SGDClassifier.partial_fit``;
- tracemalloc's peak while streaming 10^4 .. 10^6 rows through ``partial_fit`` (flat
  is the goal: the state is O(d^2 + dC), whatever the number of rows).

The side-by-side comparison with the public ACIL code's form (:func:`side_by_side`,
SPEC §6 second round): at several (d, B) and thread counts, our ``auto``
(``partial_fit`` only), our ``auto`` and ``woodbury`` predict-ready (``partial_fit``
then a one-row ``decision_function``), our ``auto`` predict-ready with
``compute_dtype="float32"`` (float32 products, float64 state; compared with the
public form in float32), and the public code's form re-implemented in
torch (:class:`PublicRecursiveForm`, float64 and float32), contestants alternating
turn by turn in one process, the GEMM rate measured in every round; the peak
resident memory of each form over a stream, each in a fresh process.

On a GPU (``--device cuda``, :func:`side_by_side` with ``device=``), the same
comparison runs on the device alone: our ``auto`` fed torch tensors on it with
``array_api_dispatch`` on (float64 and float32 inputs, the state float64 as SPEC
§6 asks), the public form on it in float64 and float32, the Gram bound from the
device's float64 GEMM rate; every timed turn ends with a device synchronisation.
"""

import argparse
import concurrent.futures
import json
import logging
import math
import multiprocessing
import os
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

__all__ = [
    "naive_woodbury_step",
    "PublicRecursiveForm",
    "gemm_rate",
    "measure",
    "side_by_side",
    "cuda_available",
    "thread_sweep",
    "render",
    "missed_targets",
    "main",
]

DEFAULT_CONFIGS = ((384, 2048), (1024, 2048), (384, 256), (384, 32))

logger = logging.getLogger(__name__)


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


class _Batches:
    """A small pool of generated batches, cycled: generation stays out of the timings."""

    def __init__(self, d, batch, n_classes, pool=4, seed=0):
        rng = np.random.default_rng(seed)
        centers = rng.normal(size=(n_classes, d))
        self.items = []
        for _ in range(pool):
            y = rng.integers(0, n_classes, size=batch)
            self.items.append((centers[y] + rng.normal(size=(batch, d)), y))
        self.classes = np.arange(n_classes)

    def __call__(self, i):
        return self.items[i % len(self.items)]


def _rows_per_second(step, batches, n_calls, warmup=1):
    """Rows/s of the fastest of ``n_calls`` timed calls (after ``warmup`` untimed ones).

    The fastest call estimates what the code does on a quiet machine: on a shared one,
    the other calls absorb the interruptions. The GEMM rate is measured the same way.
    """
    for i in range(warmup):
        step(*batches(i))
    best = 0.0
    for i in range(n_calls):
        X, y = batches(warmup + i)
        started = time.perf_counter()
        step(X, y)
        best = max(best, y.size / (time.perf_counter() - started))
    return best


def _analytic_rate(estimator, batches, n_calls):
    def step(X, y):
        estimator.partial_fit(X, y, classes=batches.classes)

    return _rows_per_second(step, batches, n_calls)


def _naive_rate(batches, n_calls, d, n_classes, reg=0.1):
    state = {"K": np.eye(d) / reg, "Q": np.zeros((d, n_classes))}

    def step(X, y):
        state["K"], state["Q"] = naive_woodbury_step(state["K"], state["Q"], X, np.eye(n_classes)[y])

    return _rows_per_second(step, batches, n_calls)


def _ridge_refit_rate(batches, n_calls):
    """Rows streamed per second of wall time when every call refits on all rows so far.

    A refit's cost grows with the rows seen, so this is total rows over total time
    (not a best call).
    """
    from sklearn.linear_model import RidgeClassifier

    seen_X, seen_y = [], []
    started = time.perf_counter()
    for i in range(n_calls):
        X, y = batches(i)
        seen_X.append(X)
        seen_y.append(y)
        RidgeClassifier(alpha=0.1).fit(np.concatenate(seen_X), np.concatenate(seen_y))
    return sum(y.size for y in seen_y) / (time.perf_counter() - started)


def _sgd_rate(batches, n_calls):
    from sklearn.linear_model import SGDClassifier

    model = SGDClassifier(random_state=0)

    def step(X, y):
        model.partial_fit(X, y, classes=batches.classes)

    return _rows_per_second(step, batches, n_calls)


def _streamed_peak(make_estimator, batches, n_rows):
    """tracemalloc peak (bytes) while streaming ``n_rows`` rows through ``partial_fit``."""
    estimator = make_estimator()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        streamed, i = 0, 0
        while streamed < n_rows:
            X, y = batches(i)
            take = min(y.size, n_rows - streamed)
            estimator.partial_fit(X[:take], y[:take], classes=batches.classes)
            streamed += take
            i += 1
        estimator.predict(X[:1])  # the lazy W solve belongs to the state's footprint
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def measure(d=384, batch=2048, n_classes=100, n_calls=20, slow_calls=3, memory_rows=(10**4, 10**5, 10**6), gemm_size=2048):
    """Run every measurement; returns a JSON-ready dict (see the module docstring)."""
    from sklearn_acil import AnalyticClassifier, make_variant

    batches = _Batches(d, batch, n_classes)
    rates = [gemm_rate(gemm_size)]
    rows = []

    def add(name, rows_per_s, note=""):
        logger.info("%s: %.0f rows/s", name, rows_per_s)
        rows.append({"method": name, "rows_per_s": rows_per_s, "note": note})
        # The GEMM rate is measured again after every method and the best kept,
        # so that a busy spell during the first measurement cannot lower the bound.
        rates.append(gemm_rate(gemm_size, repeats=1))

    for solver in ("cholesky", "woodbury", "auto"):
        calls = slow_calls if solver == "woodbury" and batch > d else n_calls
        estimator = AnalyticClassifier(solver=solver, targets="onehot", random_state=0)
        add(f"AnalyticClassifier.partial_fit (solver={solver!r})", _analytic_rate(estimator, batches, calls), "one-hot targets")
    add("naive Eq. 16 (explicit B x B inverse)", _naive_rate(batches, slow_calls, d, n_classes), "public ACIL code's form")
    add(
        "SLAM partial_fit (teacher, unscented, K=8, H-inf)",
        _analytic_rate(make_variant("slam", random_state=0), batches, max(slow_calls, n_calls // 4)),
        "for scale: teacher fit per call",
    )
    add("RidgeClassifier refit on all rows so far", _ridge_refit_rate(batches, slow_calls), f"{slow_calls} calls, total rows / total time")
    add("SGDClassifier.partial_fit", _sgd_rate(batches, n_calls), "one epoch per call")

    rate = max(rates)
    bound = rate / (2.0 * d**2)
    for row in rows:
        row["ratio_to_gram_bound"] = row["rows_per_s"] / bound
    auto = next(r["rows_per_s"] for r in rows if "'auto'" in r["method"])
    naive = next(r["rows_per_s"] for r in rows if r["method"].startswith("naive"))
    logger.info("tracemalloc peak while streaming %s rows", ", ".join(f"{n:g}" for n in memory_rows))
    memory = [
        {
            "rows_streamed": int(n),
            "peak_mb": _streamed_peak(lambda: AnalyticClassifier(targets="onehot", random_state=0), batches, n) / 2**20,
        }
        for n in memory_rows
    ]
    peaks = [m["peak_mb"] for m in memory]
    growth = max(peaks) / min(peaks) - 1.0
    return {
        "config": {"d": d, "batch": batch, "n_classes": n_classes, "n_calls": n_calls, "slow_calls": slow_calls},
        "gemm_flops_per_s": rate,
        "gram_bound_rows_per_s": bound,
        "throughput": rows,
        "memory": memory,
        "targets": {
            "auto_over_gram_bound": auto / bound,
            "auto_over_gram_bound_min": 0.8,
            "auto_over_naive": auto / naive,
            "auto_over_naive_min": 20.0,
            "memory_growth": growth,
            "memory_growth_max": 0.05,
        },
    }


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


class _Stream:
    """A small pool of generated batches for one (d, B), cycled; each form's inputs made once.

    Our estimators get the raw rows (they validate and normalize them inside the
    timed call); the public form gets them already L2-normalized and as torch
    tensors with one-hot targets, so its timings hold its update only. With a
    torch ``device``, every tensor is made on it before any timing, our raw rows
    and labels too (:meth:`raw_tensors`).
    """

    def __init__(self, d, batch, n_classes, pool=4, seed=0, device=None):
        self.raw = _Batches(d, batch, n_classes, pool=pool, seed=seed)
        self.classes = self.raw.classes
        self.device = device
        self._tensors = {}
        self._raw_tensors = {}

    def tensors(self, dtype):
        if dtype not in self._tensors:
            import torch

            items = []
            for X, y in self.raw.items:
                X = X / np.linalg.norm(X, axis=1, keepdims=True)
                Y = np.eye(len(self.classes))[y]
                items.append(
                    (torch.from_numpy(X).to(self.device, dtype), torch.from_numpy(Y).to(self.device, dtype))
                )
            self._tensors[dtype] = items
        return self._tensors[dtype]

    def raw_tensors(self, dtype):
        """The raw rows as ``dtype`` tensors and the labels as int64 tensors, on the device."""
        if dtype not in self._raw_tensors:
            import torch

            self._raw_tensors[dtype] = [
                (torch.from_numpy(X).to(self.device, dtype), torch.from_numpy(y).to(self.device))
                for X, y in self.raw.items
            ]
        return self._raw_tensors[dtype]


def _ours(solver, predict_ready, compute_dtype="float64"):
    def make(stream, n_classes):
        from sklearn_acil import AnalyticClassifier

        estimator = AnalyticClassifier(solver=solver, targets="onehot", compute_dtype=compute_dtype)

        def step(i):
            X, y = stream.raw(i)
            estimator.partial_fit(X, y, classes=stream.classes)
            if predict_ready:
                estimator.decision_function(X[:1])

        step.estimator = estimator  # what the contestant streams into, for inspection
        return step

    return make


def _public(dtype_name):
    def make(stream, n_classes):
        import torch

        dtype = getattr(torch, dtype_name)
        form = PublicRecursiveForm(stream.raw.items[0][0].shape[1], n_classes, dtype=dtype, device=stream.device)
        items = stream.tensors(dtype)

        def step(i):
            X, Y = items[i % len(items)]
            form.partial_fit(X, Y)
            form.decision_function(X[:1])

        return step

    return make


def _ours_on_device(solver, predict_ready, dtype_name, compute_dtype="float64"):
    """Our estimator fed torch tensors on the stream's device (array_api_dispatch is on)."""

    def make(stream, n_classes):
        import torch

        from sklearn_acil import AnalyticClassifier

        estimator = AnalyticClassifier(solver=solver, targets="onehot", compute_dtype=compute_dtype)
        items = stream.raw_tensors(getattr(torch, dtype_name))

        def step(i):
            X, y = items[i % len(items)]
            estimator.partial_fit(X, y, classes=stream.classes)
            if predict_ready:
                estimator.decision_function(X[:1])

        return step

    return make


# name -> (maker, needs torch). "predict-ready": the model can predict after every call.
CONTESTANTS = {
    "ours auto": (_ours("auto", predict_ready=False), False),
    "ours auto, predict-ready": (_ours("auto", predict_ready=True), False),
    "ours woodbury, predict-ready": (_ours("woodbury", predict_ready=True), False),
    "ours auto, predict-ready, float32 compute": (_ours("auto", predict_ready=True, compute_dtype="float32"), False),
    "public form float64": (_public("float64"), True),
    "public form float32": (_public("float32"), True),
}
OURS_READY, PUBLIC_F64, PUBLIC_F32 = "ours auto, predict-ready", "public form float64", "public form float32"
OURS_READY_F32 = "ours auto, predict-ready, float32 input"
# compute_dtype="float32": float32 products, float64 state. Its goal (issue 17) is
# twice the public form's float32 rate.
OURS_READY_F32_COMPUTE = "ours auto, predict-ready, float32 compute"
F32_COMPUTE_GOAL = 2.0

# The contestants of a run on a torch device (all need torch): every input is a
# tensor on the device, ours with array_api_dispatch on. Ours keeps a float64
# state for float32 input (SPEC §6), so its float32 row differs in the input only.
DEVICE_CONTESTANTS = {
    "ours auto": (_ours_on_device("auto", predict_ready=False, dtype_name="float64"), True),
    OURS_READY: (_ours_on_device("auto", predict_ready=True, dtype_name="float64"), True),
    OURS_READY_F32: (_ours_on_device("auto", predict_ready=True, dtype_name="float32"), True),
    OURS_READY_F32_COMPUTE: (
        _ours_on_device("auto", predict_ready=True, dtype_name="float64", compute_dtype="float32"),
        True,
    ),
    PUBLIC_F64: (_public("float64"), True),
    PUBLIC_F32: (_public("float32"), True),
}


def _torch_available():
    import importlib.util

    return importlib.util.find_spec("torch") is not None


# Seconds of rest before each timed turn. A multi-threaded BLAS or OpenMP pool keeps
# its idle workers spinning for a while after its last operation (OpenBLAS's default
# is 2^28 cycles, about 0.1 s); without the rest they take the cores of the next
# contestant, which uses another pool (numpy's, scipy's and torch's are three): on 2
# threads at d = 384, B = 2048, one call's Gram product took 5 to 59 ms instead of
# 4 to 9 ms, and "ours auto" came out at 0.57 of the Gram bound instead of 0.9.
SETTLE_SECONDS = 0.2
# Seconds of untimed calls after the rest: the first calls after a rest run on a cold
# core (at d = 384, B = 32, a turn after the rest and a single untimed call measured
# about 0.65 of the rate of a running stream).
WARM_UP_SECONDS = 0.1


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


def _synchronizer(device):
    """A callable that waits for the device's queued work (a no-op off CUDA)."""
    if device is None:
        return lambda: None
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        return lambda: torch.cuda.synchronize(device)
    return lambda: None


def cuda_available():
    """True when torch is installed and sees a CUDA GPU."""
    import importlib.util

    if importlib.util.find_spec("torch") is None:
        return False
    import torch

    return torch.cuda.is_available()


def _side_by_side_config(
    d, batch, names, n_classes, rounds, turn_rows, gemm, progress, contestants=None, device=None, settle=SETTLE_SECONDS
):
    """Best rows/s of each contestant and the best GEMM rate, alternating turn by turn.

    A turn rests ``settle`` seconds (so that the previous contestant's idle
    threads have stopped spinning), makes untimed calls for :data:`WARM_UP_SECONDS`
    after it (one call at least, and only that one without a rest), then runs
    ``ceil(turn_rows / B)`` calls of one contestant timed as a whole (up to the
    device's synchronisation, on a GPU): the steady state of a running stream. The
    contestants' order rotates from round to round so that none is always first.
    Every contestant keeps streaming into its own state across rounds, after one
    untimed warm-up turn (so that ``auto`` has settled on its form).
    """
    contestants = CONTESTANTS if contestants is None else contestants
    stream = _Stream(d, batch, n_classes, device=device)
    calls = max(1, math.ceil(turn_rows / batch))
    steps = {name: contestants[name][0](stream, n_classes) for name in names}
    counters = dict.fromkeys(names, 0)
    synchronize = _synchronizer(device)

    def step(name):
        steps[name](counters[name])
        counters[name] += 1

    def turn(name):
        time.sleep(settle)
        # Untimed calls after a rest (one at least): caches and clock back to a running stream's.
        warm_until = time.perf_counter() + (WARM_UP_SECONDS if settle else 0.0)
        step(name)
        while time.perf_counter() < warm_until:
            step(name)
        synchronize()
        started = time.perf_counter()
        for _ in range(calls):
            step(name)
        synchronize()
        return calls * batch / (time.perf_counter() - started)

    for name in names:
        turn(name)
    best = dict.fromkeys(names, 0.0)
    best_rate = 0.0
    for r in range(rounds):
        order = names[r % len(names) :] + names[: r % len(names)]
        for name in order:
            best[name] = max(best[name], turn(name))
        best_rate = max(best_rate, gemm())
        progress.update(1)
    return best, best_rate, calls


def side_by_side(
    configs=DEFAULT_CONFIGS,
    threads=(1, 2),
    n_classes=100,
    rounds=5,
    turn_rows=2048,
    gemm_size=2048,
    memory=(1024, 2048, 50),
    progress=True,
    device=None,
    settle=SETTLE_SECONDS,
):
    """Our streaming paths against the public ACIL code's form, at every (d, B) and thread count.

    Parameters
    ----------
    configs : sequence of (d, B)
        Input widths and rows per call.
    threads : sequence of int
        BLAS, OpenMP and torch thread counts to run each configuration with.
    n_classes : int
        Width of the one-hot targets (C).
    rounds : int
        Timed turns of each contestant; the fastest turn counts.
    turn_rows : int
        Rows per turn (a turn is ``ceil(turn_rows / B)`` calls).
    gemm_size : int
        Side of the square float64 GEMM timed once every round: its best rate
        gives the Gram bound ``rate / (2 d^2)`` of the same configuration.
    memory : (d, B, n_calls) or None
        Peak resident memory of each form over ``n_calls`` calls, each in a fresh
        process; None skips it.
    progress : bool
        Show a progress bar on stderr.
    device : str or None
        None (default): our estimators on numpy, the public form in torch on the
        CPU. A torch device (``"cuda"``, or ``"cpu"`` to exercise the path): the
        :data:`DEVICE_CONTESTANTS`, every input a tensor on that device, ours with
        ``array_api_dispatch`` on; the GEMM rate is the device's; ``memory`` is
        not measured (peak resident memory says nothing of a device's).
    settle : float
        Seconds of rest before each timed turn and GEMM (:data:`SETTLE_SECONDS`).

    Returns
    -------
    result : dict
        JSON-ready: ``rows`` (one per configuration and thread count, with rows/s
        of every contestant, the Gram bound and the ratios), ``memory`` and
        ``contestants``.
    """
    from tqdm.auto import tqdm

    from .._threads import limited_threads

    if device is not None:
        import sklearn
        import torch  # noqa: F401  (imported first, so that limited_threads limits it too)

        contestants, names, memory = DEVICE_CONTESTANTS, list(DEVICE_CONTESTANTS), None
        dispatch = sklearn.config_context(array_api_dispatch=True)
    else:
        import contextlib

        contestants, dispatch = CONTESTANTS, contextlib.nullcontext()
        names = [name for name, (_, torch_needed) in CONTESTANTS.items() if _torch_available() or not torch_needed]
        if len(names) < len(CONTESTANTS):
            logger.warning("torch is not installed: the public form's columns are left out.")
        else:
            import torch  # noqa: F401  (imported first, so that limited_threads limits it too)
    rng = np.random.default_rng(1)
    gemm = _square_gemm(gemm_size, rng, device=device, settle=settle)
    rows = []
    bar = tqdm(total=len(threads) * len(configs) * rounds, desc="speed, side by side", unit="round", disable=not progress)
    with bar, dispatch:
        for n_threads in threads:
            with limited_threads(n_threads):
                for d, batch in configs:
                    bar.set_postfix_str(f"threads={n_threads} d={d} B={batch}")
                    best, rate, calls = _side_by_side_config(
                        d, batch, names, n_classes, rounds, turn_rows, gemm, bar, contestants, device, settle
                    )
                    rows.append(_side_by_side_row(d, batch, n_threads, calls, best, rate))
    config = {
        "n_classes": n_classes, "rounds": rounds, "turn_rows": turn_rows, "gemm_size": gemm_size, "settle": settle,
        "warm_up": WARM_UP_SECONDS if settle else 0.0,
    }
    if device is not None:
        config["device"] = str(device)
    result = {
        "config": config,
        "contestants": names,
        "rows": rows,
        "memory": None,
    }
    if memory is not None:
        result["memory"] = peak_memory(*memory, names=names, n_classes=n_classes)
    return result


def _side_by_side_row(d, batch, n_threads, calls, best, rate):
    bound = rate / (2.0 * d**2)
    row = {"d": d, "batch": batch, "threads": n_threads, "calls_per_turn": calls}
    row.update({f"{name} rows/s": value for name, value in best.items()})
    row["gram_bound_rows_per_s"] = bound
    row["gemm_flops_per_s"] = rate
    row["auto / gram bound"] = best["ours auto"] / bound
    for public in (PUBLIC_F64, PUBLIC_F32):
        if public in best:
            row[f"predict-ready / {public}"] = best[OURS_READY] / best[public]
    if OURS_READY_F32 in best:
        row[f"predict-ready float32 input / {PUBLIC_F32}"] = best[OURS_READY_F32] / best[PUBLIC_F32]
    if OURS_READY_F32_COMPUTE in best:
        row[f"float32 compute / {OURS_READY}"] = best[OURS_READY_F32_COMPUTE] / best[OURS_READY]
        if PUBLIC_F32 in best:
            row[f"predict-ready float32 compute / {PUBLIC_F32}"] = best[OURS_READY_F32_COMPUTE] / best[PUBLIC_F32]
    return row


def _peak_rss_of(name, d, batch, n_calls, n_classes):
    """Peak resident memory (MB) added by ``n_calls`` calls of contestant ``name`` (run in a fresh process).

    The peak is reset after the inputs are made (``/proc/self/clear_refs``), so the
    number is the stream's working set: the state and each call's temporaries, in
    numpy and torch alike.
    """
    from .._threads import limited_threads

    if CONTESTANTS[name][1]:
        import torch  # noqa: F401
    with limited_threads(1):
        stream = _Stream(d, batch, n_classes)
        if CONTESTANTS[name][1]:
            stream.tensors(getattr(__import__("torch"), name.split()[-1]))
        step = CONTESTANTS[name][0](stream, n_classes)
        before = _proc_status_kb("VmRSS")
        with open("/proc/self/clear_refs", "w", encoding="ascii") as refs:
            refs.write("5")
        for i in range(n_calls):
            step(i)
        return (_proc_status_kb("VmHWM") - before) / 1024.0


def _proc_status_kb(field):
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise KeyError(field)


def peak_memory(d, batch, n_calls, names=None, n_classes=100):
    """Peak resident memory of each contestant over ``n_calls`` calls at (d, B), one fresh process each.

    Returns a list of ``{"contestant", "d", "batch", "calls", "peak_mb"}``, or an
    empty list where ``/proc/self/clear_refs`` is missing (not Linux).
    """
    from pathlib import Path as _Path

    if not _Path("/proc/self/clear_refs").exists():
        logger.warning("No /proc/self/clear_refs here: peak memory is not measured.")
        return []
    names = list(CONTESTANTS) if names is None else names
    measured = []
    context = multiprocessing.get_context("spawn")
    for name in names:
        logger.info("peak memory of %s over %d calls at d=%d, B=%d", name, n_calls, d, batch)
        with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
            peak = pool.submit(_peak_rss_of, name, d, batch, n_calls, n_classes).result()
        measured.append({"contestant": name, "d": d, "batch": batch, "calls": n_calls, "peak_mb": peak})
    return measured


def thread_sweep(sizes=(128, 256, 384, 512, 768, 1024, 1536), rounds=5, n_classes=100, progress=True):
    """Time the dense operations of an update on 1 and on 2 BLAS threads, alternating.

    For each d: the Cholesky solve of W (``d^3/3 + 2 d^2 C`` flops), the product
    ``K X^T`` of a 256-row Woodbury step (``2 * 256 d^2``) and the Gram product of
    2048 rows (``2048 d^2``). Returns rows of ``{"d", "operation", "flops",
    "ms 1 thread", "ms 2 threads"}`` (fastest of ``rounds``), from which
    the thresholds of ``sklearn_acil._rls.blas_threads`` are read.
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


def _ratio_cell(value, goal):
    return f"{value:.2f} ({'met' if value >= goal else 'NO'})"


def _bound_reading(value):
    """What a ratio above 1 to the Gram bound means, or None for one at or below it.

    The bound counts a Gram product as a GEMM's 2 B d^2 flops; our update runs BLAS's
    symmetric rank-k update, B d^2 flops at about the GEMM rate, so ratios up to 2
    are possible. Above 2 the bound was measured too low (a busy spell). Either way
    a ratio above 1 is not counted as met (issue 17).
    """
    if value > 2.0:
        return "above twice the bound: measurement error"
    if value > 1.0:
        return "above the bound, not counted: the symmetric update does half its flops"
    return None


def _bound_cell(value, goal=None):
    reading = _bound_reading(value)
    if reading:
        return f"{value:.2f} ({reading})"
    if goal is None:
        return f"{value:.2f}"
    return f"{value:.2f} ({'met' if value >= goal else 'NO'})"


def render_side_by_side(result):
    """The side-by-side comparison as Markdown: rows/s, ratios and the targets."""
    import pandas as pd

    names = result["contestants"]
    rows = result["rows"]
    speed = pd.DataFrame(
        [
            {
                "d": r["d"],
                "B": r["batch"],
                "threads": r["threads"],
                **{name: f"{r[name + ' rows/s']:,.0f}" for name in names},
                "Gram bound": f"{r['gram_bound_rows_per_s']:,.0f}",
            }
            for r in rows
        ]
    )
    ratios = []
    for r in rows:
        line = {"d": r["d"], "B": r["batch"], "threads": r["threads"]}
        if f"predict-ready / {PUBLIC_F64}" in r:
            line["predict-ready / public f64 (goal >= 2)"] = _ratio_cell(r[f"predict-ready / {PUBLIC_F64}"], 2.0)
            line["predict-ready / public f32 (goal >= 1)"] = _ratio_cell(r[f"predict-ready / {PUBLIC_F32}"], 1.0)
        if f"predict-ready float32 input / {PUBLIC_F32}" in r:
            line["predict-ready f32 input / public f32"] = f"{r[f'predict-ready float32 input / {PUBLIC_F32}']:.2f}"
        if f"predict-ready float32 compute / {PUBLIC_F32}" in r:
            line[f"predict-ready f32 compute / public f32 (goal >= {F32_COMPUTE_GOAL:g})"] = _ratio_cell(
                r[f"predict-ready float32 compute / {PUBLIC_F32}"], F32_COMPUTE_GOAL
            )
        if f"float32 compute / {OURS_READY}" in r:
            line["f32 compute / f64, predict-ready"] = f"{r[f'float32 compute / {OURS_READY}']:.2f}"
        goal = 0.8 if (r["d"], r["batch"]) == (384, 2048) else None
        line["auto / Gram bound (goal >= 0.8 at 384, 2048)"] = _bound_cell(r["auto / gram bound"], goal)
        ratios.append(line)
    ratios = pd.DataFrame(ratios).fillna("")
    c = result["config"]
    where = (
        f"on {c['device']}: every input a torch tensor there, ours with array_api_dispatch on; "
        if c.get("device")
        else ""
    )
    lines = [
        f"Side by side with the public ACIL code's form ({where}C={c['n_classes']}, float64 state unless named; "
        f"fastest of {c['rounds']} alternating turns of about {c['turn_rows']} rows, each after "
        f"{c.get('settle', 0.0):g} s of rest and {c.get('warm_up', 0.0):g} s of untimed calls; "
        "predict-ready = partial_fit, then decision_function on one row; float32 compute = "
        "compute_dtype='float32', float32 products into the float64 state):",
        "",
        "Rows/s:",
        "",
        speed.to_markdown(index=False),
        "",
        "Ratios (the Gram bound is the GEMM rate measured in the same rounds, over 2 d^2: a Gram product "
        "counted as a GEMM; the symmetric one does half those flops):",
        "",
        ratios.to_markdown(index=False),
    ]
    if result.get("memory"):
        memory = pd.DataFrame(result["memory"])
        memory["peak_mb"] = memory["peak_mb"].round(1)
        lines += ["", "Peak resident memory over a stream (fresh process each; inputs made before the peak is reset):", ""]
        lines.append(memory.to_markdown(index=False))
        peaks = {m["contestant"]: m["peak_mb"] for m in result["memory"]}
        if OURS_READY in peaks and PUBLIC_F32 in peaks:
            met = "met" if peaks[OURS_READY] <= peaks[PUBLIC_F32] else "NO"
            lines += ["", f"Peak memory, ours predict-ready against the public form in float32: "
                      f"{peaks[OURS_READY]:.1f} MB against {peaks[PUBLIC_F32]:.1f} MB (goal: no more): {met}."]
    return "\n".join(lines)


def render_thread_sweep(rows):
    """The thread sweep as Markdown."""
    import pandas as pd

    table = pd.DataFrame(rows)
    table["flops"] = table["flops"].map(lambda v: f"{v:.2g}")
    table["2 threads / 1 thread"] = (table["ms 2 threads"] / table["ms 1 thread"]).round(2)
    return "One against two BLAS threads (fastest of alternating runs, ms):\n\n" + table.round(3).to_markdown(index=False)


def _met(value, limit, above=True):
    return "yes" if (value >= limit if above else value <= limit) else "NO"


def _bound_met(value, limit):
    """A ratio to the Gram bound, met or not; above 1, why not counted (:func:`_bound_reading`)."""
    return _bound_reading(value) or _met(value, limit)


def render(result):
    """The speed report as Markdown (tables and target checks)."""
    import pandas as pd

    c = result["config"]
    t = result["targets"]
    throughput = pd.DataFrame(result["throughput"])
    throughput["rows_per_s"] = throughput["rows_per_s"].round(0).astype(int)
    throughput["ratio_to_gram_bound"] = throughput["ratio_to_gram_bound"].map(lambda v: f"{v:.3g}")
    memory = pd.DataFrame(result["memory"]).round(3)
    lines = [
        f"Streaming speed at d={c['d']}, B={c['batch']}, C={c['n_classes']} (float64, "
        f"threads: {c.get('threads') or 'library defaults'})",
        "",
        f"- measured float64 GEMM rate: {result['gemm_flops_per_s'] / 1e9:.1f} GFLOP/s (best of the measurements "
        "taken before and after every method)",
        f"- Gram-update bound rate / (2 d^2): {result['gram_bound_rows_per_s']:,.0f} rows/s",
        "",
        throughput.to_markdown(index=False),
        "",
        "Peak memory (tracemalloc) against rows streamed through partial_fit (solver='auto'):",
        "",
        memory.to_markdown(index=False),
        "",
        "| target | measured | goal | met |",
        "|---|---|---|---|",
        f"| partial_fit (auto) / Gram bound | {t['auto_over_gram_bound']:.2f} | >= 0.8 | "
        f"{_bound_met(t['auto_over_gram_bound'], 0.8)} |",
        f"| partial_fit (auto) / naive Eq. 16 | {t['auto_over_naive']:.1f}x | >= 20x | {_met(t['auto_over_naive'], 20.0)} |",
        f"| peak memory growth over the streamed sizes | {100 * t['memory_growth']:.1f}% | <= 5% | "
        f"{_met(t['memory_growth'], 0.05, above=False)} |",
        "",
        "Timings come from a machine shared with other jobs; they are noisy.",
    ]
    if result.get("side_by_side"):
        lines += ["", render_side_by_side(result["side_by_side"])]
    return "\n".join(lines)


def _int_list(text):
    return [int(float(part)) for part in text.split(",") if part]


def _config_list(text):
    """``"384x2048,384x32"`` -> ``[(384, 2048), (384, 32)]``."""
    try:
        return [tuple(int(v) for v in part.split("x")) for part in text.split(",") if part]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected DxB pairs such as 384x2048,384x32, got {text!r}") from exc


def build_parser():
    parser = argparse.ArgumentParser(prog="python -m benchmarks speed", description=__doc__.splitlines()[0])
    parser.add_argument("--d", type=int, default=384, help="input width (default 384)")
    parser.add_argument("--batch", type=int, default=2048, help="rows per partial_fit call (default 2048)")
    parser.add_argument("--classes", type=int, default=100, help="number of classes (default 100)")
    parser.add_argument("--calls", type=int, default=20, help="timed calls of the fast methods")
    parser.add_argument("--slow-calls", type=int, default=3, help="timed calls of the slow methods")
    parser.add_argument("--memory-rows", type=_int_list, default=[10**4, 10**5, 10**6], help="e.g. 1e4,1e5,1e6")
    parser.add_argument("--gemm-size", type=int, default=2048, help="side of the square GEMM that measures the rate")
    parser.add_argument("--out", default="results", help="directory for speed.md and speed.json (default results)")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a performance target is missed")
    parser.add_argument(
        "--threads",
        type=int,
        default=0,
        help="BLAS/OpenMP/torch threads of the single-configuration table (default 0: the libraries' own defaults)",
    )
    side = parser.add_argument_group("side by side with the public ACIL code's form")
    side.add_argument(
        "--configs",
        type=_config_list,
        default=list(DEFAULT_CONFIGS),
        help="DxB pairs (default 384x2048,1024x2048,384x256,384x32); empty string: skip the comparison",
    )
    side.add_argument("--thread-counts", type=_int_list, default=[1, 2], help="thread counts to run each pair with (default 1,2)")
    side.add_argument("--rounds", type=int, default=5, help="alternating timed turns of each contestant (default 5)")
    side.add_argument("--turn-rows", type=int, default=2048, help="rows per turn (default 2048)")
    side.add_argument(
        "--settle", type=float, default=SETTLE_SECONDS,
        help=f"seconds of rest before each timed turn (default {SETTLE_SECONDS}; see SETTLE_SECONDS)",
    )
    side.add_argument("--memory-config", type=_config_list, default=[(1024, 2048)], help="DxB of the peak-memory stream")
    side.add_argument("--memory-calls", type=int, default=50, help="calls of the peak-memory stream (default 50; 0 skips it)")
    parser.add_argument(
        "--device",
        choices=["cpu", "cuda"],
        default="cpu",
        help=(
            "cpu (default): every table, on the CPU; cuda: only the side-by-side comparison, on the "
            "GPU (ours fed torch tensors there with array_api_dispatch on, the public form there; "
            "float64 and float32), written to speed-cuda.md and speed-cuda.json; exits 2 when torch "
            "sees no GPU"
        ),
    )
    parser.add_argument("--thread-sweep", action="store_true", help="only time 1 against 2 BLAS threads per operation and size")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv=None):
    """Run the speed benchmark, print the report, write ``speed.md`` and ``speed.json``."""
    args = build_parser().parse_args(argv)
    sizes = [args.d, args.batch, args.classes, args.calls, args.slow_calls, args.gemm_size, args.rounds, args.turn_rows]
    sizes += [*args.memory_rows, *args.thread_counts, *(v for pair in args.configs + args.memory_config for v in pair)]
    if min(sizes) < 1 or args.memory_calls < 0 or any(len(pair) != 2 for pair in args.configs + args.memory_config):
        logger.error("All sizes must be positive.")
        return 2
    if not 0.0 <= args.settle <= 60.0:
        logger.error("--settle must be between 0 and 60 seconds.")
        return 2
    if args.device == "cuda":
        problem = _cuda_run_problem(args)
        if problem:
            logger.error(problem)
            return 2
    from .._threads import limited_threads

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.device == "cuda":
        return _device_run(args, out, "cuda")
    if args.thread_sweep:
        text = render_thread_sweep(thread_sweep(progress=not args.no_progress))
        print(text)
        (out / "thread_sweep.md").write_text(text + "\n", encoding="utf-8")
        return 0
    with limited_threads(args.threads):
        result = measure(
            d=args.d,
            batch=args.batch,
            n_classes=args.classes,
            n_calls=args.calls,
            slow_calls=args.slow_calls,
            memory_rows=args.memory_rows,
            gemm_size=args.gemm_size,
        )
    result["config"]["threads"] = args.threads
    if args.configs:
        memory = (*args.memory_config[0], args.memory_calls) if args.memory_calls else None
        result["side_by_side"] = side_by_side(**_side_by_side_options(args), memory=memory)
    text = render(result)
    print(text)
    (out / "speed.md").write_text(text + "\n", encoding="utf-8")
    (out / "speed.json").write_text(json.dumps(result, indent=1), encoding="utf-8")
    missed = missed_targets(result)
    if missed:
        logger.warning("Performance targets missed (see the tables above): %s", "; ".join(missed))
    return 1 if (missed and args.strict) else 0


def _side_by_side_options(args):
    """The :func:`side_by_side` keyword arguments the command line sets."""
    return dict(
        configs=args.configs,
        threads=args.thread_counts,
        n_classes=args.classes,
        rounds=args.rounds,
        turn_rows=args.turn_rows,
        gemm_size=args.gemm_size,
        progress=not args.no_progress,
        settle=args.settle,
    )


def _cuda_run_problem(args):
    """Why ``--device cuda`` cannot run here, or None; checked before any work.

    When it can run and scipy is not imported yet, sets ``SCIPY_ARRAY_API=1``,
    which scikit-learn's array API dispatch requires.
    """
    if args.thread_sweep:
        return "--thread-sweep times numpy's BLAS threads; it does not run with --device cuda."
    if not args.configs:
        return "--device cuda runs the side-by-side comparison only: give it at least one --configs pair."
    if not cuda_available():
        return (
            "--device cuda: torch sees no GPU here (torch is not installed or torch.cuda.is_available() "
            "is False). Run on a machine with a CUDA GPU, or use --device cpu."
        )
    # scikit-learn's array API dispatch needs scipy's, which is read when scipy is
    # first imported: set it now, or say why it cannot be.
    if os.environ.get("SCIPY_ARRAY_API") != "1":
        if "scipy" in sys.modules:
            return "--device cuda needs SCIPY_ARRAY_API=1 set before scipy is imported; set it in the environment."
        os.environ["SCIPY_ARRAY_API"] = "1"
    return None


def _device_run(args, out, device):
    """The side-by-side comparison on a torch ``device``: report, ``speed-<device>.md`` and ``.json``."""
    result = side_by_side(**_side_by_side_options(args), memory=None, device=device)
    text = render_side_by_side(result)
    print(text)
    (out / f"speed-{device}.md").write_text(text + "\n", encoding="utf-8")
    (out / f"speed-{device}.json").write_text(json.dumps(result, indent=1), encoding="utf-8")
    missed = _missed_side_by_side(result)
    if missed:
        logger.warning("Performance targets missed (see the tables above): %s", "; ".join(missed))
    return 1 if (missed and args.strict) else 0


def missed_targets(result):
    """The targets a speed result misses (a ratio above the Gram bound counts as missed)."""
    t = result["targets"]
    missed = []
    if not 0.8 <= t["auto_over_gram_bound"] <= 1.0:
        missed.append(f"partial_fit (auto) / Gram bound = {t['auto_over_gram_bound']:.2f}")
    if t["auto_over_naive"] < 20.0:
        missed.append(f"partial_fit (auto) / naive Eq. 16 = {t['auto_over_naive']:.1f}")
    if t["memory_growth"] > 0.05:
        missed.append(f"memory growth {100 * t['memory_growth']:.1f}%")
    return missed + _missed_side_by_side(result.get("side_by_side") or {})


def _missed_side_by_side(side):
    """The SPEC §6 targets a side-by-side result misses."""
    missed = []
    for row in side.get("rows", []):
        where = f"d={row['d']} B={row['batch']} threads={row['threads']}"
        for public, goal in ((PUBLIC_F64, 2.0), (PUBLIC_F32, 1.0)):
            ratio = row.get(f"predict-ready / {public}")
            if ratio is not None and ratio < goal:
                missed.append(f"{where}: predict-ready / {public} = {ratio:.2f} < {goal:g}")
        ratio = row.get(f"predict-ready float32 compute / {PUBLIC_F32}")
        if ratio is not None and ratio < F32_COMPUTE_GOAL:
            missed.append(f"{where}: predict-ready float32 compute / {PUBLIC_F32} = {ratio:.2f} < {F32_COMPUTE_GOAL:g}")
        if (row["d"], row["batch"]) == (384, 2048) and not 0.8 <= row["auto / gram bound"] <= 1.0:
            missed.append(f"{where}: auto / Gram bound = {row['auto / gram bound']:.2f}")
    peaks = {m["contestant"]: m["peak_mb"] for m in side.get("memory") or []}
    if OURS_READY in peaks and PUBLIC_F32 in peaks and peaks[OURS_READY] > peaks[PUBLIC_F32]:
        missed.append(f"peak memory {peaks[OURS_READY]:.1f} MB > public float32 {peaks[PUBLIC_F32]:.1f} MB")
    return missed
