"""Which run-level metrics the reports show: their column, their input and their note.

`benchmarks.metrics` holds the metric functions (pure functions of arrays); this
module says which of them become a column of ``summary.csv`` and a key of
``results.json``, what each takes per seed, and the clause the report's note gives
it. Adding a metric is a function in `benchmarks.metrics` and one entry of `METRICS`.
"""

from dataclasses import dataclass

from . import metrics

__all__ = ["METRICS", "Metric"]


@dataclass(frozen=True)
class Metric:
    """A run-level metric of the summary table and ``results.json``.

    Attributes
    ----------
    name : str
        Key under ``metrics`` in ``results.json``.
    column : str
        Column of ``summary.csv`` (in percent, or points, of the fraction).
    of : {"seen", "matrix"}
        What the function takes, per seed: the session-averaged Seen accuracy per
        task, or the session-averaged accuracy matrix a[t, j].
    function : str
        Name of the function in `benchmarks.metrics`, looked up when the metric is
        computed.
    description : str
        One clause for the report's note on the summary table.
    """

    name: str
    column: str
    of: str
    function: str
    description: str

    def compute(self, values):
        return getattr(metrics, self.function)(values)


METRICS = (
    Metric(
        "average_incremental_accuracy",
        "avg_incremental_acc",
        "seen",
        "average_incremental_accuracy",
        "avg_incremental_acc: mean Seen over tasks (step 1 included)",
    ),
    Metric(
        "average_forgetting",
        "avg_forgetting",
        "matrix",
        "average_forgetting",
        "avg_forgetting: Chaudhry et al., on the session-averaged accuracy matrix, in points",
    ),
    Metric(
        "backward_transfer",
        "backward_transfer",
        "matrix",
        "backward_transfer",
        "backward_transfer: mean of a[T, j] - a[j, j] on the same matrix, in points",
    ),
)
