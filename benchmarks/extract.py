"""``python -m benchmarks extract`` (or ``python -m benchmarks.extract``): a feature table from an image folder and a torch backbone.

Usage::

    python -m benchmarks extract IMAGES_DIR OUT.parquet [--model dinov2_vitl14] [--manifest CSV]
        [--batch-size 32] [--device cpu] [--resize 256] [--crop 224] [--weights STATE]
        [--hub-repo facebookresearch/dinov2] [--train-session S] [--no-progress]

The manifest (default ``IMAGES_DIR/manifest.csv``) has one row per image: ``file``
(path relative to ``IMAGES_DIR``), ``session``, ``timestamp``, and ``place`` (integer
or string labels) or the positions ``x``, ``y``, ``heading`` (with ``place`` they are
optional), and optionally ``split`` ("train"/"test"). Without a ``split`` column,
``--train-session`` names the session whose images are training rows; the others are
test rows. Images in the folder that the manifest does not list are skipped (and
counted in the log).

The output (Parquet, CSV or NPZ, by suffix) has the columns session, split,
timestamp, x, y, heading, [place], f0000 ... and loads with
:func:`sklearn_acil.datasets.load_feature_table`.

``--model`` is a torch hub model name of ``--hub-repo`` (DINOv2 by default:
``dinov2_vits14``, ``dinov2_vitb14``, ``dinov2_vitl14``, ``dinov2_vitg14``; the
paper's 1024-d descriptors are ``dinov2_vitl14``), a TorchScript file, or
``module:callable`` returning a ``torch.nn.Module``; ``--weights`` loads a state
dict into it. The hub needs internet access (or a local clone as ``--hub-repo``).
The exit status is 0 on success, 2 on bad input (a bad flag, or a manifest or image
folder that cannot be used: the message names the file and the problem), 1 on any
other error (the backbone cannot be loaded or run; logged).
"""

import argparse
import logging
import sys
from pathlib import Path

from .backbones import DINOV2_HUB, extract_features, load_backbone

logger = logging.getLogger("benchmarks.extract")

MANIFEST_COLUMNS = ("file", "session", "timestamp", "x", "y", "heading")
#: Columns of every manifest; the positions are optional when ``place`` is given.
REQUIRED_MANIFEST_COLUMNS = ("file", "session", "timestamp")
SPLITS = ("train", "test")  # the split values load_feature_table accepts
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}


class ManifestError(ValueError):
    """A manifest or image folder that cannot be used (bad input: exit status 2)."""


def read_manifest(images_dir, manifest=None, train_session=None):
    """The manifest as a frame with a ``split`` column, after checking it against the folder."""
    import pandas as pd

    images_dir = Path(images_dir)
    manifest = Path(manifest) if manifest is not None else images_dir / "manifest.csv"
    if not images_dir.is_dir():
        raise ManifestError(f"{images_dir}: not a folder of images.")
    if not manifest.is_file():
        raise ManifestError(f"No manifest: {manifest} does not exist; see python -m benchmarks extract --help.")
    try:
        frame = pd.read_csv(manifest, dtype={"file": str, "session": str, "split": str})
    except (UnicodeDecodeError, pd.errors.EmptyDataError, pd.errors.ParserError) as exc:
        raise ManifestError(f"{manifest}: not a readable CSV file ({exc}).") from exc
    required = REQUIRED_MANIFEST_COLUMNS if "place" in frame.columns else MANIFEST_COLUMNS
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise ManifestError(
            f"{manifest}: missing required columns {missing}; a manifest has {', '.join(REQUIRED_MANIFEST_COLUMNS)} "
            "and either place or the positions x, y, heading."
        )
    if frame.empty:
        raise ManifestError(f"{manifest}: the manifest lists no images.")
    absent = [f for f in frame["file"] if not (images_dir / f).is_file()]
    if absent:
        shown = ", ".join(absent[:5]) + (f", ... ({len(absent)} in all)" if len(absent) > 5 else "")
        raise ManifestError(f"{manifest}: images not found under {images_dir}: {shown}.")
    listed = {(images_dir / f).resolve() for f in frame["file"]}
    unlisted = [
        p for p in images_dir.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.resolve() not in listed
    ]
    if unlisted:
        logger.warning("%d images under %s are not in the manifest and are skipped.", len(unlisted), images_dir)
    if "split" in frame.columns:
        frame["split"] = frame["split"].str.strip().str.lower()
        unknown = sorted(set(frame["split"]) - set(SPLITS))
        if unknown:
            raise ManifestError(f"{manifest}: unknown split values {unknown}; split is 'train' or 'test'.")
    elif train_session is None:
        raise ManifestError(f"{manifest}: no split column; pass --train-session to name the training session.")
    else:
        if train_session not in set(frame["session"]):
            raise ManifestError(f"{manifest}: unknown session {train_session!r} for --train-session.")
        frame["split"] = (frame["session"] == train_session).map({True: "train", False: "test"})
    return frame


def extract(
    images_dir,
    out,
    *,
    model="dinov2_vitl14",
    manifest=None,
    batch_size=32,
    device="cpu",
    resize=256,
    crop=224,
    weights=None,
    hub_repo=DINOV2_HUB,
    train_session=None,
    progress=True,
):
    """Extract the descriptors of every image in the manifest and write the feature table.

    Returns the descriptors written to ``out`` (float32, one row per manifest row).
    """
    from sklearn_acil.datasets import save_feature_table

    table = read_manifest(images_dir, manifest, train_session)
    backbone = load_backbone(model, hub_repo=hub_repo, weights=weights, device=device)
    paths = [Path(images_dir) / f for f in table["file"]]
    logger.info("Extracting %d images with %s in batches of %d on %s.", len(paths), model, batch_size, device)
    features = extract_features(
        paths, backbone, batch_size=batch_size, resize=resize, crop=crop, device=device, progress=progress
    )
    meta = [c for c in ("session", "split", "timestamp", "x", "y", "heading", "place") if c in table.columns]
    save_feature_table(table[meta], out, features=features)
    logger.info("Wrote %d rows of %d features to %s.", len(table), features.shape[1], out)
    return features


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks extract",
        description="Turn an image folder with a session/position manifest into a feature table.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "manifest columns (a CSV, one row per image):\n"
            "  file       image path relative to IMAGES_DIR (required)\n"
            "  session    name of the drive the image belongs to (required)\n"
            "  timestamp  time of the frame, numbers or datetimes (required)\n"
            "  place      the frame's place label, integers or strings (optional)\n"
            "  x, y       position (required without place: places are quantized from them)\n"
            "  heading    orientation (required without place)\n"
            "  split      train or test (optional; without it, --train-session names the training session)\n"
            "\n"
            "The output table loads with sklearn_acil.datasets.load_feature_table and runs with\n"
            "python -m benchmarks --features OUT. Exit status: 0 done, 2 bad input, 1 another error."
        ),
    )
    parser.add_argument("images_dir", metavar="IMAGES_DIR", help="folder of images (and, by default, manifest.csv)")
    parser.add_argument("out", metavar="OUT", help="output table: .parquet, .csv or .npz")
    parser.add_argument(
        "--model",
        default="dinov2_vitl14",
        help="torch hub model name of --hub-repo, a TorchScript file, or module:callable (default: dinov2_vitl14)",
    )
    parser.add_argument("--manifest", help="manifest CSV (default: IMAGES_DIR/manifest.csv)")
    parser.add_argument("--batch-size", type=int, default=32, help="images per forward pass (default: 32)")
    parser.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    parser.add_argument("--resize", type=int, default=256, help="shorter side after resizing (default: 256)")
    parser.add_argument(
        "--crop", type=int, default=224, help="centre crop size (default: 224; a multiple of 14 for DINOv2)"
    )
    parser.add_argument("--weights", help="state-dict file loaded into the model")
    parser.add_argument(
        "--hub-repo", default=DINOV2_HUB, help=f"torch hub repository or local clone (default: {DINOV2_HUB})"
    )
    parser.add_argument("--train-session", help="training session when the manifest has no split column")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv=None):
    """Entry point; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.batch_size < 1 or args.crop < 1 or args.resize < args.crop:
        parser.error("--batch-size and --crop must be positive and --resize at least --crop.")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        extract(
            args.images_dir,
            args.out,
            model=args.model,
            manifest=args.manifest,
            batch_size=args.batch_size,
            device=args.device,
            resize=args.resize,
            crop=args.crop,
            weights=args.weights,
            hub_repo=args.hub_repo,
            train_session=args.train_session,
            progress=not args.no_progress,
        )
    except ManifestError as exc:
        logger.error("%s", exc)
        return 2
    except (ValueError, RuntimeError, OSError) as exc:
        logger.error("%s", exc)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
