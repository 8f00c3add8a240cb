"""Backbone loading, image preprocessing and batched feature extraction (torch, no torchvision).

Used by :mod:`benchmarks.extract`. Preprocessing is DINOv2's evaluation transform
written with plain torch ops: resize the shorter side to ``resize`` pixels (bicubic,
antialiased), centre-crop ``crop`` x ``crop``, scale to [0, 1] and normalize with the
ImageNet mean and standard deviation.
"""

import importlib
import logging
import sys
from pathlib import Path

import numpy as np

logger = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DINOV2_HUB = "facebookresearch/dinov2"
_MODEL_SUFFIXES = {".pt", ".pth", ".ts", ".jit"}  # a --model with one of these names a file


def load_backbone(spec, *, hub_repo=DINOV2_HUB, weights=None, device="cpu"):
    """A torch module in eval mode from a model spec.

    ``spec`` is, in the order tried: the path of a TorchScript file
    (``torch.jit.save``); ``"module:callable"``, an importable factory (or module
    instance) such as ``"mypackage.nets:build"``; otherwise a model name of the torch
    hub repository ``hub_repo`` (``torch.hub.load(hub_repo, spec)``; a local
    directory is loaded with ``source="local"``). ``weights`` is a state-dict file
    (``torch.save(model.state_dict())``) loaded into the model afterwards.
    """
    import torch

    path = Path(spec)
    if path.suffix in _MODEL_SUFFIXES and not path.is_file():
        raise ValueError(f"--model {spec}: no such file.")
    if path.is_file():
        try:
            model = torch.jit.load(str(path), map_location=device)
        except RuntimeError as exc:
            raise ValueError(
                f"--model {spec}: not a TorchScript file ({exc}). Save one with "
                "torch.jit.save(torch.jit.script(model), path), or name a factory as module:callable "
                "and give its weights with --weights."
            ) from exc
    elif ":" in spec:
        module_name, _, attribute = spec.partition(":")
        try:
            target = importlib.import_module(module_name)
        except ImportError as exc:
            raise ValueError(f"--model {spec}: cannot import module {module_name!r} ({exc}).") from exc
        for part in attribute.split("."):
            if not hasattr(target, part):
                raise ValueError(f"--model {spec}: module {module_name!r} has no attribute {attribute!r}.")
            target = getattr(target, part)
        model = target if isinstance(target, torch.nn.Module) else target()
    else:
        source = "local" if Path(hub_repo).is_dir() else "github"
        try:
            model = torch.hub.load(hub_repo, spec, source=source)
        except Exception as exc:
            raise RuntimeError(
                f"--model {spec}: could not load it from torch hub {hub_repo!r} ({type(exc).__name__}: {exc}). "
                "Without internet access, pass --hub-repo DIR (a local clone of facebookresearch/dinov2, with "
                "the weights in the torch hub cache), a TorchScript file, or module:callable with --weights."
            ) from exc
    if not isinstance(model, torch.nn.Module):
        raise ValueError(f"--model {spec}: gave a {type(model).__name__}, not a torch.nn.Module.")
    if weights is not None:
        state = torch.load(weights, map_location=device, weights_only=True)
        model.load_state_dict(state.get("state_dict", state) if isinstance(state, dict) else state)
    return model.to(device).eval()


def read_image(path):
    """An RGB image as a uint8 tensor of shape (3, H, W), read with PIL."""
    import torch
    from PIL import Image

    with Image.open(path) as image:
        pixels = np.array(image.convert("RGB"))
    return torch.from_numpy(pixels).permute(2, 0, 1)


def preprocess(image, *, resize=256, crop=224):
    """DINOv2's evaluation transform of one uint8 (3, H, W) image, in plain torch.

    Resize so that the shorter side is ``resize`` (the longer side scaled and
    truncated, as torchvision's ``Resize(int)``), bicubic with antialiasing;
    centre-crop ``crop`` x ``crop`` (torchvision's rounding); scale to [0, 1];
    normalize with the ImageNet mean and std. Returns float32 (3, crop, crop).
    """
    import torch
    import torch.nn.functional as F

    x = image.to(torch.float32).div(255.0).unsqueeze(0)
    height, width = x.shape[-2:]
    if height <= width:
        size = (resize, int(resize * width / height))
    else:
        size = (int(resize * height / width), resize)
    x = F.interpolate(x, size=size, mode="bicubic", align_corners=False, antialias=True).clamp_(0.0, 1.0)
    top = int(round((size[0] - crop) / 2.0))
    left = int(round((size[1] - crop) / 2.0))
    x = x[..., top : top + crop, left : left + crop]
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return ((x - mean) / std)[0]


def extract_features(paths, model, *, batch_size=32, resize=256, crop=224, device="cpu", progress=True):
    """Descriptors of the images at ``paths`` (float32, one row per image), in batches.

    The model gets batches of preprocessed images and returns one vector per image
    (a tensor of shape (B, D); a tuple's first element; larger outputs are flattened
    per image). ``progress`` shows a bar when stderr is a terminal and logs a line
    every tenth of the batches otherwise (no escape codes in a redirected log).
    """
    import torch
    from tqdm.auto import tqdm

    rows = []
    starts = range(0, len(paths), batch_size)
    on_terminal = progress and sys.stderr.isatty()
    log_every = max(1, len(starts) // 10)
    with torch.inference_mode():
        for done, start in enumerate(tqdm(starts, desc="batches", unit="batch", disable=not on_terminal), 1):
            batch = torch.stack(
                [preprocess(read_image(p), resize=resize, crop=crop) for p in paths[start : start + batch_size]]
            )
            out = model(batch.to(device))
            if isinstance(out, (tuple, list)):
                out = out[0]
            rows.append(out.reshape(out.shape[0], -1).to("cpu", torch.float32).numpy())
            if progress and not on_terminal and (done % log_every == 0 or done == len(starts)):
                logger.info("batches %d/%d (%d images)", done, len(starts), min(start + batch_size, len(paths)))
    if not rows:
        raise ValueError("No images to extract.")
    widths = {r.shape[1] for r in rows}
    if len(widths) > 1:
        raise ValueError(f"The model gave descriptors of different sizes {sorted(widths)} across batches.")
    return np.concatenate(rows)
