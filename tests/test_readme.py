"""The README and the documentation keep their promises: every Python block runs when pasted alone.

Every fenced ```python block of README.md and of the Markdown pages under docs/, and
every ``.. code-block:: python`` of its reStructuredText pages, runs in a fresh
interpreter from an empty directory, as a user pasting it would run it. Blocks in
another language (``bash``, ``text``, ``console``) are not run; that is how a page
marks a block that must not run.
"""

import importlib.util
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md")), *sorted((ROOT / "docs").rglob("*.rst"))]
PAGES = [page for page in PAGES if "_build" not in page.parts and "auto_examples" not in page.parts]
# Optional extras: a block that imports one is skipped when it is not installed.
OPTIONAL = ("torch", "skorch", "dask", "distributed", "skops", "matplotlib")

_FENCE = re.compile(r"^```(?:\{code-block\}\s*)?(\w+)[^\n]*\n(.*?)^```", re.S | re.M)
_RST = re.compile(r"^\.\. code-block:: (\w+)\n((?:\n|[ ]{3,}.*\n)+)", re.M)


def code_blocks(path):
    """``(language, code, line)`` of every code block of a Markdown or reStructuredText page."""
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".md":
        found = [(m.group(1), m.group(2), m.start()) for m in _FENCE.finditer(text)]
    else:
        found = [(m.group(1), _dedent(m.group(2)), m.start()) for m in _RST.finditer(text)]
    return [(language, code, text.count("\n", 0, start) + 1) for language, code, start in found]


def _dedent(block):
    lines = block.splitlines()
    indents = [len(line) - len(line.lstrip()) for line in lines if line.strip()]
    return "\n".join(line[min(indents):] for line in lines) + "\n"


PYTHON_BLOCKS = [
    pytest.param(path, code, id=f"{path.relative_to(ROOT)}:{line}")
    for path in PAGES
    for language, code, line in code_blocks(path)
    if language == "python"
]


_OUTPUTS = {}


def run_alone(code):
    """Run ``code`` as a script in a fresh interpreter from an empty directory; its standard output.

    Each block runs once per test process: the tests of what a block prints reuse the
    run of ``test_code_block_runs_alone``.
    """
    if code not in _OUTPUTS:
        _OUTPUTS[code] = _run(code, Path(tempfile.mkdtemp(prefix="pasted-")))
    return _OUTPUTS[code]


def _run(code, tmp_path):
    script = tmp_path / "pasted.py"
    script.write_text(code, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "SCIPY_ARRAY_API"}  # as a fresh shell has it
    env.update(PYTHONPATH=str(ROOT), MPLBACKEND="agg", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_every_page_is_found():
    names = {str(page.relative_to(ROOT)) for page in PAGES}
    assert {"README.md", "docs/user_guide/method.md", "docs/index.rst"} <= names
    assert len(PYTHON_BLOCKS) >= 10


@pytest.mark.parametrize("path, code", PYTHON_BLOCKS)
def test_code_block_runs_alone(path, code):
    for module in OPTIONAL:
        if re.search(rf"^\s*(import|from) {module}\b", code, re.M) and importlib.util.find_spec(module) is None:
            pytest.skip(f"needs {module}")
    run_alone(code)


def test_readme_opens_with_the_two_commands():
    blocks = [code for language, code, _ in code_blocks(README) if language == "bash"]
    assert "python -m benchmarks" in blocks[0]
    assert "python -m pytest" in blocks[1]
    assert all("torch==2.13.0" in block for block in blocks[:2])
    assert README.read_text().startswith("# sklearn-acil\n\n```bash\n")


def test_readme_is_a_landing_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    assert "Tsukahara" in text and "SLAM: Structured and Localized Analytic Manifold Adaptation" in text


def _block(path, needle):
    (code,) = [code for language, code, _ in code_blocks(path) if language == "python" and needle in code]
    return code


def test_quickstart_prints_the_accuracy_after_each_task():
    lines = run_alone(_block(README, "SLAMClassifier(random_state=0)")).strip().splitlines()
    assert [line.split()[0] for line in lines] == ["1", "2", "3", "4"]
    assert all(0.5 < float(line.split()[1]) <= 1.0 for line in lines)


def test_unlearning_example_agrees_with_the_retrained_model():
    out = run_alone(_block(ROOT / "docs/user_guide/posterior.md", "clf.unlearn("))
    agreement, chosen = out.strip().splitlines()
    assert float(agreement) == 1.0 and len(chosen.split()) == 2


def test_online_alignment_example_wins_the_accuracy_back():
    out = run_alone(_block(ROOT / "docs/user_guide/alignment.md", "new_session()"))
    printed = dict(line.rsplit(" ", 1) for line in out.strip().splitlines())
    assert set(printed) == {"no alignment", "online"}
    assert float(printed["no alignment"]) < 0.95 and float(printed["online"]) >= 0.98


def test_calibration_recipe_lowers_the_log_loss_as_the_page_says():
    page = ROOT / "docs/user_guide/probabilities.md"
    before, after = map(float, run_alone(_block(page, 'method="temperature"')).split())
    assert after < before
    assert f"log-loss {before:.3f} -> {after:.3f} on this example" in page.read_text()


def test_array_api_example_keeps_tensors_on_their_device():
    pytest.importorskip("torch")
    out = run_alone(_block(ROOT / "docs/user_guide/array_api.md", "array_api_dispatch=True"))
    kind, accuracy = out.strip().splitlines()
    assert kind == "Tensor torch.float64 True"
    assert float(accuracy) > 0.9


def test_own_features_example_learns_string_places():
    out = run_alone(_block(ROOT / "docs/user_guide/own_data.md", "load_feature_table(path"))
    sessions, accuracy = out.strip().splitlines()
    assert sessions == "summer ['winter'] [['dock', 'gate'], ['lab', 'yard']]"
    assert float(accuracy) > 0.9
