"""``python -m benchmarks open-set``: Table V, "unvisited places".

A robot that closes a loop on a place it has never seen corrupts its map. After tasks
1, 3, 5, 7 and 9 of the class-incremental protocol (the places of the later tasks
are not visited yet), every test query of every test session is scored by each
method's open-set scores, higher meaning "a place I know":

* ACIL (one-hot) and SLAM (with ``keep_feature_statistics=True``), with the
  benchmark's JL projection to 384 dimensions, every kind of
  ``AnalyticClassifier.score_samples``;
* the recommended analytic configuration (``sklearn_acil.make_place_recognizer``)
  when this installation has it;
* kNN retrieval over every training frame stored so far (``baselines.KNNRetrieval``,
  top-1, cosine on the 1024-d descriptors, sklearn's brute-force search), scored by
  its ``score_samples``: the cosine similarity to the nearest stored frame (the VPR
  practice).

Each under two test-time alignments: ``none`` and ``session`` (a
``SessionAligner(mode="session")`` fitted on the training stream, as Table III
does: each test session is mapped onto the moments of every training row).

Reported, pooled over the nine sessions and per session: the AUROC of separating
queries of learned places (positives) from queries of places not learned yet
(``sklearn.metrics.roc_auc_score``), the FPR at 95 % TPR (share of unvisited-place
queries accepted when 95 % of learned-place queries are, ``roc_curve``), and the
recall at 100 % precision of accepting the top-1 answer
(``sklearn_acil.metrics.recall_at_precision``: an accepted answer to a query of an
unvisited place is a false positive). Per session also, at the pooled 95 %-TPR
threshold, the share of its learned-place queries flagged novel (a season change
must not be flagged more than the unshifted session) and of its unvisited-place
queries accepted.

Writes ``table5.csv`` (every number, tidy), ``table5.md``, ``table5.png`` and
``open_set.json`` into ``--out``.
"""

import argparse
import copy
import inspect
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.metrics import roc_auc_score, roc_curve

from ._threads import limited_threads
from .protocol import stream_from_bunch
from .registry import PROPOSED_ROW, REFERENCE_ROW, BuildContext

__all__ = ["CHECKPOINTS", "ALIGNMENTS", "evaluate", "learners", "main", "open_set_table"]

logger = logging.getLogger(__name__)

#: 1-based tasks after which the open-set scores are evaluated.
CHECKPOINTS = (1, 3, 5, 7, 9)
#: Test-time alignments of Table V.
ALIGNMENTS = ("none", "session")
RETRIEVAL_ROW = "kNN retrieval"
RECOGNIZER_ROW = "analytic-vpr"
#: The kind name of a retrieval method's own score.
NEAREST_FRAME = "nearest-frame cosine"
TPR_LEVEL = 0.95


def _analytic_kinds():
    from sklearn_acil._analytic import SCORE_KINDS

    return SCORE_KINDS


def learners(context):
    """``{row: (estimator, kinds, description)}`` of Table V, unfitted."""
    import sklearn_acil

    kinds = _analytic_kinds()
    methods = {
        REFERENCE_ROW: (
            sklearn_acil.ACILClassifier(projection=context.projection(), random_state=context.random_state),
            kinds,
            "ACILClassifier, JL projection to 384",
        ),
        PROPOSED_ROW: (
            sklearn_acil.make_variant(
                "slam", projection=context.projection(), random_state=context.random_state,
                keep_feature_statistics=True,
            ),
            kinds,
            "make_variant('slam', keep_feature_statistics=True), JL projection to 384",
        ),
    }
    if hasattr(sklearn_acil, "make_place_recognizer"):
        recognizer = _recognizer(sklearn_acil.make_place_recognizer, context)
        methods[RECOGNIZER_ROW] = (
            recognizer, _kinds_of(recognizer),
            "sklearn_acil.make_place_recognizer(); its own SessionAligner bypassed, the benchmark's "
            "alignment applied as to the others",
        )
    import baselines

    methods[RETRIEVAL_ROW] = (baselines.KNNRetrieval(), (NEAREST_FRAME,), "baselines.KNNRetrieval(), 1024-d descriptors")
    return methods


def _recognizer(make, context):
    """The recommended configuration, seeded, keeping the statistics of the feature-space kinds."""
    params = {"random_state": context.random_state} if "random_state" in inspect.signature(make).parameters else {}
    recognizer = make(**params)
    final = recognizer.steps[-1][1] if hasattr(recognizer, "steps") else recognizer
    if "keep_feature_statistics" in final.get_params():
        final.set_params(keep_feature_statistics=True)
    return recognizer


def _kinds_of(recognizer):
    """The kinds a pipeline's final step gives: all of ``score_samples``, else the logit kinds."""
    from sklearn_acil._open_set import _accepts_kind

    final = recognizer.steps[-1][1] if hasattr(recognizer, "steps") else recognizer
    if _accepts_kind(getattr(final, "score_samples", None)):
        return _analytic_kinds()
    return ("max-softmax", "max-logit", "energy")


def _answers(estimator, X, kinds):
    """Top-1 answers and ``{kind: scores}`` of a fitted learner on one session."""
    from sklearn_acil._open_set import open_set_score

    if hasattr(estimator, "steps") and type(estimator.steps[0][1]).__name__ == "SessionAligner":
        # A learner with its own test-time aligner: bypassed, as every learner here
        # gets the benchmark's alignment (none, or the session's).
        estimator = estimator[1:]
    predictions = np.asarray(estimator.predict(X))
    scores = {}
    for kind in kinds:
        try:
            scores[kind] = open_set_score(estimator, X, None if kind == NEAREST_FRAME else kind)
        except ValueError as error:
            logger.warning("open set: %s gives no %s score (%s)", type(estimator).__name__, kind, error)
    return predictions, scores


def _fpr_at_tpr(known, scores, level=TPR_LEVEL):
    """FPR and threshold where the TPR of the learned-place queries first reaches ``level``."""
    fpr, tpr, thresholds = roc_curve(known, scores)
    at = int(np.searchsorted(tpr, level, side="left"))
    return float(fpr[at]), float(thresholds[at])


def _metrics(known, correct, scores):
    """AUROC, FPR at 95 % TPR and recall at 100 % precision of one set of queries."""
    from sklearn_acil.metrics import recall_at_precision

    both = 0 < known.sum() < known.size
    record = {"n_queries": int(known.size), "n_unvisited": int((~known).sum())}
    record["auroc"] = float(roc_auc_score(known, scores)) if both else np.nan
    record["fpr95"] = _fpr_at_tpr(known, scores)[0] if both else np.nan
    record["recall_at_100p"] = recall_at_precision(correct, scores, known, precision=1.0) if known.any() else np.nan
    return record


def evaluate(stream, context, checkpoints=CHECKPOINTS, alignments=ALIGNMENTS):
    """Table V's tidy frame: one row per method, alignment, checkpoint, kind and session.

    ``session`` is a session name or ``"pooled"``. Columns ``auroc``, ``fpr95``,
    ``recall_at_100p`` (pooled and per session), and for the sessions
    ``known_flagged_at_pooled`` and ``unvisited_accepted_at_pooled``: the shares
    at the pooled 95 %-TPR threshold.
    """
    import sklearn_acil

    # After the last task every place is learned: nothing is unvisited.
    checkpoints = [c for c in checkpoints if c < len(stream.tasks)]
    methods = learners(context)
    aligner = sklearn_acil.SessionAligner()
    records, fit_time = [], dict.fromkeys(methods, 0.0)
    learned = np.zeros(0)
    for t in range(max(checkpoints)):
        rows = stream.task_rows(t)
        X, y = stream.X_train[rows], stream.y_train[rows]
        aligner.partial_fit(X)
        for name, (estimator, _, _) in methods.items():
            start = time.perf_counter()
            estimator.partial_fit(X, y, classes=stream.classes)
            fit_time[name] += time.perf_counter() - start
        learned = np.union1d(learned, stream.tasks[t])
        if t + 1 not in checkpoints:
            continue
        logger.info("open set: evaluating after task %d", t + 1)
        for alignment in alignments:
            tests = {
                session: (X_s if alignment == "none" else copy.copy(aligner).set_params(mode="session").transform(X_s), y_s)
                for session, (X_s, y_s) in stream.tests.items()
            }
            for name, (estimator, kinds, _) in methods.items():
                per_session = {s: (_answers(estimator, X_s, kinds), y_s) for s, (X_s, y_s) in tests.items()}
                for kind in kinds:
                    if any(kind not in scores for (_, scores), _ in per_session.values()):
                        continue
                    known = {s: np.isin(y_s, learned) for s, (_, y_s) in per_session.items()}
                    correct = {s: pred == y_s for s, ((pred, _), y_s) in per_session.items()}
                    scores = {s: sc[kind] for s, ((_, sc), _) in per_session.items()}
                    pooled_known = np.concatenate(list(known.values()))
                    pooled_scores = np.concatenate(list(scores.values()))
                    base = {"method": name, "alignment": alignment, "task": t + 1, "kind": kind}
                    records.append(
                        {**base, "session": "pooled",
                         **_metrics(pooled_known, np.concatenate(list(correct.values())), pooled_scores)}
                    )
                    _, threshold = _fpr_at_tpr(pooled_known, pooled_scores)
                    for s in per_session:
                        accepted = scores[s] >= threshold
                        records.append(
                            {**base, "session": s, **_metrics(known[s], correct[s], scores[s]),
                             "known_flagged_at_pooled": float(np.mean(~accepted[known[s]])) if known[s].any() else np.nan,
                             "unvisited_accepted_at_pooled": float(np.mean(accepted[~known[s]])) if (~known[s]).any() else np.nan}
                        )
    frame = pd.DataFrame.from_records(records)
    described = {name: description for name, (_, _, description) in methods.items()}
    return frame, {"fit_seconds": fit_time, "methods": described}


def open_set_table(frame, value="auroc", session="pooled"):
    """``value`` of ``session`` as method x alignment x kind rows and one column per checkpoint."""
    part = frame[frame["session"] == session]
    table = part.pivot_table(index=["method", "alignment", "kind"], columns="task", values=value, sort=False)
    table.columns = [f"after T{c}" for c in table.columns]
    return table


def best_against_retrieval(frame, alignment="session"):
    """Per analytic method and checkpoint: its best kind by pooled AUROC, that AUROC,
    retrieval's, and on how many sessions the best kind's AUROC beats retrieval's."""
    pooled = frame[(frame["session"] == "pooled") & (frame["alignment"] == alignment)]
    sessions = frame[(frame["session"] != "pooled") & (frame["alignment"] == alignment)]
    retrieval = sessions[sessions["method"] == RETRIEVAL_ROW].set_index(["task", "session"])["auroc"]
    retrieval_pooled = pooled[pooled["method"] == RETRIEVAL_ROW].set_index("task")["auroc"]
    rows = []
    for (method, task), part in pooled[pooled["method"] != RETRIEVAL_ROW].groupby(["method", "task"], sort=False):
        best = part.loc[part["auroc"].idxmax()]
        mine = sessions[(sessions["method"] == method) & (sessions["task"] == task) & (sessions["kind"] == best["kind"])]
        theirs = retrieval.reindex(list(zip(mine["task"], mine["session"]))).to_numpy()
        rows.append(
            {"method": method, "task": task, "best kind": best["kind"], "pooled AUROC": best["auroc"],
             "retrieval pooled AUROC": retrieval_pooled.get(task, np.nan),
             "sessions beating retrieval": int(np.sum(mine["auroc"].to_numpy() > theirs)),
             "of": int(len(mine)),
             "R@100P (best kind)": best["recall_at_100p"]}
        )
    return pd.DataFrame(rows)


def plot(frame, path):
    """Pooled AUROC against the checkpoint, one panel per alignment: a colour per kind,
    a line style per method (the feature-space kinds of ACIL and SLAM coincide)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    pooled = frame[frame["session"] == "pooled"]
    kinds = list(dict.fromkeys(pooled["kind"]))
    colours = {kind: plt.get_cmap("tab10")(i % 10) for i, kind in enumerate(kinds)}
    colours[NEAREST_FRAME] = "black"
    methods = list(dict.fromkeys(pooled["method"]))
    styles = dict(zip(methods, ["--", "-", "-.", ":"]))
    fig, axes = plt.subplots(1, len(ALIGNMENTS), figsize=(6.4 * len(ALIGNMENTS), 4.2), sharey=True, squeeze=False)
    for ax, alignment in zip(axes[0], ALIGNMENTS):
        part = pooled[pooled["alignment"] == alignment]
        for (method, kind), rows in part.groupby(["method", "kind"], sort=False):
            ax.plot(rows["task"], rows["auroc"], marker="o", markersize=3, linestyle=styles[method], color=colours[kind])
        ax.axhline(0.9, color="grey", linewidth=0.8, linestyle=":")
        ax.set_title(f"test-time alignment: {alignment}", fontsize=9)
        ax.set_xlabel("after task")
        ax.set_xticks(sorted(set(pooled["task"])))
    axes[0][0].set_ylabel("pooled AUROC, learned vs unvisited places")
    handles = [Line2D([], [], color=colours[k], label=k) for k in kinds]
    handles += [Line2D([], [], color="grey", linestyle=styles[m], label=m) for m in methods]
    axes[0][-1].legend(handles=handles, fontsize=6, ncol=2, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def markdown(frame, info, data_note):
    """``table5.md``: the pooled tables, the comparison with retrieval, the per-session shares."""
    fmt = ".3f"
    sections = [
        "# Table V: unvisited places (open-set scores)",
        data_note,
        "Positives are test queries of places learned so far, negatives queries of places not "
        "learned yet. Higher score = a place I know. Methods: "
        + "; ".join(f"{name}: {text}" for name, text in info["methods"].items()) + ".",
        "## Pooled AUROC (nine test sessions)",
        open_set_table(frame).reset_index().to_markdown(index=False, floatfmt=fmt),
        "## Pooled FPR at 95 % TPR",
        open_set_table(frame, "fpr95").reset_index().to_markdown(index=False, floatfmt=fmt),
        "## Pooled recall at 100 % precision of accepting the top-1 answer",
        open_set_table(frame, "recall_at_100p").reset_index().to_markdown(index=False, floatfmt=fmt),
    ]
    for alignment in ALIGNMENTS:
        sections += [
            f"## Best kind per analytic method against retrieval ({alignment} alignment)",
            "The best kind is picked by its pooled AUROC on these test queries (a report, not a "
            "rule a robot could apply); sessions beating retrieval compare per-session AUROCs.",
            best_against_retrieval(frame, alignment).to_markdown(index=False, floatfmt=fmt),
        ]
    last = max(frame["task"])
    sessions = frame[(frame["session"] != "pooled") & (frame["task"] == last)]
    for value, title in (
        ("auroc", "AUROC per session"),
        ("known_flagged_at_pooled", "share of learned-place queries flagged novel at the pooled 95 %-TPR threshold"),
    ):
        table = sessions.pivot_table(index=["method", "alignment", "kind"], columns="session", values=value, sort=False)
        sections += [f"## After T{last}: {title}", table.reset_index().to_markdown(index=False, floatfmt=fmt)]
    sections.append("Every number (all checkpoints and sessions): `table5.csv`. Plot: `table5.png`.")
    return "\n\n".join(sections) + "\n"


def write(frame, info, data_note, out):
    """Write ``table5.csv``, ``table5.md``, ``table5.png`` and ``open_set.json``; return the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"table5": out / "table5.csv", "table5_md": out / "table5.md", "table5_png": out / "table5.png",
             "json": out / "open_set.json"}
    frame.round(4).to_csv(paths["table5"], index=False)
    paths["table5_md"].write_text(markdown(frame, info, data_note), encoding="utf-8")
    plot(frame, paths["table5_png"])
    payload = {"table": "V", "checkpoints": list(CHECKPOINTS), "alignments": list(ALIGNMENTS), **info,
               "data": data_note, "records": json.loads(frame.to_json(orient="records"))}
    paths["json"].write_text(json.dumps(payload, indent=1), encoding="utf-8")
    return paths


def build_parser():
    parser = argparse.ArgumentParser(prog="python -m benchmarks open-set", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the small data preset")
    parser.add_argument("--out", type=Path, default=Path("open-set-results"), help="output directory")
    parser.add_argument("--seed", type=int, default=0, help="projection and partition seed")
    parser.add_argument("--data-seed", type=int, default=0, help="random_state of make_lifelong_vpr")
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads (0: library default)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    from sklearn_acil import datasets

    params = {"random_state": args.data_seed, **({"preset": "small"} if args.quick else {})}
    stream = stream_from_bunch(datasets.make_lifelong_vpr(**params))
    context = BuildContext(random_state=args.seed, quick=args.quick, n_features=stream.X_train.shape[1])
    data_note = (
        f"Data: `make_lifelong_vpr({', '.join(f'{k}={v!r}' for k, v in params.items())})`, "
        f"{len(stream.tasks)} tasks, {stream.X_train.shape[0]} training rows, "
        f"{sum(len(y) for _, y in stream.tests.values())} test rows in {len(stream.tests)} sessions (not NCLT)."
    )
    start = time.perf_counter()
    with limited_threads(args.threads):
        frame, info = evaluate(stream, context)
    info["seconds"] = time.perf_counter() - start
    paths = write(frame, info, data_note, args.out)
    sys.stdout.write(open_set_table(frame).reset_index().to_markdown(index=False, floatfmt=".3f") + "\n")
    logger.info("open set: %.1f s; wrote %s", info["seconds"], ", ".join(str(p) for p in paths.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
