"""Table IV (place recognition) of ``python -m benchmarks``: written, recomputable, and kept out of Tables I-III."""

import json
from dataclasses import replace
import pickle

import numpy as np
import pandas as pd
import pytest

from benchmarks import place, registry
from benchmarks.__main__ import main
from benchmarks.protocol import stream_from_bunch
from sklearn_acil.datasets import load_digits_stream, make_lifelong_vpr, save_feature_table
from sklearn_acil.metrics import accept_average_precision, localization_error, recall_at_n, recall_at_precision

QUICK = ["--quick", "--no-progress", "--projection-dim", "48", "--jobs", "1"]
METHODS = "acil, slam, vanilla, knn, knn-full, ncm, slda, ranpac, analytic-vpr"
STREAMING = ("kNN retrieval k=1", "kNN retrieval k=10", "Nearest class mean", "Streaming LDA", "RanPAC", "Analytic place recognizer")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("table4")
    status = main([*QUICK, "--methods", METHODS, "--out", str(out)])
    return status, out


def test_table4_files_are_written(quick_run):
    status, out = quick_run
    assert status == 0
    for name in ("table4.csv", "memory_vs_stream.csv", "memory_crossings.csv", "table4_candidates.npz"):
        assert (out / name).stat().st_size > 0, name
    for png in ("recall_at_n.png", "precision_recall.png", "memory_vs_stream.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG", png
    report = (out / "report.md").read_text()
    assert "## Table IV — place recognition" in report and "### Memory against stream length" in report
    payload = json.loads((out / "results.json").read_text())
    assert payload["table4"]["geographic"] is True
    assert {row["method"] for row in payload["table4"]["rows"]} >= {"SLAM (Full, Proposed)", *STREAMING}


def test_table4_has_every_row_without_and_with_alignment(quick_run):
    _, out = quick_run
    table = pd.read_csv(out / "table4.csv")
    expected = {"ACIL (original, one-hot)", "SLAM (Full, Proposed)", "Vanilla", *STREAMING}
    expected |= {"kNN retrieval k=1 (unprojected)", "kNN retrieval k=10 (unprojected)"}
    assert set(table.method) == expected
    modes = table.groupby("method").test_time.apply(lambda modes: tuple(sorted(modes)))
    assert set(modes) == {("none", "session")}
    for column in ("recall_at_1", "recall_at_20", "median_error", "p90_error", "within_25", "auprc", "recall_at_100p"):
        assert table[column].notna().all(), column
    # Recall@N grows with N, and the share within the radius is Recall@1 by definition.
    assert (table.recall_at_1 <= table.recall_at_5).all() and (table.recall_at_10 <= table.recall_at_20).all()
    np.testing.assert_allclose(table.within_25, table.recall_at_1, atol=1e-3)
    # the two k of one kNN run share their database and their ranking, not their vote
    knn = table[table.method.str.startswith("kNN retrieval k=")].set_index(["method", "test_time"])
    np.testing.assert_allclose(knn.loc["kNN retrieval k=1"].recall_at_5, knn.loc["kNN retrieval k=10"].recall_at_5)


def _evaluation(candidates, row_id):
    names = list(candidates["evaluations"])
    i = names.index(f"{row_id}|0")
    return {key: candidates[f"e{i}_{key}"] for key in ("candidates", "confidence", "lookup_positions")}


@pytest.mark.parametrize(
    "method, test_time, row_id",
    [
        ("SLAM (Full, Proposed)", "none", "SLAM (Full, Proposed)"),
        ("SLAM (Full, Proposed)", "session", "SLAM (Full, Proposed) [test-time session]"),
        ("kNN retrieval k=1 (unprojected)", "none", "kNN retrieval k=1 (unprojected)"),
    ],
)
def test_recall_at_1_is_recomputed_from_the_saved_candidates(quick_run, method, test_time, row_id):
    _, out = quick_run
    table = pd.read_csv(out / "table4.csv").set_index(["method", "test_time"])
    with np.load(out / "table4_candidates.npz") as saved:
        queries, match = saved["query_positions"], saved["has_match"]
        evaluation = _evaluation(saved, row_id)
    answers = evaluation["lookup_positions"][evaluation["candidates"]]
    recall = recall_at_n(queries, answers, n=1, radius=25.0)[1]
    assert table.loc[(method, test_time), "recall_at_1"] == pytest.approx(100 * recall, abs=1e-4)
    correct = localization_error(queries, answers[:, 0]) <= 25.0
    ap = accept_average_precision(correct, evaluation["confidence"], match)
    assert table.loc[(method, test_time), "auprc"] == pytest.approx(ap, abs=1e-4)
    r100 = recall_at_precision(correct, evaluation["confidence"], match)
    assert table.loc[(method, test_time), "recall_at_100p"] == pytest.approx(100 * r100, abs=1e-4)


def test_streaming_rows_stay_out_of_tables_1_to_3(quick_run):
    _, out = quick_run
    paper = {"ACIL (original, one-hot)", "SLAM (Full, Proposed)", "Vanilla"}
    for name in ("table1", "table2", "table3", "sessions"):
        frame = pd.read_csv(out / f"{name}.csv")
        assert set(frame.method) <= paper, name


def test_memory_against_stream_length(quick_run):
    _, out = quick_run
    memory = pd.read_csv(out / "memory_vs_stream.csv")
    knn = memory[memory.run == "kNN database (unprojected)"].sort_values("frames")
    frames, mb = knn.frames.to_numpy(), knn.state_mb.to_numpy()
    assert frames[-1] == 1200 and np.all(np.diff(mb) > 0)
    # the database grows by the frames' bytes: 128 values each on the small preset, kept in
    # the descriptors' float32 (plus their labels), and not more than twice that
    per_frame = np.diff(mb * 2**20) / np.diff(frames)
    assert np.all(per_frame >= 128 * 4) and np.all(per_frame < 2 * 128 * 4 + 64)
    crossings = pd.read_csv(out / "memory_crossings.csv")
    assert set(crossings.analytic) == {"ACIL (original, one-hot)", "SLAM (Full, Proposed)", "Analytic place recognizer"}


def test_digits_give_table4_without_geographic_columns(tmp_path):
    out = tmp_path / "digits"
    assert main([*QUICK, "--data", "digits", "--methods", "acil, knn", "--out", str(out)]) == 0
    table = pd.read_csv(out / "table4.csv")
    assert not any(c.startswith(("recall_at_1", "median", "p90", "within")) and c != "recall_at_100p" for c in table.columns)
    assert {"t_last_all", "auprc", "recall_at_100p", "state_mb"} <= set(table.columns)
    assert "no positions" in (out / "report.md").read_text()
    assert not (out / "recall_at_n.png").exists()
    # without positions a top-1 answer is right when its class is: AP recomputed from the saved answers
    with np.load(out / "table4_candidates.npz") as saved:
        assert "query_positions" not in saved
        i = list(saved["evaluations"]).index("ACIL (original, one-hot)|0")
        correct = saved[f"e{i}_lookup_labels"][saved[f"e{i}_candidates"][:, 0]] == saved["query_labels"]
        ap = accept_average_precision(correct, saved[f"e{i}_confidence"], saved["has_match"])
    row = table.set_index(["method", "test_time"]).loc[("ACIL (original, one-hot)", "none")]
    assert row.auprc == pytest.approx(ap, abs=1e-4)


def test_feature_table_with_positions_gives_the_same_table4(tmp_path, quick_run):
    _, embedded = quick_run
    path = tmp_path / "features.parquet"
    save_feature_table(make_lifelong_vpr(preset="small", random_state=0).frame, path)
    out = tmp_path / "features"
    assert main([*QUICK, "--features", str(path), "--tasks", "5", "--methods", "slam, knn", "--out", str(out)]) == 0
    ours = pd.read_csv(out / "table4.csv").set_index(["method", "test_time"]).drop(columns="query_s_per_1000")
    theirs = pd.read_csv(embedded / "table4.csv").set_index(["method", "test_time"]).drop(columns="query_s_per_1000")
    pd.testing.assert_frame_equal(ours, theirs.loc[ours.index], check_exact=False, atol=1e-4)


def test_stream_carries_positions_when_the_data_has_them():
    bunch = make_lifelong_vpr(preset="small", random_state=0)
    stream = stream_from_bunch(bunch)
    assert stream.has_positions
    frame = bunch.frame
    train = (frame.session.astype(str) == str(bunch.train_session)) & (frame.split == "train")
    np.testing.assert_array_equal(stream.train_positions, frame.loc[train, ["x", "y"]].to_numpy())
    assert all(stream.test_positions[s].shape == (stream.tests[s][1].size, 2) for s in stream.sessions)
    # the streamed order is the protocol's: task by task
    order = stream.streamed_order()
    assert sorted(order) == list(range(stream.y_train.size))
    assert np.all(np.diff([np.searchsorted(stream.classes, c) // 4 for c in stream.y_train[order]]) >= 0)
    assert not stream_from_bunch(load_digits_stream(random_state=0)).has_positions


def test_has_match_counts_centroids_and_frames():
    bunch = make_lifelong_vpr(preset="small", random_state=0)
    stream = stream_from_bunch(bunch)
    match = place.has_match(stream, radius=25.0)
    queries = np.concatenate([stream.test_positions[s] for s in place.reported_sessions(stream)])
    frame_distance = np.linalg.norm(queries[:, None, :] - stream.train_positions[None], axis=2).min(axis=1)
    assert np.all(match[frame_distance <= 25.0])
    assert not place.has_match(stream, radius=0.0).any()  # no query stands exactly on a frame or centroid


def test_state_bytes_is_the_pickled_size():
    state = {"a": np.arange(1000.0), "b": list(range(50))}
    assert place.state_bytes(state) == len(pickle.dumps(state, protocol=5))


def test_memory_crossing_of_a_linear_database():
    memory = pd.DataFrame(
        {
            "run": ["kNN database"] * 3 + ["ACIL (original, one-hot)"] * 3,
            "family": ["streaming"] * 3 + ["reference"] * 3,
            "frames": [100, 200, 300] * 2,
            "state_mb": [1.0, 2.0, 3.0, 2.5, 2.5, 2.5],
        }
    )
    crossing = place.memory_crossings(memory).iloc[0]
    assert crossing.crossing_frames == pytest.approx(250.0)
    assert crossing.crossing == "measured range" and crossing.knn_mb_per_1000_frames == pytest.approx(10.0)
    memory.loc[memory.run != "kNN database", "state_mb"] = 5.0
    assert place.memory_crossings(memory).iloc[0].crossing == "extrapolated"


def test_registry_streaming_family_is_table4_only():
    methods = registry.default_registry()
    streaming = [m for m in methods if m.family == registry.STREAMING_FAMILY]
    assert {a for m in streaming for row in m.rows for a in m.aliases[row]} >= {"knn", "ncm", "slda", "ranpac", "analytic-vpr"}
    for group in ("table1", "table2", "table3", "analytic", "baselines"):
        selected = registry.select_rows(methods, [group])
        assert all(m.family != registry.STREAMING_FAMILY for m, _ in selected), group
    table4 = {m.rows[0] for m, _ in registry.select_rows(methods, ["table4"])}
    assert {"SLAM (Full, Proposed)", "Vanilla", registry.REFERENCE_ROW, "Fine-tune", "Analytic place recognizer"} <= table4
    assert all(not m.every_task and m.test_time == registry.PLACE_TEST_TIME_MODES for m in streaming)


def test_place_cost_command_quick(tmp_path):
    from benchmarks.place_cost import main as cost_main

    assert cost_main(["--quick", "--repeats", "1", "--checkpoints", "128,256", "--out", str(tmp_path)]) == 0
    table = pd.read_csv(tmp_path / "place_cost.csv")
    acil = table[table.learner.str.startswith("ACIL")]
    assert list(acil.frames) == [128, 128 + 2048 + 32] and (acil.rows_per_s_B32 > 0).all() and (acil.state_mb > 0).all()
    knn = table[table.learner == "kNN sklearn brute (unprojected)"]
    assert (knn.state_mb.diff().dropna() > 0).all()


def test_table4_leaves_the_validation_session_out_of_every_row(quick_run):
    _, out = quick_run
    stream = stream_from_bunch(make_lifelong_vpr(preset="small", random_state=0))
    validation = place.validation_session(stream)
    assert validation == stream.sessions[0]
    assert place.reported_sessions(stream) == stream.sessions[1:]
    payload = json.loads((out / "results.json").read_text())["table4"]
    assert str(payload["validation_session"]) == str(validation)
    with np.load(out / "table4_candidates.npz") as saved:
        assert 0 not in set(saved["query_session"].tolist())
        assert saved["query_labels"].size == sum(stream.tests[s][1].size for s in stream.sessions[1:])
    # the class accuracy of a Table I row is its sessions' mean after the last task, the first left out
    sessions = pd.read_csv(out / "sessions.csv")
    slam = sessions[(sessions.method == "SLAM (Full, Proposed)") & (sessions.test_time == "none")
                    & (sessions.da_mode == "No DA") & (sessions.metric == "All")]
    last = [c for c in sessions.columns if c.startswith("T")][-1]
    reported = slam[slam.session.astype(str) != str(validation)]
    assert len(reported) == len(stream.sessions) - 1
    table = pd.read_csv(out / "table4.csv").set_index(["method", "test_time"])
    assert table.loc[("SLAM (Full, Proposed)", "none"), "t_last_all"] == pytest.approx(reported[last].mean(), abs=1e-3)


def test_the_recognizer_row_is_the_validation_choice(quick_run):
    _, out = quick_run
    selection = pd.read_csv(out / "recognizer_selection.csv")
    assert len(selection) == 9 and selection.chosen.sum() == 1
    chosen = selection[selection.chosen].iloc[0]
    assert chosen.score == selection.score.max()
    assert chosen.name == selection.index[selection.score == selection.score.max()][0]  # the first of ties
    np.testing.assert_allclose(selection.score, (selection.accuracy_none + selection.accuracy_session) / 2, atol=1e-4)
    assert "chosen on the validation session" in (out / "report.md").read_text()


def test_recognizer_selection_reads_no_reported_session_label():
    stream = stream_from_bunch(make_lifelong_vpr(preset="small", random_state=0))
    context = registry.BuildContext(random_state=0, n_features=stream.X_train.shape[1])
    first = registry._recognizer_selection(stream, context)
    rng = np.random.default_rng(1)
    poisoned = dict(stream.tests)
    for session in place.reported_sessions(stream):
        X, y = stream.tests[session]
        poisoned[session] = (X, rng.permutation(y) + 1000)
    again = registry._recognizer_selection(replace(stream, tests=poisoned), context)
    assert first.session == again.session == stream.sessions[0]
    assert first.best_params == again.best_params
    for key, values in first.results.items():
        np.testing.assert_array_equal(values, again.results[key])
    # the validation session's labels are what it reads: poisoning them changes the scores
    X, y = stream.tests[first.session]
    poisoned[first.session] = (X, rng.permutation(y))
    read = registry._recognizer_selection(replace(stream, tests=poisoned), context)
    assert not np.array_equal(read.results["score"], first.results["score"])
    # the builder takes the choice
    built = registry._recognizer_builder(replace(context, selected=first.best_params))
    assert built[-1].n_codes == first.best_params["n_codes"]
    assert built[-1].relative_reg == first.best_params["relative_reg"]


def test_a_single_test_session_has_no_validation_session():
    stream = stream_from_bunch(make_lifelong_vpr(preset="small", random_state=0))
    only = stream.sessions[2]
    single = replace(stream, tests={only: stream.tests[only]},
                     test_positions={only: stream.test_positions[only]})
    assert place.validation_session(single) is None
    assert place.reported_sessions(single) == [only]
    context = registry.BuildContext(random_state=0, n_features=stream.X_train.shape[1])
    assert registry._recognizer_selection(single, context) is None
    labels, _, sessions = place._queries(single)
    assert labels.size == single.tests[only][1].size and set(sessions.tolist()) == {0}


def test_a_run_of_streaming_methods_only_writes_table4(tmp_path):
    # Tables I-III hold none of its rows: they are empty, not an error.
    out = tmp_path / "streaming"
    assert main([*QUICK, "--methods", "knn, ncm", "--out", str(out)]) == 0
    assert set(pd.read_csv(out / "table4.csv").method) == {"kNN retrieval k=1", "kNN retrieval k=10", "Nearest class mean"}
