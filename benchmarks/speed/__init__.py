"""``python -m benchmarks speed``: streaming throughput and memory of the analytic update.

The package's modules are about to be split out of ``comparison``; this re-exports
the names other code imports from ``benchmarks.speed``.
"""

from .comparison import (
    CONTESTANTS,
    DEVICE_CONTESTANTS,
    OURS_READY,
    OURS_READY_F32,
    OURS_READY_F32_COMPUTE,
    PUBLIC_F32,
    PUBLIC_F64,
    PublicRecursiveForm,
    __all__,
    _device_run,
    _square_gemm,
    _Stream,
    build_parser,
    cuda_available,
    gemm_rate,
    main,
    measure,
    missed_targets,
    naive_woodbury_step,
    peak_memory,
    render,
    render_side_by_side,
    render_thread_sweep,
    side_by_side,
    thread_sweep,
)

# doctest.testmod looks only at what a module defines itself: the re-exported objects
# are named here so that testing the package runs their examples.
__test__ = {name: globals()[name] for name in __all__}
