"""Tests of the feature-extraction command with tiny local torch models on generated images."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

torch = pytest.importorskip("torch")
Image = pytest.importorskip("PIL.Image")

from benchmarks import extract as extract_cli  # noqa: E402
from benchmarks.backbones import IMAGENET_MEAN, IMAGENET_STD, load_backbone, preprocess, read_image  # noqa: E402
from sklearn_acil.datasets import load_feature_table  # noqa: E402

BACKBONES = textwrap.dedent(
    """
    import torch


    class MeanColour(torch.nn.Module):
        def forward(self, x):
            return x.mean(dim=(2, 3))


    class InputShape(torch.nn.Module):
        def forward(self, x):
            return torch.tensor([x.shape[2], x.shape[3]], dtype=torch.float32).repeat(x.shape[0], 1)


    class TinyConv(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = torch.nn.Conv2d(3, 4, kernel_size=5, stride=4)
            self.head = torch.nn.Linear(4 * 4 * 4, 6)

        def forward(self, x):
            x = torch.nn.functional.adaptive_avg_pool2d(torch.relu(self.conv(x)), 4)
            return self.head(x.flatten(1))


    def tiny_conv():
        torch.manual_seed(0)
        return TinyConv()
    """
)

COLOURS = [(255, 0, 0), (0, 128, 255), (30, 200, 90), (250, 250, 250), (5, 10, 15)]
SIZES = [(300, 200), (64, 80), (224, 224), (500, 120), (257, 256)]


@pytest.fixture
def backbones(tmp_path, monkeypatch):
    package = tmp_path / "modules"
    package.mkdir()
    (package / "tiny_backbones.py").write_text(BACKBONES)
    monkeypatch.syspath_prepend(str(package))
    yield package
    sys.modules.pop("tiny_backbones", None)


def _images(folder, *, manifest=True, split=True, place=True):
    """Solid-colour images of assorted sizes in two sessions, with their manifest."""
    folder.mkdir(exist_ok=True)
    rows = []
    for i, (colour, size) in enumerate(zip(COLOURS * 2, SIZES * 2)):
        name = f"{'a' if i < 5 else 'b'}/frame_{i:03d}.{'png' if i % 2 else 'jpg'}"
        (folder / name).parent.mkdir(exist_ok=True)
        pixels = np.zeros((size[1], size[0], 3), dtype=np.uint8) + np.array(colour, dtype=np.uint8)
        Image.fromarray(pixels).save(folder / name, quality=100)
        rows.append(
            {
                "file": name,
                "session": "20120331" if i < 5 else "20120115",
                "timestamp": 1_000_000 * i,
                "x": float(i),
                "y": 2.0 * i,
                "heading": 0.1 * i,
                "place": i % 5,
                "split": "train" if i < 5 else "test",
            }
        )
    frame = pd.DataFrame(rows)
    if not split:
        frame = frame.drop(columns="split")
    if not place:
        frame = frame.drop(columns="place")
    if manifest:
        frame.to_csv(folder / "manifest.csv", index=False)
    return frame


def test_preprocessing_is_dinov2_eval_transform_for_solid_colours():
    for colour, (width, height) in zip(COLOURS, SIZES):
        image = torch.tensor(colour, dtype=torch.uint8).view(3, 1, 1).expand(3, height, width).contiguous()
        x = preprocess(image)
        assert x.shape == (3, 224, 224) and x.dtype == torch.float32
        expected = (np.array(colour) / 255.0 - np.array(IMAGENET_MEAN)) / np.array(IMAGENET_STD)
        np.testing.assert_allclose(x.mean(dim=(1, 2)).numpy(), expected, atol=1e-5)
        np.testing.assert_allclose(x.std(dim=(1, 2)).numpy(), 0.0, atol=1e-5)


def test_preprocessing_resizes_the_shorter_side_and_crops_the_centre():
    # A left-to-right ramp: after resizing 400x100 to 1024x256 and cropping the
    # centre 224, the crop's columns span the middle of the ramp.
    ramp = torch.linspace(0, 255, 400).round().to(torch.uint8).view(1, 1, 400).expand(3, 100, 400).contiguous()
    x = preprocess(ramp, resize=256, crop=224)
    grey = x[0] * IMAGENET_STD[0] + IMAGENET_MEAN[0]
    left, right = grey[:, 0].mean().item(), grey[:, -1].mean().item()
    assert 0.5 - 0.15 < left < 0.5 and 0.5 < right < 0.5 + 0.15
    np.testing.assert_allclose(left + right, 1.0, atol=0.01)
    # Portrait images crop the vertical centre the same way.
    assert preprocess(ramp.transpose(1, 2).contiguous(), resize=128, crop=112).shape == (3, 112, 112)


def test_read_image_gives_rgb_uint8(tmp_path):
    Image.fromarray(np.full((7, 9), 100, dtype=np.uint8), mode="L").save(tmp_path / "grey.png")
    image = read_image(tmp_path / "grey.png")
    assert image.shape == (3, 7, 9) and image.dtype == torch.uint8 and int(image[1, 3, 4]) == 100


def test_extract_writes_a_feature_table_that_loads(tmp_path, backbones):
    manifest = _images(tmp_path / "images")
    out = tmp_path / "features.parquet"
    model = ["--model", "tiny_backbones:MeanColour"]
    status = extract_cli.main([str(tmp_path / "images"), str(out), *model, "--batch-size", "3", "--no-progress"])
    assert status == 0
    table = pd.read_parquet(out)
    meta = ["session", "split", "timestamp", "x", "y", "heading", "place"]
    assert list(table.columns) == meta + ["f0000", "f0001", "f0002"]
    pd.testing.assert_series_equal(table["session"], manifest["session"], check_dtype=False)
    # JPEG may move a colour by a grey level: compare with the decoded pixels.
    decoded = np.array(
        [np.array(Image.open(tmp_path / "images" / f).convert("RGB")).mean(axis=(0, 1)) for f in manifest["file"]]
    )
    expected = (decoded / 255.0 - np.array(IMAGENET_MEAN)) / np.array(IMAGENET_STD)
    np.testing.assert_allclose(table[["f0000", "f0001", "f0002"]].to_numpy(), expected, atol=1e-4)
    loaded = load_feature_table(out, n_tasks=5)
    assert loaded.train_session == "20120331" and loaded.test_sessions == ["20120115"]
    assert loaded.data.shape == (10, 3)


def test_batching_does_not_change_the_features(tmp_path, backbones):
    _images(tmp_path / "images")
    tables = []
    for batch_size in ("1", "4", "32"):
        out = tmp_path / f"features_{batch_size}.npz"
        args = [str(tmp_path / "images"), str(out), "--model", "tiny_backbones:tiny_conv", "--batch-size", batch_size]
        assert extract_cli.main(args + ["--no-progress"]) == 0
        tables.append(load_feature_table(out, n_tasks=1).data)
    assert tables[0].shape == (10, 6)
    np.testing.assert_allclose(tables[0], tables[1], atol=1e-6)
    np.testing.assert_allclose(tables[0], tables[2], atol=1e-6)


def test_torchscript_and_state_dict_models(tmp_path, backbones):
    import tiny_backbones

    _images(tmp_path / "images")
    net = tiny_backbones.tiny_conv()
    torch.jit.save(torch.jit.script(net), tmp_path / "tiny.pt")
    trained = tiny_backbones.tiny_conv()
    with torch.no_grad():
        for p in trained.parameters():
            p.mul_(-2.0)
    torch.save(trained.state_dict(), tmp_path / "weights.pt")
    images, factory = str(tmp_path / "images"), "tiny_backbones:tiny_conv"
    for name, model in [("a", ["--model", str(tmp_path / "tiny.pt")]), ("b", ["--model", factory])]:
        assert extract_cli.main([images, str(tmp_path / f"{name}.csv"), *model, "--no-progress"]) == 0
    weights = ["--weights", str(tmp_path / "weights.pt")]
    assert extract_cli.main([images, str(tmp_path / "c.csv"), "--model", factory, *weights, "--no-progress"]) == 0
    # The tables keep the manifest's row order.
    a, b, c = (pd.read_csv(tmp_path / f"{n}.csv").filter(regex=r"^f\d+$").to_numpy() for n in "abc")
    np.testing.assert_allclose(a, b, atol=1e-5)
    images = sorted((tmp_path / "images").rglob("frame_*"), key=lambda p: int(p.stem[-3:]))
    with torch.no_grad():
        direct = trained(torch.stack([preprocess(read_image(p)) for p in images])).numpy()
    np.testing.assert_allclose(c, direct, atol=1e-5)
    assert not np.allclose(b, c)


def test_crop_and_resize_options_reach_the_model(tmp_path, backbones):
    _images(tmp_path / "images")
    out = tmp_path / "shape.parquet"
    args = [str(tmp_path / "images"), str(out), "--model", "tiny_backbones:InputShape", "--resize", "128"]
    assert extract_cli.main(args + ["--crop", "112", "--no-progress"]) == 0
    np.testing.assert_array_equal(pd.read_parquet(out)[["f0000", "f0001"]].to_numpy(), 112)


def test_hub_models_load_through_torch_hub(monkeypatch):
    calls = []

    def fake_hub_load(repo, name, **kwargs):
        calls.append((repo, name, kwargs.get("source")))
        return torch.nn.Identity()

    monkeypatch.setattr(torch.hub, "load", fake_hub_load)
    model = load_backbone("dinov2_vitl14")
    assert calls == [("facebookresearch/dinov2", "dinov2_vitl14", "github")]
    assert not model.training


def test_unreachable_hub_gives_a_clear_error(monkeypatch):
    def offline(*args, **kwargs):
        raise OSError("Temporary failure in name resolution")

    monkeypatch.setattr(torch.hub, "load", offline)
    with pytest.raises(RuntimeError, match="could not load it from torch hub.*module:callable"):
        load_backbone("dinov2_vitl14")


@pytest.mark.parametrize(
    "spec, message",
    [
        ("no_such_module_xyz:build", "cannot import module"),
        ("tiny_backbones:missing", "has no attribute 'missing'"),
    ],
)
def test_bad_model_specs(backbones, spec, message):
    with pytest.raises(ValueError, match=message):
        load_backbone(spec)


def test_a_file_that_is_not_torchscript(tmp_path):
    (tmp_path / "model.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a TorchScript file"):
        load_backbone(str(tmp_path / "model.pt"))
    with pytest.raises(ValueError, match="no such file"):
        load_backbone(str(tmp_path / "missing.pt"))


def test_manifest_without_split_uses_the_train_session(tmp_path, backbones, caplog):
    _images(tmp_path / "images", split=False, place=False)
    Image.fromarray(np.zeros((8, 8, 3), dtype=np.uint8)).save(tmp_path / "images" / "stray.png")
    out = tmp_path / "features.csv"
    args = [str(tmp_path / "images"), str(out), "--model", "tiny_backbones:MeanColour", "--no-progress"]
    assert extract_cli.main(args) == 2  # bad input, like a bad flag
    assert "no split column; pass --train-session" in caplog.text
    assert extract_cli.main(args + ["--train-session", "20120331"]) == 0
    assert "1 images under" in caplog.text
    table = pd.read_csv(out, dtype={"session": str})
    assert "place" not in table.columns
    assert (table["split"] == np.where(table["session"] == "20120331", "train", "test")).all()


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda m, d: m.drop(columns="timestamp").to_csv(d / "manifest.csv", index=False), "missing required columns"),
        (lambda m, d: m.drop(columns=["place", "heading"]).to_csv(d / "manifest.csv", index=False),
         r"missing required columns \['heading'\].*either place or the positions"),
        (lambda m, d: (d / m["file"][2]).unlink(), "images not found under"),
        (lambda m, d: (d / "manifest.csv").unlink(), "No manifest"),
        (lambda m, d: m.assign(split="val").to_csv(d / "manifest.csv", index=False), "unknown split values"),
    ],
    ids=["missing-column", "no-place-no-heading", "missing-image", "no-manifest", "bad-split"],
)
def test_bad_manifests(tmp_path, backbones, damage, message):
    folder = tmp_path / "images"
    damage(_images(folder), folder)
    with pytest.raises(ValueError, match=message):
        extract_cli.extract(folder, tmp_path / "out.parquet", model="tiny_backbones:MeanColour", progress=False)


def test_bad_manifest_exits_2_naming_the_file(tmp_path, backbones, caplog):
    folder = tmp_path / "images"
    _images(folder).drop(columns="session").to_csv(folder / "manifest.csv", index=False)
    args = [str(folder), str(tmp_path / "out.parquet"), "--model", "tiny_backbones:MeanColour", "--no-progress"]
    assert extract_cli.main(args) == 2
    assert f"{folder / 'manifest.csv'}: missing required columns ['session']" in caplog.text
    assert extract_cli.main([str(tmp_path / "nowhere"), *args[1:]]) == 2
    assert "not a folder of images" in caplog.text


def test_place_labels_make_positions_optional(tmp_path, backbones):
    folder = tmp_path / "images"
    manifest = _images(folder).drop(columns=["x", "y", "heading"])
    manifest["place"] = "corner-" + manifest["place"].astype(str)
    manifest.to_csv(folder / "manifest.csv", index=False)
    out = tmp_path / "features.csv"
    assert extract_cli.main([str(folder), str(out), "--model", "tiny_backbones:MeanColour", "--no-progress"]) == 0
    loaded = load_feature_table(out, n_tasks=2)
    assert not loaded.has_positions and sorted(set(loaded.target)) == [f"corner-{i}" for i in range(5)]


def test_help_lists_the_manifest_columns(capsys):
    with pytest.raises(SystemExit):
        extract_cli.main(["--help"])
    text = capsys.readouterr().out
    for column in ("file", "session", "timestamp", "place", "x, y", "heading", "split"):
        assert f"\n  {column} " in text


def test_command_line_logs_progress_without_a_terminal(tmp_path, backbones):
    _images(tmp_path / "images")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(backbones), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "features.parquet"
    cmd = [sys.executable, "-m", "benchmarks.extract", str(tmp_path / "images"), str(out)]  # the old entry point
    done = subprocess.run(
        cmd + ["--model", "tiny_backbones:MeanColour", "--batch-size", "4"],
        capture_output=True,
        text=True,
        env=env,
        cwd=Path(__file__).parent.parent,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    # stderr is a pipe here: plain log lines, no bar and no terminal control characters
    assert "batches 3/3 (10 images)" in done.stderr
    assert "\r" not in done.stderr and "\x1b" not in done.stderr
    assert pd.read_parquet(out).shape == (10, 10)


def test_command_line_errors_exit_non_zero(tmp_path, backbones, caplog):
    _images(tmp_path / "images")
    args = [str(tmp_path / "images"), str(tmp_path / "out.parquet")]
    assert extract_cli.main(args + ["--model", "no_such_module_xyz:build"]) == 1
    assert "cannot import module" in caplog.text
    with pytest.raises(SystemExit) as usage:
        extract_cli.main(args + ["--crop", "300"])
    assert usage.value.code == 2
