"""The machine-readable record of a run: ``results.json`` and the environment it ran in.

`results_payload` is a function of `BenchmarkResults` (plus the run's configuration
and data description); `environment` reads versions without importing torch, so that
an analytic-only run never loads it.
"""

import json
import os
import platform
from importlib import metadata

import numpy as np

__all__ = ["environment", "results_payload", "to_json", "MEMORY_MEASURE"]

MEMORY_MEASURE = "tracemalloc peak over the run (Python and numpy allocations; torch storage not traced)"


def environment():
    """Python, numpy, scikit-learn and (if installed) torch versions, machine and CPU count."""
    versions = {"python": platform.python_version()}
    for name, distribution in (("numpy", "numpy"), ("scikit-learn", "scikit-learn"), ("torch", "torch")):
        try:
            versions[name] = metadata.version(distribution)
        except metadata.PackageNotFoundError:
            pass
    return {"versions": versions, "machine": platform.machine(), "cpu_count": os.cpu_count()}


def _listed(array):
    return np.asarray(array, dtype=float).tolist()


def _method_entry(results, row, seen, every, seen_spread, every_spread):
    entry = {
        "row": row.method,
        "id": row.row_id,
        "da_mode": row.da_mode,
        "test_time": row.test_time,
        "family": row.family,
        "status": row.status,
    }
    if row.status != "ok":
        entry["error"] = row.error
        return entry
    run_values = {name: results.run_values(name) for name in ("fit_time_s", "predict_time_s", "peak_memory_mb")}
    runs = []
    for seed in results.row_seeds(row.row_id):
        runs.append(
            {
                "seed": seed,
                "seen_per_session": _listed(_per_session(results, "seen", row.row_id, seed)),
                "all_per_session": _listed(_per_session(results, "all", row.row_id, seed)),
                "accuracy_matrix_per_session": [
                    _listed(results.session_matrix(row.row_id, seed, session)) for session in results.sessions
                ],
                "fit_time_s": float(run_values["fit_time_s"][row.row_id, seed]),
                "predict_time_s": float(run_values["predict_time_s"][row.row_id, seed]),
                "peak_memory_bytes": int(round(run_values["peak_memory_mb"][row.row_id, seed] * 2**20)),
            }
        )
    entry.update(
        {
            "seen": {"mean": _listed(seen.loc[row.row_id]), "spread": _listed(seen_spread.loc[row.row_id])},
            "all": {"mean": _listed(every.loc[row.row_id]), "spread": _listed(every_spread.loc[row.row_id])},
            "accuracy_matrix": _listed(results.matrix(row.row_id)),
            "metrics": {k: {"mean": v[0], "spread": v[1]} for k, v in results.scalar_metrics(row.row_id).items()},
            "runs": runs,
        }
    )
    return entry


def _per_session(results, metric, row_id, seed):
    """(tasks x sessions) values of one run."""
    f = results.frame
    f = f[(f.metric == metric) & (f.row_id == row_id) & (f.seed == seed)]
    table = f.pivot(index="task", columns="session", values="value")
    return table[list(results.sessions)].to_numpy()


def results_payload(results, stream_info, config):
    """Everything of a run as JSON-ready data (per seed, per session, per task)."""
    curves = [results.curve(m, spread=s) for m in ("seen", "all") for s in (False, True)]
    seen, seen_spread, every, every_spread = curves
    methods = [
        _method_entry(results, row, seen, every, seen_spread, every_spread)
        for row in results.rows.itertuples(index=False)
    ]
    return {
        "config": config,
        "data": stream_info,
        "environment": environment(),
        "memory_measure": MEMORY_MEASURE,
        "methods": methods,
    }


def _finite(value):
    """Replace NaN and infinities by None: strict JSON has no NaN (forgetting with one task is NaN)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


def to_json(payload):
    """Strict JSON text of a payload (NaN as null)."""
    return json.dumps(_finite(payload), indent=1, default=_json_default, allow_nan=False)
