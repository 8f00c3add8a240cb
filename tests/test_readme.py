"""The README keeps its promises: two commands first, and its first example runs."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_opens_with_the_two_commands():
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    assert "python -m benchmarks" in blocks[0]
    assert "python -m pytest" in blocks[1]
    assert all("torch==2.13.0" in block for block in blocks[:2])


def test_readme_streaming_example_runs(capsys):
    example = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)[0]
    exec(compile(example, str(README), "exec"), {})
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == ["1", "2", "3", "4"]
    assert all(0.5 < float(line.split()[1]) <= 1.0 for line in lines)


def test_readme_unlearning_example_runs(capsys):
    examples = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (example,) = [block for block in examples if "clf.unlearn(" in block]
    exec(compile(example, str(README), "exec"), {})
    agreement, chosen = capsys.readouterr().out.strip().splitlines()
    assert float(agreement) == 1.0
    assert len(chosen.split()) == 2


def test_readme_online_alignment_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (example,) = [block for block in blocks if "new_session()" in block]
    exec(compile(example, str(README), "exec"), {})
    printed = dict(line.rsplit(" ", 1) for line in capsys.readouterr().out.strip().splitlines())
    assert set(printed) == {"no alignment", "online"}
    # the session's gain and offset cost accuracy; aligning frame by frame wins it back
    assert float(printed["no alignment"]) < 0.95 and float(printed["online"]) >= 0.98


def test_readme_calibration_recipe_lowers_the_log_loss(capsys):
    """The calibration block continues the streaming example and prints log-loss before and after."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    recipe = next(block for block in blocks if 'method="temperature"' in block)
    namespace = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    capsys.readouterr()
    exec(compile(recipe, str(README), "exec"), namespace)
    before, after = map(float, capsys.readouterr().out.split())
    assert after < before
    text = README.read_text()
    assert f"log-loss {before:.3f} -> {after:.3f} on this example" in text


def test_readme_array_api_example_runs(capsys):
    pytest.importorskip("torch")
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (example,) = [block for block in blocks if "array_api_dispatch=True" in block]
    exec(compile(example, str(README), "exec"), {})
    kind, accuracy = capsys.readouterr().out.strip().splitlines()
    assert kind == "Tensor torch.float64 True"
    assert float(accuracy) > 0.9
