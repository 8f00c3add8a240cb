"""``python -m benchmarks speed`` on tiny sizes (no timing assertions), the naive Eq. 16 form, the public form."""

import json

import numpy as np
import pytest

from benchmarks.speed import (
    CONTESTANTS,
    DEVICE_CONTESTANTS,
    OURS_READY,
    OURS_READY_F32,
    OURS_READY_F32_COMPUTE,
    PUBLIC_F32,
    PUBLIC_F64,
    PublicRecursiveForm,
    _device_run,
    _square_gemm,
    _Stream,
    build_parser,
    gemm_rate,
    main,
    measure,
    missed_targets,
    naive_woodbury_step,
    peak_memory,
    render,
    render_side_by_side,
    render_thread_sweep,
    side_by_side,
    thread_sweep,
)

TINY = dict(d=8, batch=32, n_classes=4, n_calls=2, slow_calls=1, memory_rows=(50, 200), gemm_size=32)


def test_naive_woodbury_stream_equals_ridge_on_all_rows():
    rng = np.random.default_rng(0)
    d, n_classes, reg = 6, 3, 0.1
    K, Q = np.eye(d) / reg, np.zeros((d, n_classes))
    chunks = [rng.normal(size=(n, d)) for n in (5, 1, 9)]
    labels = [rng.integers(0, n_classes, size=len(X)) for X in chunks]
    for X, y in zip(chunks, labels):
        K, Q = naive_woodbury_step(K, Q, X, np.eye(n_classes)[y])
    X = np.concatenate(chunks)
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    Y = np.eye(n_classes)[np.concatenate(labels)]
    W_joint = np.linalg.solve(reg * np.eye(d) + X.T @ X, X.T @ Y)
    np.testing.assert_allclose(K @ Q, W_joint, rtol=1e-9, atol=1e-12)


def test_gemm_rate_is_positive():
    assert gemm_rate(16, repeats=1) > 0


@pytest.fixture(scope="module")
def tiny_result():
    return measure(**TINY)


def test_measure_reports_every_method(tiny_result):
    names = [row["method"] for row in tiny_result["throughput"]]
    for solver in ("cholesky", "woodbury", "auto"):
        assert any(f"solver={solver!r}" in name for name in names)
    assert any(name.startswith("naive Eq. 16") for name in names)
    assert any("RidgeClassifier" in name for name in names)
    assert any("SGDClassifier" in name for name in names)
    for row in tiny_result["throughput"]:
        assert row["rows_per_s"] > 0
        assert row["ratio_to_gram_bound"] == pytest.approx(row["rows_per_s"] / tiny_result["gram_bound_rows_per_s"])
    assert tiny_result["gram_bound_rows_per_s"] == pytest.approx(tiny_result["gemm_flops_per_s"] / (2 * 8**2))


def test_measure_memory_rows(tiny_result):
    memory = tiny_result["memory"]
    assert [m["rows_streamed"] for m in memory] == [50, 200]
    assert all(m["peak_mb"] > 0 for m in memory)
    peaks = [m["peak_mb"] for m in memory]
    assert tiny_result["targets"]["memory_growth"] == pytest.approx(max(peaks) / min(peaks) - 1)


def test_render_has_targets(tiny_result):
    text = render(tiny_result)
    assert "GFLOP/s" in text and "naive Eq. 16" in text and "peak memory growth" in text
    assert "| >= 0.8 |" in text and "| >= 20x |" in text and "| <= 5% |" in text


def test_side_by_side_goals_are_named_in_the_column_titles():
    row = {"d": 384, "batch": 2048, "threads": 1, "auto / gram bound": 0.9, "gram_bound_rows_per_s": 1.0}
    row.update({f"predict-ready / {PUBLIC_F64}": 2.5, f"predict-ready / {PUBLIC_F32}": 0.5})
    text = render_side_by_side({"contestants": [], "rows": [row], "config": {"n_classes": 3, "rounds": 1, "turn_rows": 4}})
    for title in ("predict-ready / public f64 (goal >= 2)", "predict-ready / public f32 (goal >= 1)"):
        assert title in text
    assert "auto / Gram bound (goal >= 0.8 at 384, 2048)" in text
    assert "2.50 (met)" in text and "0.50 (NO)" in text and "0.90 (met)" in text


def test_speed_command_writes_files(tmp_path, capsys):
    argv = ["--d", "8", "--batch", "32", "--classes", "4", "--calls", "2", "--slow-calls", "1"]
    argv += ["--memory-rows", "40,80", "--gemm-size", "32", "--out", str(tmp_path)]
    argv += ["--configs", "8x4", "--thread-counts", "1", "--rounds", "1", "--turn-rows", "4", "--memory-calls", "0", "--settle", "0"]
    assert main(argv + ["--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "rows_per_s" in out and "Side by side with the public ACIL code's form" in out
    payload = json.loads((tmp_path / "speed.json").read_text())
    assert payload["config"]["d"] == 8 and payload["config"]["threads"] == 0
    assert [(r["d"], r["batch"], r["threads"]) for r in payload["side_by_side"]["rows"]] == [(8, 4, 1)]
    assert (tmp_path / "speed.md").read_text().startswith("Streaming speed at d=8")


def test_speed_command_rejects_bad_sizes(tmp_path):
    assert main(["--d", "0", "--out", str(tmp_path)]) == 2
    assert main(["--configs", "384x0", "--out", str(tmp_path)]) == 2
    assert main(["--thread-counts", "0", "--out", str(tmp_path)]) == 2
    assert main(["--settle", "-1", "--out", str(tmp_path)]) == 2


def test_speed_through_module_entry(tmp_path):
    from benchmarks.__main__ import main as cli

    argv = ["speed", "--d", "4", "--batch", "8", "--classes", "2", "--calls", "1", "--slow-calls", "1", "--configs", ""]
    assert cli(argv + ["--memory-rows", "16", "--gemm-size", "8", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "speed.json").is_file()


def test_speed_package_runs_as_a_module():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-m", "benchmarks.speed", "--help"], capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: python -m benchmarks speed")


def test_public_form_stream_equals_ridge_on_all_rows():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(3)
    d, n_classes, reg = 6, 3, 0.1
    X = rng.normal(size=(40, d))
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    Y = np.eye(n_classes)[rng.integers(0, n_classes, size=40)]
    form = PublicRecursiveForm(d, n_classes, reg=reg, dtype=torch.float64)
    for rows in np.array_split(np.arange(40), [1, 7, 30]):
        form.partial_fit(torch.from_numpy(X[rows]), torch.from_numpy(Y[rows]))
    W_joint = np.linalg.solve(reg * np.eye(d) + X.T @ X, X.T @ Y)
    np.testing.assert_allclose(form.weights.numpy(), W_joint, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(form.decision_function(torch.from_numpy(X[:2])).numpy(), X[:2] @ W_joint, atol=1e-9)


@pytest.fixture(scope="module")
def tiny_side_by_side():
    return side_by_side(
        configs=((8, 4), (6, 16)), threads=(1,), n_classes=3, rounds=2, turn_rows=8, gemm_size=16, memory=None, progress=False,
        settle=0.0,
    )


def test_side_by_side_reports_every_contestant_and_ratio(tiny_side_by_side):
    rows = tiny_side_by_side["rows"]
    assert [(r["d"], r["batch"], r["threads"]) for r in rows] == [(8, 4, 1), (6, 16, 1)]
    assert rows[0]["calls_per_turn"] == 2 and rows[1]["calls_per_turn"] == 1
    for row in rows:
        for name in tiny_side_by_side["contestants"]:
            assert row[f"{name} rows/s"] > 0
        assert row["gram_bound_rows_per_s"] == pytest.approx(row["gemm_flops_per_s"] / (2 * row["d"] ** 2))
        assert row["auto / gram bound"] == pytest.approx(row["ours auto rows/s"] / row["gram_bound_rows_per_s"])
        if PUBLIC_F64 in tiny_side_by_side["contestants"]:
            assert row[f"predict-ready / {PUBLIC_F64}"] == pytest.approx(
                row[f"{OURS_READY} rows/s"] / row[f"{PUBLIC_F64} rows/s"]
            )
    text = render_side_by_side(tiny_side_by_side)
    assert "Rows/s:" in text and "auto / Gram bound" in text


def test_peak_memory_runs_each_contestant_in_its_own_process():
    names = [OURS_READY] + ([PUBLIC_F32] if CONTESTANTS[PUBLIC_F32][1] and _has_torch() else [])
    measured = peak_memory(8, 4, 2, names=names, n_classes=3)
    if not measured:
        pytest.skip("no /proc/self/clear_refs on this system")
    assert [m["contestant"] for m in measured] == names
    assert all(m["peak_mb"] >= 0 and m["calls"] == 2 for m in measured)


def _has_torch():
    import importlib.util

    return importlib.util.find_spec("torch") is not None


def test_missed_targets_counts_a_ratio_above_the_bound_as_missed(tiny_result):
    result = {**tiny_result, "targets": {**tiny_result["targets"], "auto_over_gram_bound": 2.23, "auto_over_naive": 50.0}}
    result["targets"]["memory_growth"] = 0.0
    assert missed_targets(result) == ["partial_fit (auto) / Gram bound = 2.23"]
    assert "measurement error" in render(result)
    result["targets"]["auto_over_gram_bound"] = 1.3
    assert missed_targets(result) == ["partial_fit (auto) / Gram bound = 1.30"]
    assert "not counted: the symmetric update does half its flops" in render(result)
    row = {"d": 384, "batch": 2048, "threads": 1, "auto / gram bound": 0.9}
    row.update({f"predict-ready / {PUBLIC_F64}": 2.5, f"predict-ready / {PUBLIC_F32}": 0.9})
    result["targets"]["auto_over_gram_bound"] = 0.9
    result["side_by_side"] = {"rows": [row], "memory": [{"contestant": OURS_READY, "peak_mb": 5.0}, {"contestant": PUBLIC_F32, "peak_mb": 4.0}]}
    missed = missed_targets(result)
    assert len(missed) == 2
    assert "public form float32 = 0.90 < 1" in missed[0] and "peak memory" in missed[1]


def test_thread_sweep_times_each_operation_on_both_counts():
    rows = thread_sweep(sizes=(8,), rounds=1, n_classes=3, progress=False)
    assert [r["operation"] for r in rows] == ["Cholesky solve of W", "K X^T (B=256)", "Gram X^T X (B=2048)"]
    assert all(r["ms 1 thread"] > 0 and r["ms 2 threads"] > 0 for r in rows)
    assert "2 threads / 1 thread" in render_thread_sweep(rows)


def test_docstring_examples_run():
    import doctest
    import importlib
    import pkgutil

    import benchmarks.speed

    if not _has_torch():
        pytest.skip("the public form's example needs torch")
    assert doctest.testmod(benchmarks.speed, optionflags=doctest.NORMALIZE_WHITESPACE).failed == 0
    for info in pkgutil.iter_modules(benchmarks.speed.__path__, prefix="benchmarks.speed."):
        if info.name != "benchmarks.speed.__main__":  # running it would run the command
            module = importlib.import_module(info.name)
            assert doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE).failed == 0, info.name


def test_device_stream_and_public_form_stay_on_the_device():
    torch = pytest.importorskip("torch")
    stream = _Stream(8, 4, 3, device="cpu")
    for dtype in (torch.float64, torch.float32):
        for X, Y in stream.tensors(dtype):
            assert X.device == Y.device == torch.device("cpu") and X.dtype == Y.dtype == dtype
        for X, y in stream.raw_tensors(dtype):
            assert X.dtype == dtype and y.dtype == torch.int64 and X.device == y.device == torch.device("cpu")
    step = DEVICE_CONTESTANTS[PUBLIC_F32][0](stream, 3)
    for i in range(3):
        step(i)
    assert _square_gemm(16, np.random.default_rng(0), device="cpu")() > 0


def _core_takes_tensors():
    from sklearn.utils import get_tags

    from sklearn_acil import AnalyticClassifier

    return get_tags(AnalyticClassifier()).array_api_support


def test_device_run_on_torch_cpu_reports_every_contestant(tmp_path):
    """The ``--device cuda`` code path, on torch CPU tensors (no GPU here)."""
    pytest.importorskip("torch")
    if not _core_takes_tensors():
        pytest.skip("AnalyticClassifier does not take array-API inputs yet")
    argv = ["--classes", "3", "--configs", "8x4,6x16", "--thread-counts", "1", "--rounds", "2", "--turn-rows", "8", "--settle", "0"]
    args = build_parser().parse_args(argv + ["--gemm-size", "16", "--no-progress"])
    assert _device_run(args, tmp_path, "cpu") == 0
    payload = json.loads((tmp_path / "speed-cpu.json").read_text())
    assert payload["config"]["device"] == "cpu" and payload["memory"] is None
    assert payload["contestants"] == list(DEVICE_CONTESTANTS)
    for row in payload["rows"]:
        assert all(row[f"{name} rows/s"] > 0 for name in DEVICE_CONTESTANTS)
        assert row[f"predict-ready float32 input / {PUBLIC_F32}"] == pytest.approx(
            row[f"{OURS_READY_F32} rows/s"] / row[f"{PUBLIC_F32} rows/s"]
        )
    assert "on cpu: every input a torch tensor there" in (tmp_path / "speed-cpu.md").read_text()


def test_float32_compute_contestant_is_reported_against_the_public_float32_form(tiny_side_by_side):
    assert OURS_READY_F32_COMPUTE in tiny_side_by_side["contestants"]
    for row in tiny_side_by_side["rows"]:
        assert row[f"{OURS_READY_F32_COMPUTE} rows/s"] > 0
        assert row[f"float32 compute / {OURS_READY}"] == pytest.approx(
            row[f"{OURS_READY_F32_COMPUTE} rows/s"] / row[f"{OURS_READY} rows/s"]
        )
        if PUBLIC_F32 in tiny_side_by_side["contestants"]:
            assert row[f"predict-ready float32 compute / {PUBLIC_F32}"] == pytest.approx(
                row[f"{OURS_READY_F32_COMPUTE} rows/s"] / row[f"{PUBLIC_F32} rows/s"]
            )
    text = render_side_by_side(tiny_side_by_side)
    assert OURS_READY_F32_COMPUTE in text and "f32 compute / f64, predict-ready" in text


def test_float32_compute_contestant_learns_in_float32_products():
    stream = _Stream(8, 4, 3)
    step = CONTESTANTS[OURS_READY_F32_COMPUTE][0](stream, 3)
    estimator = step.estimator
    assert estimator.compute_dtype == "float32" and estimator.solver == "auto"
    for i in range(3):
        step(i)
    assert estimator.n_calls_ == 3


def test_missed_targets_checks_the_float32_compute_goal():
    row = {"d": 384, "batch": 32, "threads": 1, "auto / gram bound": 0.5}
    row[f"predict-ready float32 compute / {PUBLIC_F32}"] = 1.5
    assert missed_targets({"targets": {"auto_over_gram_bound": 0.9, "auto_over_naive": 50.0, "memory_growth": 0.0},
                           "side_by_side": {"rows": [row]}}) == [
        f"d=384 B=32 threads=1: predict-ready float32 compute / {PUBLIC_F32} = 1.50 < 2"
    ]
    row[f"predict-ready float32 compute / {PUBLIC_F32}"] = 2.5
    text = render_side_by_side({"contestants": [], "rows": [{**row, "gram_bound_rows_per_s": 1.0}],
                                "config": {"n_classes": 3, "rounds": 1, "turn_rows": 4}})
    assert "2.50 (met)" in text
