"""The maintainer tools start as modules of the repository's ``tools`` package (``--help`` only, no timing)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# script -> the optional package it imports at start-up (skipped without it)
TOOLS = {
    "ab_speed": None,
    "blas_threads_speed": None,
    "float32_error": None,
    "array_api_speed": "torch",
    "aligners_array_api_speed": "torch",
    "streaming_baselines_speed": None,
    "recognizer_capacity": None,
    "recognizer_streams": None,
}


def test_every_tool_is_listed():
    scripts = {path.stem for path in (ROOT / "tools").glob("*.py")} - {"__init__", "_stream", "mutation_run", "mutation_score"}
    assert scripts == set(TOOLS)
    readme = (ROOT / "tools" / "README.md").read_text(encoding="utf-8")
    assert all(f"`{name}.py`" in readme and f"python -m tools.{name}" in readme for name in TOOLS)


@pytest.mark.parametrize("name", sorted(TOOLS))
def test_tool_starts_as_a_module(name):
    needs = TOOLS[name]
    if needs is not None and importlib.util.find_spec(needs) is None:
        pytest.skip(f"{name} needs {needs}")
    # cwd is the root, so -m imports this tree's packages with no path set by hand
    done = subprocess.run(
        [sys.executable, "-m", f"tools.{name}", "--help"], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: ")
