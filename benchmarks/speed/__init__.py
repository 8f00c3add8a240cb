"""``python -m benchmarks speed``: streaming throughput and memory of the analytic update.

Everything is measured in one run on the same machine, so that the ratios mean
something even when the machine is busy. Two parts:

The single-configuration table (:func:`measure`):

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

The side-by-side comparison with the public ACIL code's form (:func:`side_by_side`):
at several (d, B) and thread counts, our ``auto``
(``partial_fit`` only), our ``auto`` and ``woodbury`` predict-ready (``partial_fit``
then a one-row ``decision_function``), our ``auto`` predict-ready with
``compute_dtype="float32"`` (float32 products, float64 state; compared with the
public form in float32), and the public code's form re-implemented in
torch (:class:`PublicRecursiveForm`, float64 and float32), contestants alternating
turn by turn in one process, the GEMM rate measured in every round; the peak
resident memory of each form over a stream, each in a fresh process.

On a GPU (``--device cuda``, :func:`side_by_side` with ``device=``), the same
comparison runs on the device alone: our ``auto`` fed torch tensors on it with
``array_api_dispatch`` on (float64 and float32 inputs, the state kept in float64
whatever the input's dtype), the public form on it in float64 and float32, the Gram
bound from the device's float64 GEMM rate; every timed turn ends with a device
synchronisation.

The modules of the package:

- ``public_form``: the public code's forms (naive Eq. 16, the recursive form in torch);
- ``contestants``: the streams compared side by side, by name;
- ``timing``: generated batches, fastest calls and turns, rests, device waits;
- ``bounds``: the GEMM rate and the Gram bound it gives;
- ``memory``: tracemalloc's peak and the peak resident memory of a fresh process;
- ``single_config``: the single-configuration table (:func:`measure`);
- ``comparison``: the side-by-side comparison (:func:`side_by_side`);
- ``sweep``: one against two BLAS threads per operation (:func:`thread_sweep`);
- ``targets``: the goals and the targets a result misses;
- ``markdown``: the report as Markdown;
- ``cli``: the command line (:func:`main`).
"""

# What other code and the tests import from ``benchmarks.speed`` (a few private
# helpers among them); ``__all__`` is the public part.
from .bounds import _square_gemm, gemm_rate
from .cli import _device_run, build_parser, main
from .comparison import side_by_side
from .contestants import (
    CONTESTANTS,
    DEVICE_CONTESTANTS,
    OURS_READY,
    OURS_READY_F32,
    OURS_READY_F32_COMPUTE,
    PUBLIC_F32,
    PUBLIC_F64,
)
from .memory import peak_memory
from .public_form import PublicRecursiveForm, naive_woodbury_step
from .markdown import render, render_side_by_side, render_thread_sweep
from .single_config import measure
from .sweep import thread_sweep
from .targets import missed_targets
from .timing import _Stream, cuda_available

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

# doctest.testmod looks only at what a module defines itself: the re-exported objects
# are named here so that testing the package runs their examples.
__test__ = {name: globals()[name] for name in __all__}
