"""``python -m benchmarks speed``: streaming throughput and memory of the analytic update.

The command line of the speed benchmark (also ``python -m benchmarks.speed``): it
checks every size before any work, runs the single-configuration table
(:func:`.single_config.measure`), the thread sweep or the side-by-side comparison
(:func:`.comparison.side_by_side`, on the CPU or on a CUDA GPU), prints the report
and writes it as Markdown and JSON; with ``--strict`` a missed target exits 1.
"""

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from .._threads import limited_threads
from .comparison import DEFAULT_CONFIGS, side_by_side
from .markdown import render, render_side_by_side, render_thread_sweep
from .single_config import measure
from .sweep import thread_sweep
from .targets import _missed_side_by_side, missed_targets
from .timing import SETTLE_SECONDS, cuda_available

__all__ = ["build_parser", "main"]

# The command's logger, whichever module of the package logs.
logger = logging.getLogger(__package__)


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
