"""Table IV, place recognition: what a VPR user measures, after the last task.

Every run without training-time DA whose first step is a ``SessionAligner``
(`registry.Method.in_place_table`: the analytic variants, the ACIL reference, the
neural baselines and the ``"streaming"`` family) is evaluated once more after its
last task, without alignment and with each test session aligned
(`registry.PLACE_TEST_TIME_MODES`), by `evaluate_run` in the run's own process:

- a classifier's N best candidates are its N highest ``predict_proba`` places,
  each located at its place centroid (the mean position of that place's training
  frames, `sklearn_acil.metrics.place_centroids`); its confidence is the top
  probability (max-softmax), or for a classifier without probabilities (nearest
  class mean) its top ``decision_function`` score (cosine similarity to the mean);
- a retrieval method (one with ``kneighbors``) ranks the stored training frames,
  each at its own position; its confidence is the cosine similarity of the
  nearest frame (1 - cosine distance). ``k`` only changes the vote of
  ``predict``, so its rows share their candidates and differ in class accuracy.

The first test session is the table's validation session (`validation_session`):
a method whose hyper-parameters are chosen on a test session (the analytic place
recognizer, `registry.Method.select`) reads that one, and Table IV reports the
other sessions (`reported_sessions`) for every method, so that no reported number
comes from a session a rule has read. With a single test session there is no
validation session: the rules keep their defaults and that session is reported.

The candidates and confidences are kept (``table4_candidates.npz``), and every
number of the table is computed from them by `sklearn_acil.metrics`. Queries of
the reported sessions are pooled (the VPR convention: one threshold for a whole
deployment); the class accuracy column is the mean over the reported sessions
(Table III's mean leaves none out, so the two differ).

The same runs record the pickled size of their fitted learner after each task
(`state_bytes`), which gives memory against stream length.
"""

import logging
import pickle
import re
import time

import numpy as np
import pandas as pd

from .predictions import session_aligned, with_params
from .registry import PLACE_TEST_TIME_MODES, PROPOSED_ROW, REFERENCE_ROW, VARIANT_ROWS

__all__ = [
    "RADIUS",
    "reported_sessions",
    "validation_session",
    "RECALL_N",
    "StateTracker",
    "evaluate",
    "evaluate_run",
    "has_match",
    "place_table",
    "memory_table",
    "memory_crossings",
    "save_candidates",
    "selection_table",
    "write_place_reports",
]

logger = logging.getLogger(__name__)

#: Radius (in the positions' unit, metres on the default data) within which an answer is right.
RADIUS = 25.0
#: The N of Recall@N; also how many candidates are kept per query.
RECALL_N = (1, 5, 10, 20)
#: Distances of the localization-error shares, besides the radius.
WITHIN = (10.0, 25.0)
STATE_MEASURE = (
    "state MB: bytes of pickle.dumps(fitted learner, protocol 5), the whole pipeline (aligner, projection, "
    "learner), counted without copying; for kNN it is the database of stored frames"
)


class _ByteCounter:
    """A file object that only counts what is written to it (pickling without a copy)."""

    def __init__(self):
        self.n_bytes = 0

    def write(self, data):
        size = memoryview(data).nbytes
        self.n_bytes += size
        return size


def state_bytes(estimator):
    """Pickled size of ``estimator`` in bytes (protocol 5: numpy arrays are written, not copied).

    Examples
    --------
    >>> import numpy as np
    >>> state_bytes(np.zeros(1000)) > 8000
    True
    """
    counter = _ByteCounter()
    pickle.dump(estimator, counter, protocol=5)
    return counter.n_bytes


class StateTracker:
    """`run_protocol`'s ``progress`` callback that also records the learner's state size after each task.

    ``sizes`` is ``[(frames streamed so far, state bytes)]``. It is called outside
    the timed fit and predict calls.
    """

    def __init__(self, estimator, stream, report=None):
        self.estimator, self.report = estimator, report
        self.frames = np.cumsum(stream.task_sizes())
        self.sizes = []

    def __call__(self):
        self.sizes.append((int(self.frames[len(self.sizes)]), state_bytes(self.estimator)))
        if self.report is not None:
            self.report()


def validation_session(stream):
    """The test session Table IV's hyper-parameter rules may read: the first, or None with fewer than two."""
    return stream.sessions[0] if len(stream.sessions) > 1 else None


def reported_sessions(stream):
    """The test sessions Table IV reports, in stream order: all but the validation session."""
    validation = validation_session(stream)
    return [session for session in stream.sessions if session != validation]


def _query_view(estimator, method, row):
    """The fitted pipeline as ``row`` predicts with it (its head's parameters, if several)."""
    return estimator if method.heads is None else with_params(estimator, method.heads[row])


def _lookup(final, stream):
    """What a candidate index points at: ``(labels, positions or None)``.

    A classifier's candidates are indices into ``classes_`` (located at their place
    centroids); a retrieval method's are stored frames in streaming order.
    """
    from sklearn_acil.metrics import place_centroids

    if hasattr(final, "kneighbors"):
        order = stream.streamed_order()
        positions = None if not stream.has_positions else stream.train_positions[order]
        return np.asarray(stream.y_train)[order], positions
    classes = np.asarray(final.classes_)
    if not stream.has_positions:
        return classes, None
    labels, centroids = place_centroids(stream.train_positions, stream.y_train)
    index = {label: i for i, label in enumerate(np.asarray(labels).tolist())}
    positions = np.full((classes.size, 2), np.nan)
    for i, label in enumerate(classes.tolist()):
        if label in index:
            positions[i] = centroids[index[label]]
    return classes, positions


def _class_scores(classifier, X):
    """(n_rows, n_classes) scores whose row maximum is the classifier's confidence.

    ``predict_proba`` when the classifier has one (max-softmax); otherwise its
    ``decision_function`` (nearest class mean: the cosine similarity to the class
    mean), a two-class one given as ``[0, score]`` so that the ranking is the same.
    """
    if hasattr(classifier, "predict_proba"):
        return np.asarray(classifier.predict_proba(X), dtype=float)
    scores = np.asarray(classifier.decision_function(X), dtype=float)
    return np.column_stack([np.zeros_like(scores), scores]) if scores.ndim == 1 else scores


def evaluate(estimator, method, row, mode, stream, n=max(RECALL_N)):
    """Top-``n`` candidates and top-1 confidence of one Table IV evaluation of a fitted run.

    Parameters
    ----------
    estimator : fitted pipeline whose first step is a ``SessionAligner``
    method : registry.Method
    row : str
        One of ``method.rows`` (its head, if the run has several).
    mode : str
        ``"none"`` (the session as it is) or a ``SessionAligner`` mode.
    stream : protocol.ClassIncrementalStream
    n : int
        Candidates kept per query.

    Returns
    -------
    dict
        ``kind`` ("classifier" or "retrieval"), ``candidates`` (n_queries, k) int
        indices into ``lookup_labels`` / ``lookup_positions``, ``confidence``
        (n_queries,), ``query_time_s`` (alignment, features and scoring of every
        session), queries of the reported sessions in stream order.
    """
    view = _query_view(estimator, method, row)
    aligner, rest = view[0], view[1:]
    final = rest[-1]
    retrieval = hasattr(final, "kneighbors")
    candidates, confidence, elapsed = [], [], 0.0
    for session in reported_sessions(stream):
        X = stream.tests[session][0]
        started = time.perf_counter()
        X_in = X if mode == "none" else session_aligned(aligner, mode, X)
        if retrieval:
            features = rest[:-1].transform(X_in) if len(rest) > 1 else X_in
            distance, index = final.kneighbors(features, n_neighbors=min(n, stream.y_train.size), return_distance=True)
            top, score = index, 1.0 - distance[:, 0]
        else:
            scores = _class_scores(rest, X_in)
            # stable: equal scores keep the order of classes_
            top = np.argsort(-scores, axis=1, kind="stable")[:, :n]
            score = np.take_along_axis(scores, top[:, :1], axis=1)[:, 0]
        elapsed += time.perf_counter() - started
        candidates.append(np.asarray(top, dtype=np.int64))
        confidence.append(np.asarray(score, dtype=float))
    labels, positions = _lookup(final, stream)
    return {
        "kind": "retrieval" if retrieval else "classifier",
        "candidates": np.concatenate(candidates),
        "confidence": np.concatenate(confidence),
        "lookup_labels": labels,
        "lookup_positions": positions,
        "query_time_s": elapsed,
    }


def evaluate_run(estimator, method, rows, stream, records, sizes, selection=None):
    """Attach the Table IV evaluations, the state sizes and the run's validation selection
    (`registry.Method.select`, or None) to a run's records (in place)."""
    memory = state_bytes(estimator)
    chosen = None if selection is None else dict(selection)  # session, best_params, results
    for row in rows:
        for mode in PLACE_TEST_TIME_MODES:
            record = records[row, mode]
            record.place = evaluate(estimator, method, row, mode, stream) | {"state_bytes": memory, "selection": chosen}
            record.state_bytes = list(sizes)


def _queries(stream):
    """Pooled queries of the reported sessions: ``(labels, positions or None, session index)``.

    The session index counts in ``stream.sessions`` (the validation session, when
    there is one, is index 0 and has no query here).
    """
    reported = reported_sessions(stream)
    labels = np.concatenate([stream.tests[s][1] for s in reported])
    sessions = np.concatenate([np.full(stream.tests[s][1].size, stream.sessions.index(s)) for s in reported])
    positions = None
    if stream.has_positions:
        positions = np.concatenate([stream.test_positions[s] for s in reported])
    return labels, positions, sessions


def has_match(stream, radius=RADIUS):
    """Whether each pooled query has a true match among what was learned.

    With positions: a learned place's centroid **or** a stored training frame lies
    within ``radius`` of the query (after the last task every training place is
    learned and every frame stored). The frames count too so that one definition
    serves classifiers (answers at centroids) and retrieval (answers at frames):
    no right answer of either can come from a query without a match. Without
    positions: the query's class was learned.
    """
    from sklearn.neighbors import KDTree

    from sklearn_acil.metrics import place_centroids

    labels, positions, _ = _queries(stream)
    if positions is None:
        return np.isin(labels, np.unique(stream.y_train))
    from sklearn_acil.metrics import localization_error

    _, centroids = place_centroids(stream.train_positions, stream.y_train)
    near = np.zeros(labels.size, dtype=bool)
    for points in (np.asarray(centroids), stream.train_positions):
        _, nearest = KDTree(points).query(positions, k=1)
        # the distance as `_correct` computes it, so that a right answer always has a match
        near |= localization_error(positions, points[nearest[:, 0]]) <= radius
    return near


def _correct(place, query_labels, query_positions, radius=RADIUS):
    """Whether each top-1 answer is right: within ``radius`` (positions), else the right class."""
    from sklearn_acil.metrics import localization_error

    top = place["candidates"][:, 0]
    if query_positions is None:
        return place["lookup_labels"][top] == query_labels, None
    error = localization_error(query_positions, place["lookup_positions"][top])
    return error <= radius, error


def _evaluation_metrics(place, query_labels, query_positions, match):
    from sklearn_acil.metrics import accept_average_precision, recall_at_n, recall_at_precision

    correct, error = _correct(place, query_labels, query_positions)
    values = {
        "auprc": accept_average_precision(correct, place["confidence"], match),
        "recall_at_100p": 100 * recall_at_precision(correct, place["confidence"], match, precision=1.0),
    }
    if query_positions is not None:
        recalls = recall_at_n(query_positions, place["lookup_positions"][place["candidates"]], n=RECALL_N, radius=RADIUS)
        values |= {f"recall_at_{n}": 100 * recalls[n] for n in RECALL_N}
        values |= {"median_error": float(np.median(error)), "p90_error": float(np.percentile(error, 90))}
        values |= {f"within_{d:g}": 100 * float(np.mean(error <= d)) for d in WITHIN}
    n_queries = place["candidates"].shape[0]
    values |= {
        "state_mb": place["state_bytes"] / 2**20,
        "query_s_per_1000": 1000 * place["query_time_s"] / n_queries,
    }
    return values


def _place_results(method_results):
    """The `experiment.MethodResult` rows that carry Table IV evaluations."""
    return [r for r in method_results if r.ok and r.records[0].place is not None]


def _column_order(geographic):
    columns = ["method", "family", "test_time", "t_last_all"]
    if geographic:
        columns += [f"recall_at_{n}" for n in RECALL_N] + ["median_error", "p90_error"]
        columns += [f"within_{d:g}" for d in WITHIN]
    return columns + ["auprc", "recall_at_100p", "state_mb", "query_s_per_1000"]


def _reported_index(record, stream):
    """Where the reported sessions are in a record's per-session accuracies."""
    return [list(record.sessions).index(session) for session in reported_sessions(stream)]


def place_table(method_results, stream):
    """Table IV: one line per row and test-time mode, means over seeds (percent where a share).

    Without positions the geographic columns (Recall@N, errors, shares) are left
    out, and AUPRC and recall at 100 % precision count a top-1 answer right when
    its class is.
    """
    labels, positions, _ = _queries(stream)
    match = has_match(stream)
    records = []
    for result in _place_results(method_results):
        per_seed = [
            _evaluation_metrics(record.place, labels, positions, match)
            | {"t_last_all": 100 * float(np.mean(record.all[-1][_reported_index(record, stream)]))}
            for record in result.records
        ]
        mean = {key: float(np.mean([values[key] for values in per_seed])) for key in per_seed[0]}
        records.append({"method": result.row, "family": result.family, "test_time": result.test_time} | mean)
    return pd.DataFrame.from_records(records, columns=_column_order(positions is not None))


def _recall_curve(place, query_positions, n_max):
    from sklearn_acil.metrics import recall_at_n

    ns = tuple(range(1, n_max + 1))
    recalls = recall_at_n(query_positions, place["lookup_positions"][place["candidates"]], n=ns, radius=RADIUS)
    return np.array([100 * recalls[n] for n in ns])


def _best_neural(table):
    """The neural baseline with the highest class accuracy without alignment, or None."""
    neural = table[(table.family == "baseline") & (table.test_time == "none")]
    return None if neural.empty else neural.sort_values("t_last_all", ascending=False, kind="stable").method.iloc[0]


def memory_table(method_results):
    """State MB after each task of every Table IV run (first seed): long ``run, frames, state_mb``."""
    records, seen = [], set()
    for result in _place_results(method_results):
        run = _run_name(result.row)
        if run in seen or not result.records[0].state_bytes:
            continue
        seen.add(run)
        for frames, size in result.records[0].state_bytes:
            records.append({"run": run, "family": result.family, "frames": frames, "state_mb": size / 2**20})
    return pd.DataFrame.from_records(records, columns=["run", "family", "frames", "state_mb"])


def _run_name(row):
    """One name per training run: kNN's k heads share their database."""
    return re.sub(r"^kNN retrieval k=\d+", "kNN database", row)


def memory_crossings(memory):
    """Where each kNN database's measured size reaches the state of ACIL, SLAM and the recognizer.

    kNN's size is linear in the frames stored, so the crossing is where the
    least-squares line through its measured sizes reaches the other run's size
    after the last task; it is labelled measured when it falls between the first
    and last measured stream lengths, extrapolated otherwise.
    """
    analytic = [REFERENCE_ROW, PROPOSED_ROW, "Analytic place recognizer"]
    records = []
    for knn in [run for run in memory.run.unique() if run.startswith("kNN database")]:
        line = memory[memory.run == knn]
        slope, intercept = np.polyfit(line.frames.to_numpy(float), line.state_mb.to_numpy(float), 1)
        for other in analytic:
            sizes = memory[memory.run == other]
            if sizes.empty:
                continue
            target = float(sizes.state_mb.iloc[-1])
            frames = (target - intercept) / slope if slope > 0 else np.inf
            inside = line.frames.min() <= frames <= line.frames.max()
            records.append(
                {
                    "knn": knn,
                    "analytic": other,
                    "analytic_mb_first": float(sizes.state_mb.iloc[0]),
                    "analytic_mb_last": target,
                    "knn_mb_per_1000_frames": 1000 * slope,
                    "crossing_frames": frames,
                    "crossing": "measured range" if inside else "extrapolated",
                }
            )
    return pd.DataFrame.from_records(
        records,
        columns=["knn", "analytic", "analytic_mb_first", "analytic_mb_last", "knn_mb_per_1000_frames", "crossing_frames", "crossing"],
    )


def save_candidates(method_results, stream, path):
    """Every Table IV evaluation's candidates and confidences, and the queries, as one ``.npz``.

    Keys: ``query_labels``, ``query_positions`` (absent without positions),
    ``query_session``, ``has_match``, ``evaluations`` (``row_id|seed`` of each
    evaluation ``i``), and per evaluation ``e{i}_candidates``, ``e{i}_confidence``,
    ``e{i}_lookup_labels``, ``e{i}_lookup_positions``: the positions of a
    candidate are ``lookup_positions[candidates]``.
    """
    labels, positions, sessions = _queries(stream)
    arrays = {"query_labels": _plain(labels), "query_session": sessions, "has_match": has_match(stream)}
    if positions is not None:
        arrays["query_positions"] = positions
    names = []
    for result in _place_results(method_results):
        for seed, record in zip(result.seeds, result.records):
            i = len(names)
            names.append(f"{result.row_id}|{seed}")
            arrays[f"e{i}_candidates"] = record.place["candidates"].astype(np.int32)
            arrays[f"e{i}_confidence"] = record.place["confidence"]
            arrays[f"e{i}_lookup_labels"] = _plain(record.place["lookup_labels"])
            if record.place["lookup_positions"] is not None:
                arrays[f"e{i}_lookup_positions"] = record.place["lookup_positions"]
    arrays["evaluations"] = np.array(names, dtype=str)
    np.savez_compressed(path, **arrays)
    return path


def _plain(labels):
    """Labels as an array ``np.load`` reads without pickle (numbers, or text)."""
    labels = np.asarray(labels)
    return labels.astype(str) if labels.dtype == object else labels


# ---------------------------------------------------------------- figures


def _figure_rows(table):
    """The rows drawn in the Recall@N figure: the paper's reference rows, the best neural one, the new ones."""
    wanted = [PROPOSED_ROW, VARIANT_ROWS["vanilla"], REFERENCE_ROW, _best_neural(table)]
    wanted += list(table[table.family == "streaming"].method.unique())
    present = set(table.method)
    # kNN's k > 1 heads share the k = 1 ranking: their curves would hide under it
    shared = {m for m in present if m.startswith("kNN retrieval k=") and not m.startswith("kNN retrieval k=1")}
    return [m for m in dict.fromkeys(wanted) if m is not None and m in present - shared]


def _places_by_row(method_results):
    return {(r.row, r.test_time): r.records[0].place for r in _place_results(method_results)}


def plot_recall_curves(method_results, stream, table, path):
    """Recall@N for N = 1..20 at the radius, without and with each session aligned; None without positions."""
    from .plots import DPI, _matplotlib

    _, positions, _ = _queries(stream)
    if positions is None or table.empty:
        return None
    plt = _matplotlib()
    places = _places_by_row(method_results)
    rows = _figure_rows(table)
    if not rows:
        return None
    n_max = max(RECALL_N)
    fig, axes = plt.subplots(1, len(PLACE_TEST_TIME_MODES), figsize=(12, 4.6), sharey=True)
    for ax, mode in zip(np.atleast_1d(axes), PLACE_TEST_TIME_MODES):
        for index, row in enumerate(rows):
            if (row, mode) not in places:
                continue
            curve = _recall_curve(places[row, mode], positions, n_max)
            style = {"linewidth": 3.0, "color": "#c00000", "zorder": 10} if row == PROPOSED_ROW else {"linewidth": 1.4}
            ax.plot(np.arange(1, curve.size + 1), curve, marker="o", markersize=3, label=row, **style)
        ax.set_title(f"test-time alignment: {mode}")
        ax.set_xlabel("N (candidates)")
        ax.set_xticks([1, 5, 10, 15, 20])
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel(f"Recall@N within {RADIUS:g} m (%)")
    np.atleast_1d(axes)[-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_precision_recall(method_results, stream, table, path):
    """Precision-recall of accepting the top-1 answer for SLAM, the best neural baseline and kNN."""
    from sklearn_acil.metrics import accept_precision_recall

    from .plots import DPI, _matplotlib

    if table.empty:
        return None
    labels, positions, _ = _queries(stream)
    match = has_match(stream)
    places = _places_by_row(method_results)
    rows = [PROPOSED_ROW, _best_neural(table), "kNN retrieval k=1", "kNN retrieval k=1 (unprojected)"]
    rows = [r for r in dict.fromkeys(rows) if r is not None and r in set(table.method)]
    if not rows:
        return None
    plt = _matplotlib()
    fig, axes = plt.subplots(1, len(PLACE_TEST_TIME_MODES), figsize=(11, 4.4), sharey=True)
    for ax, mode in zip(np.atleast_1d(axes), PLACE_TEST_TIME_MODES):
        for row in rows:
            if (row, mode) not in places:
                continue
            place = places[row, mode]
            correct, _ = _correct(place, labels, positions)
            precision, recall, _ = accept_precision_recall(correct, place["confidence"], match)
            ax.plot(100 * np.asarray(recall), 100 * np.asarray(precision), label=row, drawstyle="steps-post")
        ax.set_title(f"test-time alignment: {mode}")
        ax.set_xlabel("recall (% of queries with a match)")
        ax.set_xlim(0, 100)
        ax.set_ylim(0, 101)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("precision of accepted top-1 answers (%)")
    np.atleast_1d(axes)[-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_memory(memory, crossings, path):
    """State MB against frames streamed, one line per run, the kNN databases dashed."""
    from .plots import DPI, _matplotlib

    if memory.empty:
        return None
    plt = _matplotlib()
    fig, ax = plt.subplots(figsize=(8, 4.6))
    for run, line in memory.groupby("run", sort=False):
        style = {"linestyle": "--", "linewidth": 2.0} if run.startswith("kNN database") else {"linewidth": 1.3}
        if run == PROPOSED_ROW:
            style |= {"color": "#c00000", "linewidth": 2.5}
        ax.plot(line.frames, line.state_mb, marker="o", markersize=3, label=run, **style)
    for row in crossings[crossings.crossing == "measured range"].itertuples(index=False):
        ax.axvline(row.crossing_frames, color="#888888", linewidth=0.8, linestyle=":")
    ax.set_yscale("log")
    ax.set_xlabel("training frames streamed")
    ax.set_ylabel("state MB (pickled learner, log scale)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


# ---------------------------------------------------------------- report

_DISPLAY = {
    "method": "Method",
    "test_time": "Test-time alignment",
    "t_last_all": "All (%)",
    "median_error": "median error",
    "p90_error": "p90 error",
    "auprc": "AUPRC",
    "recall_at_100p": "R@100P (%)",
    "state_mb": "state MB",
    "query_s_per_1000": "query s / 1000",
}


def _display(table, last):
    shown = table.drop(columns=["family"]).rename(
        columns=_DISPLAY
        | {f"recall_at_{n}": f"R@{n} (%)" for n in RECALL_N}
        | {f"within_{d:g}": f"within {d:g} (%)" for d in WITHIN}
        | {"t_last_all": f"All {last} (%)"}
    )
    return shown


def markdown_section(table, memory, crossings, stream, last, unavailable=(), selection=None):
    """Table IV, the validation selection and memory against stream length as Markdown."""
    if table.empty:
        return []
    geographic = stream.has_positions
    lines = [
        "## Table IV — place recognition",
        "",
        "Not in the paper. After the last task, every method trained without training-time DA (the analytic "
        "variants, the ACIL reference, the neural baselines) and the streaming baselines (kNN retrieval, nearest "
        "class mean, streaming LDA, RanPAC, the analytic place recognizer; reported here only, not in Tables I-III), "
        "each without alignment (`none`) and with each test session aligned (`session`). "
        f"`All {last}`: class accuracy after the last task, mean over the reported sessions. {_sessions_note(stream)}",
        "",
    ]
    if geographic:
        lines += [
            f"Queries of the reported sessions pooled. R@N: a query is a hit when one of its N best candidates lies within "
            f"{RADIUS:g} m (position units) of it; a classifier's candidates are its N most probable places at their "
            "place centroids (mean position of the place's training frames), kNN's the N nearest stored frames at "
            "their own positions. Errors: distance from the query to its top-1 answer (median, 90th percentile; "
            f"`within 25` equals R@1 by definition). AUPRC and R@100P: accepting the top-1 answer when its confidence "
            f"(max-softmax for classifiers, cosine similarity to the nearest class mean for NCM, to the nearest frame for kNN) passes a threshold; right = "
            f"within {RADIUS:g} m; a query has a match when a learned place's centroid or a stored training frame lies "
            f"within {RADIUS:g} m of it; recall counts accepted right answers among those queries.",
            "",
        ]
    else:
        lines += [
            "This data has no positions: the geographic columns (Recall@N, localization errors and shares) are left "
            "out. AUPRC and R@100P accept the top-1 answer by its confidence (max-softmax; cosine similarity to the class mean for NCM, to the "
            "nearest frame for kNN) and count it right when its class is the query's; a query has a match when its "
            "class was learned.",
            "",
        ]
    lines += [
        "kNN rows: `kNN retrieval k=…` stores the rows every baseline gets (JL-projected to the projection width "
        "when the data is wider); `(unprojected)` stores the rows as given (the 1024-d descriptors on the default "
        "data). k only changes the vote of the class prediction (`All`); both k share one database, one ranking and "
        f"so the same R@N and precision-recall. RanPAC: {_ranpac_note()}. {STATE_MEASURE}. Query time: alignment, "
        "features and scoring of every session, per 1,000 frames, one thread, on a shared machine (noisy).",
        "",
        _display(table, last).to_markdown(index=False, floatfmt=".2f"),
        "",
    ]
    for row, reason in unavailable:
        lines += [f"- {row}: not run ({reason}).", ""]
    lines += _selection_lines(selection)
    if not memory.empty:
        wide = memory.pivot_table(index="frames", columns="run", values="state_mb", sort=False)
        wide.index = wide.index.astype(int).astype(str)  # frame counts, not floats
        lines += [
            "### Memory against stream length",
            "",
            "Measured state MB (pickled learner) after each task of the same runs, against the training frames "
            "streamed so far (`memory_vs_stream.csv`, `memory_vs_stream.png`).",
            "",
            wide.reset_index().to_markdown(index=False, floatfmt=".2f"),
            "",
        ]
        if not crossings.empty:
            lines += [
                "Where a kNN database (linear in the frames: least-squares line through its measured sizes) reaches "
                "the analytic state after the last task:",
                "",
                crossings.to_markdown(index=False, floatfmt=".1f"),
                "",
            ]
    return lines


def _sessions_note(stream):
    validation = validation_session(stream)
    if validation is None:
        return "With one test session there is no validation session: every rule keeps its defaults."
    return (
        f"Reported sessions: {', '.join(map(str, reported_sessions(stream)))}. Session {validation} is the "
        "validation session, left out of every row: the analytic place recognizer's constants are chosen on it "
        "(`select_place_recognizer`, below), so the class accuracies here differ from Table III's means over every session."
    )


def selection_table(method_results):
    """Every candidate a run's ``select`` scored on the validation session, one line per candidate and seed."""
    records = []
    for result in _place_results(method_results):
        if result.test_time != "none":
            continue
        for seed, record in zip(result.seeds, result.records):
            chosen = record.place.get("selection")
            if chosen is None:
                continue
            results = chosen["results"]
            best = chosen["best_params"]
            for i in range(len(results["score"])):
                line = {"method": result.row, "seed": seed, "session": chosen["session"]}
                line |= {key: results[key][i].item() for key in results}
                line["chosen"] = all(line[key] == best[key] for key in ("n_codes", "n_tables", "relative_reg"))
                records.append(line)
    return pd.DataFrame.from_records(records)


def _selection_lines(selection):
    if selection is None or selection.empty:
        return []
    shown = selection.drop(columns=["method"]).copy()
    for column in ("accuracy_none", "accuracy_session", "score"):
        shown[column] = 100 * shown[column]
    return [
        "### The analytic place recognizer's constants, chosen on the validation session",
        "",
        "`sklearn_acil.select_place_recognizer`: each `n_codes x n_tables` learns the training rows once, each "
        "`relative_reg` is scored on the validation session by the mean of its accuracy without alignment and with "
        "the session aligned (%); the best is chosen (a tie: the first listed) and streamed as the table's "
        "`Analytic place recognizer` (`recognizer_selection.csv`).",
        "",
        shown.to_markdown(index=False, floatfmt=".2f"),
        "",
    ]


def _ranpac_note():
    from .registry import RANPAC_COMPONENTS

    return f"M = {RANPAC_COMPONENTS:,} random ReLU features (the paper's 10,000 does not fit this machine's budget)"


def write_place_reports(method_results, stream, out_dir, last, unavailable=()):
    """Write ``table4.csv``, ``memory_vs_stream.csv``, the candidates ``.npz`` and the PNGs.

    Returns
    -------
    (written, payload, markdown_lines)
        Files by kind, the ``results.json`` entry, and the report's section;
        all empty when no run has a Table IV evaluation.
    """
    from pathlib import Path

    out = Path(out_dir)
    table = place_table(method_results, stream)
    if table.empty:
        return {}, {}, []
    memory = memory_table(method_results)
    crossings = memory_crossings(memory)
    written = {}
    selection = selection_table(method_results)
    frames = [("table4", table), ("memory_vs_stream", memory), ("memory_crossings", crossings)]
    if not selection.empty:
        frames.append(("recognizer_selection", selection))
    for name, frame in frames:
        frame.round(4).to_csv(out / f"{name}.csv", index=False)
        written[name] = out / f"{name}.csv"
    written["table4_candidates"] = save_candidates(method_results, stream, out / "table4_candidates.npz")
    for name, path in (
        ("recall_at_n_png", plot_recall_curves(method_results, stream, table, out / "recall_at_n.png")),
        ("precision_recall_png", plot_precision_recall(method_results, stream, table, out / "precision_recall.png")),
        ("memory_vs_stream_png", plot_memory(memory, crossings, out / "memory_vs_stream.png")),
    ):
        if path is not None:
            written[name] = path
    payload = {
        "table4": {
            "radius": RADIUS,
            "geographic": stream.has_positions,
            "state_measure": STATE_MEASURE,
            "rows": table.to_dict(orient="records"),
            "unavailable": [{"method": row, "reason": reason} for row, reason in unavailable],
            "validation_session": validation_session(stream),
            "reported_sessions": reported_sessions(stream),
            "recognizer_selection": selection.to_dict(orient="records"),
        },
        "memory_vs_stream": {
            "rows": memory.to_dict(orient="records"),
            "crossings": crossings.to_dict(orient="records"),
        },
    }
    lines = markdown_section(table, memory, crossings, stream, last, unavailable, selection)
    return written, payload, lines
