"""The benchmark's figures, as functions of `BenchmarkResults`.

Common style: integer task ticks, the proposed method (`registry.PROPOSED_ROW`) drawn
boldest and on top, the legend outside the axes, a band of ± one spread (sample
standard deviation over seeds) when the run has several seeds, saved at 150 dpi with a
tight bounding box so that nothing is cut or overlaps.
"""

import numpy as np

from .registry import DA_MODES, PROPOSED_ROW, TEST_TIME_MODES, VARIANT_ROWS

__all__ = [
    "DPI",
    "all_accuracy_figure",
    "da_modes_figure",
    "accuracy_matrix_figure",
    "test_time_figure",
    "plot_test_time",
    "plot_all_accuracy",
    "plot_da_modes",
    "plot_accuracy_matrix",
]

DPI = 150
_PROPOSED_COLOR = "#c00000"
_REFERENCE_COLOR = "#222222"
# Qualitative colours without red (kept for the proposed method): the saturated tab10
# colours first, so that a run with few rows gets distinct strong colours, then tab20's light ones.
_PALETTE = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
    "#aec7e8", "#ffbb78", "#98df8a", "#c5b0d5", "#c49c94", "#f7b6d2", "#c7c7c7", "#dbdb8d", "#9edae5",
]


def _matplotlib():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _is_proposed(method):
    return method == PROPOSED_ROW


def _style(row, index):
    """Line style of one row: colour, width, dashes, z-order."""
    if _is_proposed(row.method):
        return {"color": _PROPOSED_COLOR, "linewidth": 3.0, "linestyle": "-", "zorder": 10, "markersize": 5}
    if row.family == "reference":
        return {"color": _REFERENCE_COLOR, "linewidth": 1.6, "linestyle": "-.", "zorder": 5, "markersize": 3}
    dashes = "--" if row.family == "baseline" else "-"
    return {"color": _PALETTE[index % len(_PALETTE)], "linewidth": 1.3, "linestyle": dashes, "zorder": 3, "markersize": 3}


def _task_axis(ax, n_tasks):
    ax.set_xticks(range(1, n_tasks + 1))
    ax.set_xlim(0.7, n_tasks + 0.3)


def _curves(ax, results, rows, label):
    """One All-accuracy line per row (and a spread band with several seeds)."""
    mean = 100 * results.curve("all", list(rows.row_id))
    spread = 100 * results.curve("all", list(rows.row_id), spread=True)
    tasks = np.arange(1, results.n_tasks + 1)
    for index, row in enumerate(rows.itertuples(index=False)):
        style = _style(row, index)
        ax.plot(tasks, mean.loc[row.row_id].to_numpy(), marker="o", label=label(row), **style)
        if len(results.seeds) > 1:
            low = (mean.loc[row.row_id] - spread.loc[row.row_id]).to_numpy()
            high = (mean.loc[row.row_id] + spread.loc[row.row_id]).to_numpy()
            ax.fill_between(tasks, low, high, color=style["color"], alpha=0.15, linewidth=0, zorder=style["zorder"] - 1)


def _untouched(results):
    ok = results.ok_rows
    return ok[ok.test_time == "none"]


def all_accuracy_figure(results, da_mode="No DA", title=None):
    """All accuracy (percent) versus task, one line per row of ``da_mode``, in registry order.

    Returns the matplotlib Figure, or None when no row of ``da_mode`` ran.
    """
    rows = _untouched(results)
    rows = rows[rows.da_mode == da_mode].sort_values("position")
    if rows.empty:
        return None
    plt = _matplotlib()
    fig, ax = plt.subplots(figsize=(8, 5))
    _curves(ax, results, rows, label=lambda row: row.method)
    _task_axis(ax, results.n_tasks)
    ax.set_xlabel("after task")
    ax.set_ylabel("All accuracy (%)")
    seeds = len(results.seeds)
    band = f"; bands: ± 1 sd over {seeds} seeds" if seeds > 1 else ""
    ax.set_title(title or f"All accuracy versus task ({da_mode}{band})", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, frameon=False)
    return fig


def _save(fig, path):
    if fig is None:
        return None
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    _matplotlib().close(fig)
    return path


def plot_all_accuracy(results, path, da_mode="No DA", title=None):
    """Save `all_accuracy_figure` to ``path``; returns ``path`` (None when nothing to plot)."""
    return _save(all_accuracy_figure(results, da_mode, title), path)


def da_modes_figure(results):
    """All accuracy versus task for each variant, one panel per variant, one line per DA mode.

    Returns the Figure, or None when no variant ran.
    """
    rows = _untouched(results)
    rows = rows[(rows.family == "variant") & rows.da_mode.isin(DA_MODES)]
    variants = [v for v in VARIANT_ROWS.values() if v in set(rows.method)]
    if not variants:
        return None
    plt = _matplotlib()
    cols = min(4, len(variants))
    n_rows = int(np.ceil(len(variants) / cols))
    fig, axes = plt.subplots(
        n_rows, cols, figsize=(3.1 * cols, 2.5 * n_rows + 0.6), squeeze=False, sharey=True, layout="constrained"
    )
    colors = dict(zip(DA_MODES, ["#1f77b4", "#ff7f0e", "#2ca02c"]))
    tasks = np.arange(1, results.n_tasks + 1)
    mean = 100 * results.curve("all", list(rows.row_id))
    spread = 100 * results.curve("all", list(rows.row_id), spread=True)
    for ax, variant in zip(axes.flat, variants):
        proposed = _is_proposed(variant)
        for row in rows[rows.method == variant].itertuples(index=False):
            color = colors[row.da_mode]
            ax.plot(tasks, mean.loc[row.row_id], marker="o", markersize=2.5, color=color, label=row.da_mode,
                    linewidth=2.4 if proposed else 1.3)
            if len(results.seeds) > 1:
                ax.fill_between(tasks, mean.loc[row.row_id] - spread.loc[row.row_id],
                                mean.loc[row.row_id] + spread.loc[row.row_id], color=color, alpha=0.15, linewidth=0)
        ax.set_title(variant, fontsize=9, fontweight="bold" if proposed else "normal")
        _task_axis(ax, results.n_tasks)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(variants):]:
        ax.set_visible(False)
    from matplotlib.lines import Line2D

    ordered = [m for m in DA_MODES if m in set(rows.da_mode)]
    handles = [Line2D([], [], color=colors[m], marker="o", markersize=2.5, linewidth=1.3) for m in ordered]
    fig.legend(handles, ordered, loc="outside upper center", ncol=len(ordered), fontsize=8, frameon=False)
    fig.supxlabel("after task", fontsize=9)
    fig.supylabel("All accuracy (%)", fontsize=9)
    return fig


def plot_da_modes(results, path):
    """Save `da_modes_figure` to ``path``; returns ``path`` (None when no variant ran)."""
    return _save(da_modes_figure(results), path)


def accuracy_matrix_figure(results, row_id):
    """Heatmap of the accuracy matrix a[t, j] (percent) of one row, averaged over sessions and seeds."""
    plt = _matplotlib()
    matrix = 100 * results.matrix(row_id)
    n = matrix.shape[0]
    # Tasks not learned yet (j > t) are blank: their classes are never predicted.
    shown = np.where(np.tril(np.ones((n, n), dtype=bool)), matrix, np.nan)
    side = max(3.6, 0.9 + 0.5 * n)
    fig, ax = plt.subplots(figsize=(side + 1.4, side + 0.6), layout="constrained")
    image = ax.imshow(shown, cmap="viridis", vmin=0, vmax=100)
    for t in range(n):
        for j in range(t + 1):
            # light text on the dark low end of viridis, dark text on its light high end
            ax.text(j, t, f"{matrix[t, j]:.0f}", ha="center", va="center", fontsize=7,
                    color="white" if matrix[t, j] < 60 else "black")
    labels = [str(t + 1) for t in range(n)]
    ax.set_xticks(range(n), labels, fontsize=8)
    ax.set_yticks(range(n), labels, fontsize=8)
    ax.set_xlabel("classes of task j")
    ax.set_ylabel("after task t")
    fig.colorbar(image, ax=ax, label="accuracy (%)", shrink=0.85)
    fig.suptitle(f"Accuracy matrix a[t, j]\n{row_id}", fontsize=9)
    return fig


def plot_accuracy_matrix(results, row_id, path):
    """Save `accuracy_matrix_figure` to ``path``; returns ``path``."""
    return _save(accuracy_matrix_figure(results, row_id), path)


def test_time_figure(results):
    """All accuracy after the last task of each Table III run, one bar per test-time mode.

    Returns the Figure, or None when no run was evaluated with test-time alignment.
    """
    from .tables import _table3_rows, _training_name

    rows = _table3_rows(results)
    if rows.empty:
        return None
    plt = _matplotlib()
    final = (100 * results.curve("all", list(rows.row_id))).iloc[:, -1]
    spread = (100 * results.curve("all", list(rows.row_id), spread=True)).iloc[:, -1]
    names = [_training_name(m, d) for m, d in zip(rows.method, rows.da_mode)]
    order = list(dict.fromkeys(names))
    modes = [m for m in TEST_TIME_MODES if m in set(rows.test_time)]
    height = 0.8 / len(modes)
    colors = dict(zip(TEST_TIME_MODES, ["#7f7f7f", "#1f77b4", "#2ca02c"]))
    fig, ax = plt.subplots(figsize=(8, 1.0 + 0.22 * len(order) * len(modes)))
    positions = {name: i for i, name in enumerate(order)}
    for k, mode in enumerate(modes):
        chosen = [(name, row_id) for name, row_id, t in zip(names, rows.row_id, rows.test_time) if t == mode]
        y = [positions[name] + (k - (len(modes) - 1) / 2) * height for name, _ in chosen]
        error = [spread[row_id] for _, row_id in chosen] if len(results.seeds) > 1 else None
        ax.barh(y, [final[row_id] for _, row_id in chosen], height, xerr=error, label=mode, color=colors[mode])
    ax.set_yticks(range(len(order)), order, fontsize=8)
    for label in ax.get_yticklabels():
        if label.get_text().startswith(PROPOSED_ROW):
            label.set_fontweight("bold")
    ax.invert_yaxis()
    ax.set_xlabel("All accuracy after the last task (%)")
    ax.set_title("Test-time alignment of each test session", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(title="test time", fontsize=8, title_fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0),
              borderaxespad=0.0, frameon=False)
    return fig


def plot_test_time(results, path):
    """Save `test_time_figure` to ``path``; returns ``path`` (None when there is no Table III)."""
    return _save(test_time_figure(results), path)
