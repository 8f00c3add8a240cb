"""The performance targets of the speed benchmark, and which of them a result misses.

The single-configuration table asks ``partial_fit`` (``solver="auto"``) to run at
0.8 to 1 of the Gram bound, 20 times the naive Eq. 16 form, and its tracemalloc
peak to grow by at most 5 % from the smallest to the largest stream. The
side-by-side comparison asks our predict-ready stream for twice the public form's
float64 rate and at least its float32 rate, the float32-compute stream for twice the
public float32 rate, ``auto`` for 0.8 to 1 of the Gram bound at d = 384, B = 2048,
and no more peak memory than the public form in float32. A ratio above the Gram
bound is missed, not met (:func:`.bounds._bound_reading` says why it happens).
"""

from .contestants import OURS_READY, PUBLIC_F32, PUBLIC_F64

__all__ = [
    "GRAM_BOUND_GOAL",
    "GRAM_BOUND_CONFIG",
    "NAIVE_GOAL",
    "MEMORY_GROWTH_MAX",
    "PUBLIC_GOALS",
    "F32_COMPUTE_GOAL",
    "missed_targets",
]

#: Least ``partial_fit`` (auto) rows/s over the Gram bound (at most 1 counts as met).
GRAM_BOUND_GOAL = 0.8
#: The (d, B) at which the side-by-side comparison checks the Gram bound goal.
GRAM_BOUND_CONFIG = (384, 2048)
#: Least ``partial_fit`` (auto) rows/s over the naive Eq. 16 form's.
NAIVE_GOAL = 20.0
#: Largest growth of the tracemalloc peak over the streamed sizes (a fraction).
MEMORY_GROWTH_MAX = 0.05
#: Least rows/s of our predict-ready stream over each public form's.
PUBLIC_GOALS = {PUBLIC_F64: 2.0, PUBLIC_F32: 1.0}
#: Least rows/s of our predict-ready float32-compute stream over the public float32 form's.
F32_COMPUTE_GOAL = 2.0


def _within_gram_bound_goal(ratio):
    return GRAM_BOUND_GOAL <= ratio <= 1.0


def missed_targets(result):
    """The targets a speed result misses (a ratio above the Gram bound counts as missed)."""
    t = result["targets"]
    missed = []
    if not _within_gram_bound_goal(t["auto_over_gram_bound"]):
        missed.append(f"partial_fit (auto) / Gram bound = {t['auto_over_gram_bound']:.2f}")
    if t["auto_over_naive"] < NAIVE_GOAL:
        missed.append(f"partial_fit (auto) / naive Eq. 16 = {t['auto_over_naive']:.1f}")
    if t["memory_growth"] > MEMORY_GROWTH_MAX:
        missed.append(f"memory growth {100 * t['memory_growth']:.1f}%")
    return missed + _missed_side_by_side(result.get("side_by_side") or {})


def _missed_side_by_side(side):
    """The targets a side-by-side result misses: against the public form, the Gram bound, peak memory."""
    missed = []
    for row in side.get("rows", []):
        where = f"d={row['d']} B={row['batch']} threads={row['threads']}"
        for public, goal in PUBLIC_GOALS.items():
            ratio = row.get(f"predict-ready / {public}")
            if ratio is not None and ratio < goal:
                missed.append(f"{where}: predict-ready / {public} = {ratio:.2f} < {goal:g}")
        ratio = row.get(f"predict-ready float32 compute / {PUBLIC_F32}")
        if ratio is not None and ratio < F32_COMPUTE_GOAL:
            missed.append(f"{where}: predict-ready float32 compute / {PUBLIC_F32} = {ratio:.2f} < {F32_COMPUTE_GOAL:g}")
        if (row["d"], row["batch"]) == GRAM_BOUND_CONFIG and not _within_gram_bound_goal(row["auto / gram bound"]):
            missed.append(f"{where}: auto / Gram bound = {row['auto / gram bound']:.2f}")
    peaks = {m["contestant"]: m["peak_mb"] for m in side.get("memory") or []}
    if _more_memory_than_public(peaks):
        missed.append(f"peak memory {peaks[OURS_READY]:.1f} MB > public float32 {peaks[PUBLIC_F32]:.1f} MB")
    return missed


def _more_memory_than_public(peaks):
    """Whether our predict-ready stream peaked above the public float32 form (False when one is missing)."""
    return OURS_READY in peaks and PUBLIC_F32 in peaks and peaks[OURS_READY] > peaks[PUBLIC_F32]
