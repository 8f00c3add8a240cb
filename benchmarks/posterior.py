"""``python -m benchmarks.posterior``: unlearning, novelty and reg chosen after the stream.

Three capabilities of the analytic state read as a posterior, measured on the
embedded lifelong-VPR data (``make_lifelong_vpr``, ``--quick`` for the small
preset), with the benchmark's JL projection to 384 dimensions:

1. **Unlearning.** Each analytic method learns the tasks in order, then unlearns
   one task (``--unlearn-task``, 1-based, default 3) with ``est.unlearn``; the
   reference is the same method trained from scratch on the stream without that
   task. Reported: the largest relative difference of W (per component,
   ``max |W - W_ref| / max |W_ref|``) and of the logits on every test row,
   prediction agreement on every test row, how many test rows are still
   predicted as one of the unlearned classes, and the time of ``unlearn``
   against the time of retraining from scratch (the only option a neural
   learner has), as a ratio (medians of ``--repeats`` runs, alternating); and,
   with ``--neural NAME`` (default ``finetune``, a registry alias), against the
   time that neural baseline takes to retrain on the same tasks (measured once).
   Variants with ``eta_gmm`` (the G letter) are not exact by design: the later
   calls' ``eta_gmm`` counted the removed classes; their difference is shown as
   measured.
2. **Novelty.** After each task but the last, the AUROC
   (``sklearn.metrics.roc_auc_score``) of telling test rows of classes not
   learned yet (positives) from test rows of learned classes, pooled over every
   test session, for three scores computed from the same fitted model:
   ``novelty_score`` (predictive variance ``z^T R^-1 z``), the negated
   max-softmax probability and the energy score ``-logsumexp(logits)`` over the
   learned classes. Table and plot.
3. **Reg chosen after the stream.** Each task's training rows are split at
   random (``--holdout``, default 20%) into rows to learn and held-out rows;
   after learning task t the method calls ``select_reg`` on the held-out rows
   of task t only (training session, never a test session) over
   ``np.logspace(-4, 2, 25)``. Beside it: the fixed ``reg=0.1`` on the same
   learned rows, and the fixed ``reg=0.1`` on all training rows (the main
   benchmark's row). Seen and All accuracies averaged over test sessions.

Writes CSV and Markdown per part, ``novelty_auroc.png`` and ``summary.md`` into
``--out``; progress lines go to stderr.
"""

import argparse
import copy
import logging
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.special import logsumexp
from sklearn.metrics import roc_auc_score

from ._threads import limited_threads
from .metrics import all_accuracy, seen_accuracy
from .protocol import stream_from_bunch
from .registry import REFERENCE_ROW, VARIANT_ROWS, BuildContext, default_registry

__all__ = ["main", "unlearning_figures", "novelty_auroc", "posthoc_reg"]

logger = logging.getLogger(__name__)

REG_CANDIDATES = np.logspace(-4, 2, 25)
#: Variants whose unlearning of a whole earlier call is exact (no eta_gmm).
_EXACT = {"acil", "vanilla", "uacil", "hacil", "u+h"}
_ROW_NAMES = {"acil": REFERENCE_ROW, **VARIANT_ROWS}


def _build(name, context):
    import sklearn_acil

    if name == "acil":
        return sklearn_acil.ACILClassifier(projection=context.projection(), random_state=context.random_state)
    return sklearn_acil.make_variant(name, projection=context.projection(), random_state=context.random_state)


def _learn(est, stream, tasks, rows=None):
    for t in tasks:
        mask = stream.task_rows(t) if rows is None else rows[t]
        est.partial_fit(stream.X_train[mask], stream.y_train[mask], classes=stream.classes)
    return est


def _test_rows(stream):
    X = np.concatenate([stream.tests[s][0] for s in stream.sessions])
    y = np.concatenate([stream.tests[s][1] for s in stream.sessions])
    return X, y


def _max_relative(values, references):
    return max(np.abs(v - r).max() / np.abs(r).max() for v, r in zip(values, references))


# --- 1. unlearning -----------------------------------------------------------------


def _neural_retrain(stream, alias, context, tasks):
    """Row name and seconds of a neural baseline (registry ``alias``) trained on ``tasks``."""
    wanted = alias.lower()
    for method in default_registry():
        if any(wanted in names for names in method.aliases.values()):
            break
    else:
        raise SystemExit(f"--neural: no method with alias {alias!r} in the registry")
    if method.unavailable:
        logger.warning("unlearning: %s cannot run here (%s); no neural retraining time", method.rows[0], method.unavailable)
        return method.rows[0], None
    logger.info("unlearning: %s retrains on %d tasks", method.rows[0], len(tasks))
    estimator = method.build(context)
    start = time.perf_counter()
    _learn(estimator, stream, tasks)
    return method.rows[0], time.perf_counter() - start


def unlearning_figures(stream, names, context, *, task=2, repeats=3, neural=None):
    """One row per method: exactness, agreement and time of unlearning ``task`` (0-based)."""
    X_test, y_test = _test_rows(stream)
    kept_tasks = [t for t in range(len(stream.tasks)) if t != task]
    removed = stream.task_rows(task)
    neural_row, neural_s = (None, None) if not neural else _neural_retrain(stream, neural, context, kept_tasks)
    records = []
    for name in names:
        logger.info("unlearning: %s learns %d tasks", name, len(stream.tasks))
        learned = _learn(_build(name, context), stream, range(len(stream.tasks)))
        unlearn_times, retrain_times = [], []
        for _ in range(repeats):
            est = copy.deepcopy(learned)
            start = time.perf_counter()
            est.unlearn(stream.X_train[removed], stream.y_train[removed])
            unlearn_times.append(time.perf_counter() - start)
            start = time.perf_counter()
            reference = _learn(_build(name, context), stream, kept_tasks)
            retrain_times.append(time.perf_counter() - start)
        # Per component (a mixture has no single coef_), at each estimator's reg.
        weights, reference_weights = (e.component_coef_ for e in (est, reference))
        pred, reference_pred = est.predict(X_test), reference.predict(X_test)
        unlearn_s, retrain_s = np.median(unlearn_times), np.median(retrain_times)
        records.append(
            {
                "method": _ROW_NAMES[name],
                "exact by construction": name in _EXACT,
                "max rel. diff. W": _max_relative(weights, reference_weights),
                "max rel. diff. logits": _max_relative(
                    [est.decision_function(X_test)], [reference.decision_function(X_test)]
                ),
                "prediction agreement": float(np.mean(pred == reference_pred)),
                "test rows predicted as an unlearned class": int(np.isin(pred, stream.tasks[task]).sum()),
                "unlearn s": unlearn_s,
                "retrain s": retrain_s,
                "unlearn / retrain": unlearn_s / retrain_s,
            }
        )
        if neural_s is not None:
            records[-1][f"{neural_row} retrain s"] = neural_s
            records[-1][f"unlearn / {neural_row} retrain"] = unlearn_s / neural_s
        logger.info(
            "unlearning: %s max rel. diff. W %.2e, agreement %.4f, time ratio %.4f",
            name, records[-1]["max rel. diff. W"], records[-1]["prediction agreement"], records[-1]["unlearn / retrain"],
        )
    return pd.DataFrame.from_records(records)


# --- 2. novelty --------------------------------------------------------------------


def _novelty_scores(est, X):
    """The three scores of one fitted model, higher meaning more novel."""
    logits = est.decision_function(X)[:, est.learned_mask_]
    proba = est.predict_proba(X)
    return {
        "novelty_score": est.novelty_score(X),
        "max-softmax": -proba.max(axis=1),
        "energy": -logsumexp(logits, axis=1),
    }


def novelty_auroc(stream, names, context):
    """AUROC of unseen-class vs seen-class test rows after each task but the last."""
    X_test, y_test = _test_rows(stream)
    records = []
    for name in names:
        est = _build(name, context)
        for t in range(len(stream.tasks) - 1):
            _learn(est, stream, [t])
            learned = np.concatenate(stream.tasks[: t + 1])
            novel = ~np.isin(y_test, learned)
            for score, values in _novelty_scores(est, X_test).items():
                records.append(
                    {"method": _ROW_NAMES[name], "task": t + 1, "score": score, "AUROC": roc_auc_score(novel, values)}
                )
            logger.info("novelty: %s after task %d", name, t + 1)
    return pd.DataFrame.from_records(records)


def _novelty_plot(frame, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(dict.fromkeys(frame["method"]))
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.4), sharey=True, squeeze=False)
    for ax, method in zip(axes[0], methods):
        part = frame[frame["method"] == method]
        for score, rows in part.groupby("score", sort=False):
            ax.plot(rows["task"], rows["AUROC"], marker="o", label=score)
        ax.axhline(0.5, color="grey", linewidth=0.8, linestyle=":")
        ax.set_title(method, fontsize=9)
        ax.set_xlabel("after task")
    axes[0][0].set_ylabel("AUROC, unseen vs seen classes")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- 3. reg chosen after the stream ------------------------------------------------


def _holdout_split(stream, fraction, seed):
    """Per task: rows to learn and held-out rows, from the training session only."""
    rng = np.random.default_rng(seed)
    learn, held = [], []
    for t in range(len(stream.tasks)):
        rows = np.flatnonzero(stream.task_rows(t))
        chosen = rng.random(rows.size) < fraction
        learn.append(rows[~chosen])
        held.append(rows[chosen])
    return learn, held


def _accuracies(est, stream, learned_classes):
    seen, every = [], []
    for session in stream.sessions:
        X, y = stream.tests[session]
        pred = est.predict(X)
        seen.append(seen_accuracy(y, pred, learned_classes))
        every.append(all_accuracy(y, pred))
    return float(np.mean(seen)), float(np.mean(every))


def posthoc_reg(stream, names, context, *, holdout=0.2, regs=REG_CANDIDATES):
    """Seen / All after each task for fixed reg and for reg chosen on held-out rows."""
    learn_rows, held_rows = _holdout_split(stream, holdout, context.random_state)
    all_rows = [np.flatnonzero(stream.task_rows(t)) for t in range(len(stream.tasks))]
    records = []
    for name in names:
        runs = {
            f"{_ROW_NAMES[name]}, fixed reg=0.1, all training rows": (all_rows, False),
            f"{_ROW_NAMES[name]}, fixed reg=0.1, the same {1 - holdout:.0%} of rows": (learn_rows, False),
            f"{_ROW_NAMES[name]}, reg chosen on held-out rows of task t after each task": (learn_rows, True),
        }
        for row, (rows, choose) in runs.items():
            est = _build(name, context)
            for t in range(len(stream.tasks)):
                est.partial_fit(stream.X_train[rows[t]], stream.y_train[rows[t]], classes=stream.classes)
                if choose:
                    held = held_rows[t]
                    est.select_reg(stream.X_train[held], stream.y_train[held], regs=regs)
                seen, every = _accuracies(est, stream, np.concatenate(stream.tasks[: t + 1]))
                records.append({"method": row, "task": t + 1, "reg": est.reg, "Seen": seen, "All": every})
            logger.info("post-hoc reg: %s, T%d All %.4f", row, len(stream.tasks), records[-1]["All"])
    return pd.DataFrame.from_records(records)


# --- reports -----------------------------------------------------------------------


def _wide(frame, value, columns="task"):
    table = frame.pivot_table(index="method", columns=columns, values=value, sort=False)
    table.columns = [f"T{c}" if columns == "task" else str(c) for c in table.columns]
    return table


def _write(frame, out, stem, markdown=None):
    frame.to_csv(out / f"{stem}.csv", index=False)
    text = (frame if markdown is None else markdown).to_markdown(floatfmt=".4g")
    (out / f"{stem}.md").write_text(text + "\n")
    return text


def build_parser():
    parser = argparse.ArgumentParser(prog="python -m benchmarks.posterior", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the small data preset")
    parser.add_argument("--out", type=Path, default=Path("posterior-results"), help="output directory")
    parser.add_argument("--seed", type=int, default=0, help="projection, partition and hold-out seed")
    parser.add_argument("--data-seed", type=int, default=0, help="random_state of make_lifelong_vpr")
    parser.add_argument("--unlearn-task", type=int, default=3, help="1-based task to unlearn")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats (medians)")
    parser.add_argument("--holdout", type=float, default=0.2, help="held-out fraction of each task's rows")
    parser.add_argument(
        "--unlearn-methods", default="acil,vanilla,uacil,hacil,u+h,gmm-acil,u+g,g+h,slam",
        help="acil and variant names",
    )
    parser.add_argument("--neural", default="finetune", help="registry alias of a neural baseline to time retraining ('' for none)")
    parser.add_argument("--novelty-methods", default="acil,vanilla,slam")
    parser.add_argument("--reg-methods", default="vanilla,slam")
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads (0: library default)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    from sklearn_acil import datasets

    split = lambda text: [part.strip() for part in text.split(",") if part.strip()]  # noqa: E731
    for name in split(args.unlearn_methods) + split(args.novelty_methods) + split(args.reg_methods):
        if name not in _ROW_NAMES:
            raise SystemExit(f"unknown method {name!r}; choose from {sorted(_ROW_NAMES)}")
    params = {"random_state": args.data_seed, **({"preset": "small"} if args.quick else {})}
    logger.info("data: make_lifelong_vpr(%s)", params)
    stream = stream_from_bunch(datasets.make_lifelong_vpr(**params))
    if not 1 <= args.unlearn_task <= len(stream.tasks):
        raise SystemExit(f"--unlearn-task must be between 1 and {len(stream.tasks)}")
    context = BuildContext(random_state=args.seed, quick=args.quick, n_features=stream.X_train.shape[1])
    args.out.mkdir(parents=True, exist_ok=True)
    sections = [f"Data: `make_lifelong_vpr({', '.join(f'{k}={v!r}' for k, v in params.items())})`, "
                f"{len(stream.tasks)} tasks, {stream.X_train.shape[0]} training rows, "
                f"{sum(len(y) for _, y in stream.tests.values())} test rows in {len(stream.tests)} sessions."]
    with limited_threads(args.threads):
        unlearning = unlearning_figures(
            stream, split(args.unlearn_methods), context, task=args.unlearn_task - 1, repeats=args.repeats,
            neural=args.neural,
        )
        sections.append(f"## Unlearning task {args.unlearn_task}\n\n" + _write(unlearning, args.out, "unlearning", unlearning.set_index("method")))
        novelty = novelty_auroc(stream, split(args.novelty_methods), context)
        novelty_table = novelty.pivot_table(index=["method", "score"], columns="task", values="AUROC", sort=False)
        novelty_table.columns = [f"after T{c}" for c in novelty_table.columns]
        sections.append(
            "## Novelty AUROC (test rows of classes not learned yet vs of learned classes)\n\n"
            + _write(novelty, args.out, "novelty_auroc", novelty_table.reset_index().set_index("method"))
            + "\n\nPlot: `novelty_auroc.png`."
        )
        _novelty_plot(novelty, args.out / "novelty_auroc.png")
        reg = posthoc_reg(stream, split(args.reg_methods), context, holdout=args.holdout)
        accuracy = reg.pivot_table(index="method", columns="task", values=["Seen", "All"], sort=False)
        accuracy = accuracy.swaplevel(axis=1).sort_index(axis=1, level=0, sort_remaining=False)
        accuracy.columns = [f"T{t} {kind}" for t, kind in accuracy.columns]
        chosen = _wide(reg, "reg")
        sections.append(
            "## Reg chosen after each task (Seen / All, mean over test sessions)\n\n"
            + _write(reg, args.out, "posthoc_reg", accuracy)
            + "\n\nreg in use after each task:\n\n"
            + chosen.to_markdown(floatfmt=".3g")
        )
    summary = "\n\n".join(sections) + "\n"
    (args.out / "summary.md").write_text(summary)
    sys.stdout.write(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
