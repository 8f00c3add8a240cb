"""``python -m benchmarks`` sub-commands, and every command-line error found before any training."""

import json
import logging
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import experiment, plots, registry
from benchmarks.__main__ import COMMANDS, main

ROOT = Path(__file__).resolve().parent.parent
QUICK = ["--quick", "--no-progress", "--jobs", "1"]


def _python(*args, timeout=300):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout)


@pytest.fixture
def no_training(monkeypatch):
    """Fail the test if a run starts: usage errors must be found before any training."""

    def refuse(*args, **kwargs):
        raise AssertionError("training started")

    monkeypatch.setattr(experiment, "run_methods", refuse)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--methods", "slma"], "--methods: unknown method 'slma'. Did you mean 'slda' or 'slam'"),
        (["--methods", "SLAM (Full Proposed)"], "Did you mean 'SLAM (Full, Proposed)'"),
        (["--methods", "lwf,hacil[vanila-da]"], "unknown method 'hacil[vanila-da]'. Did you mean 'hacil[vanilla-da]'"),
        (["--methods", ""], "--methods names no method"),
        (["--methods", " , "], "--methods names no method"),
        (["--heatmap", "slma"], "--heatmap: unknown method 'slma'. Did you mean 'slda' or 'slam'"),
        (["--heatmap", "clslam"], "--heatmap takes one row; 'clslam' names 2: CL-SLAM (Expert), CL-SLAM (Generalizer)"),
        (["--heatmap", "table2"], "--heatmap takes one row; 'table2' names 24"),
        (["--methods", "acil", "--heatmap", "slam"], "--heatmap 'slam' is 'SLAM (Full, Proposed)', which --methods does not run"),
        (["--seeds", "0"], "--seeds, --tasks and --jobs must be positive"),
        (["--projection-dim", "0"], "--projection-dim must be positive"),
    ],
)
def test_usage_errors_exit_2_before_training(tmp_path, caplog, no_training, args, message):
    with caplog.at_level(logging.ERROR):
        assert main([*QUICK, *args, "--out", str(tmp_path / "out")]) == 2
    assert message in caplog.text
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_missing_features_file_is_not_found(tmp_path, caplog, no_training):
    missing = tmp_path / "nothere.parquet"
    with caplog.at_level(logging.ERROR):
        assert main([*QUICK, "--features", str(missing), "--out", str(tmp_path / "out")]) == 2
    assert f"--features {missing}: file not found." in caplog.text


def test_missing_features_file_answers_without_importing_the_library(tmp_path):
    """The check runs before scikit-learn (seconds to import) is loaded."""
    code = (
        "import sys; from benchmarks.__main__ import main; "
        f"status = main(['--features', {str(tmp_path / 'nothere.csv')!r}, '--out', {str(tmp_path / 'out')!r}]); "
        "assert 'sklearn' not in sys.modules and 'torch' not in sys.modules, sorted(sys.modules); sys.exit(status)"
    )
    done = _python("-c", code)
    assert done.returncode == 2, done.stderr
    assert "file not found" in done.stderr


def test_unwritable_out_is_found_before_training(tmp_path, caplog, no_training):
    (tmp_path / "a-file").write_text("not a directory")
    with caplog.at_level(logging.ERROR):
        assert main([*QUICK, "--methods", "acil", "--out", str(tmp_path / "a-file" / "sub")]) == 2
    assert f"--out {tmp_path / 'a-file' / 'sub'}: cannot write there" in caplog.text


def test_out_is_created_and_left_clean(tmp_path, monkeypatch):
    """--out is made (parents too) and write-tested first; the test file does not stay behind."""
    seen = {}

    class Stop(Exception):
        pass

    def stop(selection, stream, **kwargs):
        seen["listing"] = sorted(p.name for p in out.iterdir())
        raise Stop

    out = tmp_path / "new" / "deeper"
    monkeypatch.setattr(experiment, "run_methods", stop)
    with pytest.raises(Stop):
        main([*QUICK, "--methods", "acil", "--out", str(out)])
    assert seen["listing"] == []


def test_unknown_option_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as usage:
        main(["--bogus"])
    assert usage.value.code == 2
    assert "unrecognized arguments: --bogus" in capsys.readouterr().err


def test_data_and_features_are_exclusive(capsys):
    with pytest.raises(SystemExit) as usage:
        main(["--data", "digits", "--features", "x.csv"])
    assert usage.value.code == 2
    assert "not allowed with argument --data" in capsys.readouterr().err


def test_heatmap_takes_the_aliases_of_methods(tmp_path, monkeypatch):
    plotted = []
    original = plots.plot_accuracy_matrix

    def record(results, row_id, path):
        plotted.append(row_id)
        return original(results, row_id, path)

    monkeypatch.setattr(plots, "plot_accuracy_matrix", record)
    args = [*QUICK, "--data", "digits", "--methods", "slam,acil", "--out", str(tmp_path)]
    assert main([*args, "--heatmap", "acil"]) == 0
    assert main([*args, "--heatmap", "ACIL (original, one-hot)"]) == 0
    assert plotted == ["ACIL (original, one-hot)", "ACIL (original, one-hot)"]


@pytest.mark.parametrize("given, level", [([], logging.INFO), (["--projection-dim", "100"], logging.WARNING)])
def test_a_skipped_projection_is_said(tmp_path, caplog, given, level):
    with caplog.at_level(logging.INFO):
        assert main([*QUICK, "--data", "digits", "--methods", "acil", *given, "--out", str(tmp_path)]) == 0
    [record] = [r for r in caplog.records if "not projected" in r.getMessage()]
    assert record.levelno == level
    assert "64 features, at most --projection-dim" in record.getMessage()


def test_digits_data_runs_the_protocol_without_a_file(tmp_path, caplog):
    with caplog.at_level(logging.INFO):
        assert main(["--no-progress", "--jobs", "1", "--data", "digits", "--methods", "slam", "--out", str(tmp_path)]) == 0
    payload = json.loads((tmp_path / "results.json").read_text())
    assert payload["data"]["n_tasks"] == 5 and payload["data"]["n_features"] == 64
    assert payload["data"]["sessions"] == ["clean", "noisy", "shifted", "gamma"]
    assert "load_digits_stream" in payload["data"]["data"] and payload["config"]["data"] == "digits"
    written = {p.name for p in tmp_path.iterdir()}
    assert {"table1.csv", "table2.csv", "sessions.csv", "summary.csv", "report.md", "results.json"} <= written
    assert "NCLT numbers are not shown" in (tmp_path / "report.md").read_text()
    # stderr is not a terminal under pytest: one log line per finished run, no bar
    assert "run 1/1 done: SLAM (Full, Proposed), seed 0" in caplog.text


def test_list_imports_neither_sklearn_nor_torch():
    code = (
        "import sys; from benchmarks.__main__ import main; status = main(['--list']); "
        "assert 'sklearn' not in sys.modules and 'torch' not in sys.modules, sorted(sys.modules); sys.exit(status)"
    )
    done = _python("-c", code)
    assert done.returncode == 0, done.stderr
    assert "SLAM (Full, Proposed)  [slam]" in done.stdout and "groups: all, analytic" in done.stdout


def test_list_says_which_methods_miss_a_module(capsys, monkeypatch):
    monkeypatch.setattr(registry.importlib.util, "find_spec", lambda name: None if name == "skorch" else object())
    assert main(["--list"]) == 0
    printed = capsys.readouterr().out
    assert "LwF  [lwf, lwfclassifier]  (unavailable: skorch not installed)" in printed
    assert "SLAM (Full, Proposed)  [slam]\n" in printed


def test_an_analytic_run_does_not_import_torch(tmp_path):
    code = (
        "import sys; from benchmarks.__main__ import main; "
        f"status = main(['--no-progress', '--jobs', '1', '--data', 'digits', '--methods', 'acil,slam[a-dda]', '--out', {str(tmp_path)!r}]); "
        "assert 'torch' not in sys.modules; sys.exit(status)"
    )
    done = _python("-c", code)
    assert done.returncode == 0, done.stderr


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    printed = capsys.readouterr().out
    for command in COMMANDS:
        assert command in printed
    assert "Without a command, 'run' is assumed" in printed


@pytest.mark.parametrize("command", list(COMMANDS))
def test_each_command_has_its_own_help(capsys, command):
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    # posterior's own parser keeps its module name as prog
    prog = "python -m benchmarks.posterior" if command == "posterior" else f"python -m benchmarks {command}"
    assert f"usage: {prog}" in capsys.readouterr().out


@pytest.mark.parametrize("module", ["benchmarks.extract", "benchmarks.dask_speed", "benchmarks.conformance"])
def test_old_module_entry_points_still_work(module):
    done = _python("-m", module, "--help")
    assert done.returncode == 0, done.stderr
    assert "usage: python -m benchmarks" in done.stdout


def test_subcommand_arguments_reach_the_module(tmp_path, capsys):
    assert main(["conformance", "--packages", "sklearn_acil", "--estimators", "ACILClassifier", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    # the estimator's line comes as soon as it is checked, before the table
    assert out.index("sklearn_acil.ACILClassifier: ok (") < out.index("check_estimator(..., on_fail=None)")
    assert json.loads((tmp_path / "conformance.json").read_text())["complete"] is True


def test_conformance_unknown_estimator_is_a_usage_error(tmp_path, caplog):
    with caplog.at_level(logging.ERROR):
        assert main(["conformance", "--packages", "sklearn_acil", "--estimators", "ACILClasifier", "--out", str(tmp_path)]) == 2
    assert "No public estimator named ACILClasifier in sklearn_acil. Did you mean ACILClassifier" in caplog.text


def test_dask_speed_rejects_unknown_methods(capsys):
    with pytest.raises(SystemExit) as usage:
        main(["dask-speed", "--methods", "acil,sgd"])
    assert usage.value.code == 2
    assert "choose from acil, slam" in capsys.readouterr().err


def test_speed_on_cuda_without_a_gpu_is_a_usage_error(tmp_path, caplog):
    from benchmarks.speed import cuda_available

    if cuda_available():
        pytest.skip("torch sees a GPU here: --device cuda runs")
    out = tmp_path / "out"
    with caplog.at_level(logging.ERROR):
        assert main(["speed", "--device", "cuda", "--out", str(out)]) == 2
    assert "torch sees no GPU" in caplog.text and "--device cpu" in caplog.text
    # Checked before any work: not even the output directory is made.
    assert not out.exists()
