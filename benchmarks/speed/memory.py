"""The memory of a stream: tracemalloc's peak in this process, the peak resident memory in a fresh one.

:func:`_streamed_peak` counts what Python allocators hand out while rows stream
through ``partial_fit`` (the single-configuration table: flat in the number of rows
is the goal). :func:`peak_memory` runs each contestant of the side-by-side
comparison in its own spawned process and reads the kernel's high-water mark, which
sees numpy's and torch's allocations alike.
"""

import concurrent.futures
import logging
import multiprocessing
import tracemalloc
from pathlib import Path

from .contestants import CONTESTANTS
from .timing import _Stream

__all__ = ["peak_memory"]

# The command's logger, whichever module of the package logs.
logger = logging.getLogger(__package__)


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
    if not Path("/proc/self/clear_refs").exists():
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
