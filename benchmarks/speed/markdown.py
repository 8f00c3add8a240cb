"""The speed report as Markdown: the single-configuration table, the side-by-side comparison, the thread sweep.

Each renderer takes the JSON-ready result of its measurement and marks every target
met or not against the goals of :mod:`.targets`; a ratio above the Gram bound is shown
with what it means (:func:`.bounds._bound_reading`), never as met.
"""

from .bounds import _bound_reading
from .contestants import OURS_READY, PUBLIC_F32, PUBLIC_F64
from .targets import (
    F32_COMPUTE_GOAL,
    GRAM_BOUND_CONFIG,
    GRAM_BOUND_GOAL,
    MEMORY_GROWTH_MAX,
    NAIVE_GOAL,
    PUBLIC_GOALS,
    _more_memory_than_public,
)

__all__ = ["render", "render_side_by_side", "render_thread_sweep"]


def _ratio_cell(value, goal):
    return f"{value:.2f} ({'met' if value >= goal else 'NO'})"


def _bound_cell(value, goal=None):
    reading = _bound_reading(value)
    if reading:
        return f"{value:.2f} ({reading})"
    if goal is None:
        return f"{value:.2f}"
    return _ratio_cell(value, goal)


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
            for public, short in ((PUBLIC_F64, "f64"), (PUBLIC_F32, "f32")):
                goal = PUBLIC_GOALS[public]
                title = f"predict-ready / public {short} (goal >= {goal:g})"
                line[title] = _ratio_cell(r[f"predict-ready / {public}"], goal)
        if f"predict-ready float32 input / {PUBLIC_F32}" in r:
            line["predict-ready f32 input / public f32"] = f"{r[f'predict-ready float32 input / {PUBLIC_F32}']:.2f}"
        if f"predict-ready float32 compute / {PUBLIC_F32}" in r:
            line[f"predict-ready f32 compute / public f32 (goal >= {F32_COMPUTE_GOAL:g})"] = _ratio_cell(
                r[f"predict-ready float32 compute / {PUBLIC_F32}"], F32_COMPUTE_GOAL
            )
        if f"float32 compute / {OURS_READY}" in r:
            line["f32 compute / f64, predict-ready"] = f"{r[f'float32 compute / {OURS_READY}']:.2f}"
        goal = GRAM_BOUND_GOAL if (r["d"], r["batch"]) == GRAM_BOUND_CONFIG else None
        at = ", ".join(str(v) for v in GRAM_BOUND_CONFIG)
        line[f"auto / Gram bound (goal >= {GRAM_BOUND_GOAL:g} at {at})"] = _bound_cell(r["auto / gram bound"], goal)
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
            met = "NO" if _more_memory_than_public(peaks) else "met"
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
        f"| partial_fit (auto) / Gram bound | {t['auto_over_gram_bound']:.2f} | >= {GRAM_BOUND_GOAL:g} | "
        f"{_bound_met(t['auto_over_gram_bound'], GRAM_BOUND_GOAL)} |",
        f"| partial_fit (auto) / naive Eq. 16 | {t['auto_over_naive']:.1f}x | >= {NAIVE_GOAL:g}x | "
        f"{_met(t['auto_over_naive'], NAIVE_GOAL)} |",
        f"| peak memory growth over the streamed sizes | {100 * t['memory_growth']:.1f}% | "
        f"<= {100 * MEMORY_GROWTH_MAX:g}% | {_met(t['memory_growth'], MEMORY_GROWTH_MAX, above=False)} |",
        "",
        "Timings come from a machine shared with other jobs; they are noisy.",
    ]
    if result.get("side_by_side"):
        lines += ["", render_side_by_side(result["side_by_side"])]
    return "\n".join(lines)
