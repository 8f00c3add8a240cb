"""The side-by-side comparison with the public ACIL code's form, contestants alternating turn by turn.

At several (d, B) and thread counts (:func:`side_by_side`): our ``auto``
(``partial_fit`` only), our ``auto`` and ``woodbury`` predict-ready (``partial_fit``
then a one-row ``decision_function``), our ``auto`` predict-ready with
``compute_dtype="float32"`` (float32 products, float64 state; compared with the
public form in float32), and the public code's form re-implemented in torch
(float64 and float32), all in one process, the GEMM rate measured in every round;
the peak resident memory of each form over a stream, each in a fresh process.

On a torch device (``device="cuda"``), the same comparison runs on the device
alone: our ``auto`` fed torch tensors on it with ``array_api_dispatch`` on (float64
and float32 inputs, the state kept in float64), the public form on it in float64
and float32, the Gram bound from the device's float64 GEMM rate; every timed turn
ends with a device synchronisation.
"""

import contextlib
import logging
import math
import time

import numpy as np

from .bounds import _square_gemm, gram_bound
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
from .timing import SETTLE_SECONDS, WARM_UP_SECONDS, _Stream, _synchronizer, _torch_available

__all__ = ["DEFAULT_CONFIGS", "side_by_side"]

#: The (d, B) pairs compared by default.
DEFAULT_CONFIGS = ((384, 2048), (1024, 2048), (384, 256), (384, 32))

# The command's logger, whichever module of the package logs.
logger = logging.getLogger(__package__)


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
    bound = gram_bound(rate, d)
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
