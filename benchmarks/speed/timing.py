"""How the speed benchmark takes a time: generated inputs kept out of the timings, rests, warm-ups, device waits.

Every timing here streams a small pool of batches generated before the clock starts
(:class:`_Batches`, :class:`_Stream`), and counts the fastest call or turn: on a
shared machine, the others absorb the interruptions. A turn of the side-by-side
comparison rests :data:`SETTLE_SECONDS` and makes untimed calls for
:data:`WARM_UP_SECONDS` first; on a GPU each timed stretch ends with a device
synchronisation (:func:`_synchronizer`).
"""

import importlib.util
import time

import numpy as np

__all__ = ["SETTLE_SECONDS", "WARM_UP_SECONDS", "gaussian_batches", "cuda_available"]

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


def gaussian_batches(d, batch, n_classes, n_batches, seed=0):
    """``n_batches`` batches ``(X, y)`` of ``batch`` rows (d features) around one Gaussian center per class.

    The stream every timing here and in ``tools/`` learns: unit-variance rows around
    standard-normal centers, labels drawn uniformly.

    Examples
    --------
    >>> [(X.shape, y.shape) for X, y in gaussian_batches(3, 5, 2, n_batches=2)]
    [((5, 3), (5,)), ((5, 3), (5,))]
    """
    rng = np.random.default_rng(seed)
    centers = rng.normal(size=(n_classes, d))
    batches = []
    for _ in range(n_batches):
        y = rng.integers(0, n_classes, size=batch)
        batches.append((centers[y] + rng.normal(size=(batch, d)), y))
    return batches


class _Batches:
    """A small pool of generated batches, cycled: generation stays out of the timings."""

    def __init__(self, d, batch, n_classes, pool=4, seed=0):
        self.items = gaussian_batches(d, batch, n_classes, pool, seed=seed)
        self.classes = np.arange(n_classes)

    def __call__(self, i):
        return self.items[i % len(self.items)]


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


def _synchronizer(device):
    """A callable that waits for the device's queued work (a no-op off CUDA)."""
    if device is None:
        return lambda: None
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        return lambda: torch.cuda.synchronize(device)
    return lambda: None


def _torch_available():
    return importlib.util.find_spec("torch") is not None


def cuda_available():
    """True when torch is installed and sees a CUDA GPU."""
    if not _torch_available():
        return False
    import torch

    return torch.cuda.is_available()
