"""``python -m benchmarks conformance``: sklearn's ``check_estimator`` on every public estimator.

Also runs as ``python -m benchmarks.conformance``.

Each public estimator class of ``sklearn_acil`` and ``baselines`` (the names in
their ``__all__``) is built with its defaults and run through
``sklearn.utils.estimator_checks.check_estimator(..., on_fail=None)``, which returns
one record per check instead of raising. Expected failures are those the packages
declare (see `expected_failed_checks`); they show as ``xfail`` with their reason.
"""

import argparse
import difflib
import importlib
import inspect
import json
import logging
import os
import sys
import time
import warnings
from pathlib import Path

__all__ = ["public_estimators", "expected_failed_checks", "iter_conformance", "conformance_table", "main"]

logger = logging.getLogger(__name__)

PACKAGES = ("sklearn_acil", "baselines")


def _default_instance(cls):
    """An instance built from defaults, or None when the class needs arguments (abstract bases)."""
    if inspect.isabstract(cls):
        return None
    if issubclass(cls, _pipeline_base()):
        # A pipeline has no default steps: check the shape the benchmark builds.
        import sklearn_acil

        return sklearn_acil.make_incremental_pipeline(sklearn_acil.MomentAligner(), sklearn_acil.ACILClassifier())
    try:
        return cls()
    except TypeError:
        return None


def _pipeline_base():
    from sklearn.pipeline import Pipeline

    return Pipeline


def public_estimators(packages=PACKAGES):
    """``[(package, name, instance or reason)]`` for every public estimator class.

    A package that cannot be imported (``baselines`` without torch) yields one entry
    whose third item is the import error text.
    """
    from sklearn.base import BaseEstimator

    found = []
    for package in packages:
        try:
            module = importlib.import_module(package)
        except ImportError as exc:
            found.append((package, None, f"cannot import {package}: {exc}"))
            continue
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name, None)
            if inspect.isclass(obj) and issubclass(obj, BaseEstimator):
                instance = _default_instance(obj)
                found.append((package, name, instance if instance is not None else "needs constructor arguments"))
    return found


def expected_failed_checks(estimator):
    """The checks an estimator is declared to fail, ``{check name: reason}``.

    Two sources: the estimator's own ``_expected_failed_checks()`` when it defines
    one, and scikit-learn's declarations for the nearest scikit-learn class it
    derives from (``IncrementalPipeline`` inherits ``Pipeline``'s: a pipeline fits
    the estimators of its ``steps`` parameter in place). The project's tests pass the
    same declarations to ``parametrize_with_checks``.
    """
    declared = {}
    try:
        from sklearn.utils._test_common.instance_generator import PER_ESTIMATOR_XFAIL_CHECKS
    except ImportError:  # private to scikit-learn; absent in some versions
        PER_ESTIMATOR_XFAIL_CHECKS = {}
    for cls in type(estimator).__mro__:
        if cls in PER_ESTIMATOR_XFAIL_CHECKS:
            declared.update(PER_ESTIMATOR_XFAIL_CHECKS[cls])
            break
    provider = getattr(estimator, "_expected_failed_checks", None)
    if callable(provider):
        declared.update(provider())
    return declared


def _check_one(estimator):
    from sklearn.utils.estimator_checks import check_estimator

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_estimator(
            estimator, expected_failed_checks=expected_failed_checks(estimator), on_skip=None, on_fail=None
        )


def _check_record(package, name, estimator):
    """``(summary row, failure details)`` of one estimator's checks."""
    started = time.perf_counter()
    records = _check_one(estimator)
    counts = {status: 0 for status in ("passed", "failed", "xfail", "skipped")}
    failures = []
    for record in records:
        counts[record["status"]] = counts.get(record["status"], 0) + 1
        if record["status"] == "failed":
            failures.append(
                {
                    "package": package,
                    "estimator": name,
                    "check": record["check_name"],
                    "error": f"{type(record['exception']).__name__}: {record['exception']}"[:500],
                }
            )
    row = {
        "package": package,
        "estimator": name,
        "status": "ok" if counts["failed"] == 0 else "FAILED",
        **counts,
        "seconds": round(time.perf_counter() - started, 1),
        "note": ", ".join(sorted({f["check"] for f in failures})),
    }
    return row, failures


def iter_conformance(found):
    """Yield ``(summary row, failure details)`` per entry of `public_estimators`, as each finishes."""
    for package, name, instance in found:
        if isinstance(instance, str):
            yield {"package": package, "estimator": name or "-", "status": "not checked", "note": instance}, []
            continue
        logger.info("checking %s.%s", package, name)
        yield _check_record(package, name, instance)


def conformance_table(packages=PACKAGES, names=None):
    """Run the checks; returns ``(summary rows, failure details)`` as lists of dicts.

    Parameters
    ----------
    packages : tuple of str
    names : set of str or None
        Restrict to these class names.
    """
    found = [entry for entry in public_estimators(packages) if names is None or entry[1] in names]
    rows, failures = [], []
    for row, failed in iter_conformance(found):
        rows.append(row)
        failures.extend(failed)
    return rows, failures


def _render(rows, failures):
    import pandas as pd

    table = pd.DataFrame(rows).fillna("")
    return "\n".join(
        ["check_estimator(..., on_fail=None) per public estimator", "", table.to_markdown(index=False), ""]
        + (["Failures:", "", pd.DataFrame(failures).to_markdown(index=False), ""] if failures else [])
    )


def _write(out, rows, failures, complete):
    (out / "conformance.md").write_text(_render(rows, failures), encoding="utf-8")
    payload = {"complete": complete, "estimators": rows, "failures": failures}
    (out / "conformance.json").write_text(json.dumps(payload, indent=1), encoding="utf-8")


def _line(row):
    if row["status"] == "not checked":
        return f"{row['package']}.{row['estimator']}: not checked ({row['note']})"
    counts = ", ".join(f"{row[k]} {k}" for k in ("passed", "failed", "xfail", "skipped"))
    failed = f"; failed: {row['note']}" if row["note"] else ""
    return f"{row['package']}.{row['estimator']}: {row['status']} ({counts}) in {row['seconds']:.1f} s{failed}"


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks conformance",
        description=__doc__.splitlines()[0].split(": ", 1)[1].replace("``", ""),
        epilog="Each estimator's result is printed as it finishes; the files are rewritten after each one.",
    )
    parser.add_argument("--estimators", help="comma-separated class names to check (default: all)")
    parser.add_argument("--packages", default=",".join(PACKAGES), help="packages to scan (default: %(default)s)")
    parser.add_argument("--out", default="results", help="directory for conformance.md / .json (default results)")
    return parser


def main(argv=None):
    """Print each estimator's result as it finishes, then the table; exit status 1 if any check failed."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    # sklearn's array-API checks need scipy's array API support, which scipy reads
    # when it is first imported (as tests/conftest.py does for the test suite).
    if "scipy" not in sys.modules:
        os.environ.setdefault("SCIPY_ARRAY_API", "1")
    elif os.environ.get("SCIPY_ARRAY_API") != "1":
        logger.warning("scipy was imported without SCIPY_ARRAY_API=1: sklearn skips its array-API checks.")
    names = None if not args.estimators else [n.strip() for n in args.estimators.split(",") if n.strip()]
    packages = tuple(p.strip() for p in args.packages.split(",") if p.strip())
    if names == [] or not packages:
        logger.error("--estimators and --packages need at least one name.")
        return 2
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        logger.error("--out %s: cannot create it (%s).", out, exc.strerror or exc)
        return 2
    found = public_estimators(packages)
    if names is not None:
        known = sorted({name for _, name, _ in found if name is not None})
        for name in names:
            if name not in known:
                close = difflib.get_close_matches(name, known, n=3)
                hint = f" Did you mean {' or '.join(close)}?" if close else ""
                logger.error("No public estimator named %s in %s.%s", name, ", ".join(packages), hint)
                return 2
        found = [entry for entry in found if entry[1] in names]
    rows, failures = [], []
    for row, failed in iter_conformance(found):
        print(_line(row), flush=True)
        rows.append(row)
        failures.extend(failed)
        _write(out, rows, failures, complete=False)
    _write(out, rows, failures, complete=True)
    print()
    print(_render(rows, failures))
    for row in rows:
        if row["status"] == "not checked":
            logger.warning("%s.%s not checked: %s", row["package"], row["estimator"], row["note"])
    return 1 if any(r["status"] == "FAILED" for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
