"""Detector datasets in the YOLO layout, validated, and K-fold splits grouped by scene.

A dataset folder holds ``data.yaml`` (Ultralytics' file: ``names`` as a list or an
``{id: name}`` mapping, and one image folder per split, e.g. ``train: images/train``)
and, beside each ``images/…`` folder, a ``labels/…`` folder with one ``NAME.txt`` per
image: ``class cx cy w h`` per line, the box centre and size as fractions of the image
(an image without a label file, or with an empty one, shows nobody). Split folders are
resolved against the dataset folder and must stay inside it (``data.yaml``'s ``path``,
which the twin writes as an absolute path, is not followed).

A label file with a bad line (not five numbers, a class that is not a whole number or not
in ``names``, a box of no size or outside the image) is listed with its line and reason
and its image skipped; the other images are still read.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from damwatch.atomic import write_json_atomic
from damwatch.dataset import label_path
from damwatch.detect.boxes import xywh2xyxy
from damwatch.detect.letterbox import letterbox
from damwatch.errors import ConfigError, InputFileError
from damwatch.localise.detections import read_yolo_rows
from damwatch.params import read_yaml

__all__ = [
    "IMAGE_SUFFIXES",
    "LabelledImage",
    "YoloSplit",
    "assign_folds",
    "image_files",
    "load_image",
    "load_sample",
    "read_folds",
    "read_labels",
    "read_split",
    "write_folds",
]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
"""Files taken as images."""

MAX_PIXELS = 120_000_000
"""Largest image decoded."""


def image_files(folder: Path) -> list[Path]:
    """The images of ``folder`` (:data:`IMAGE_SUFFIXES`), in name order.

    Raises
    ------
    InputFileError
        ``folder`` is not a folder, or holds no image.
    """
    found = (
        sorted(f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES) if folder.is_dir() else []
    )
    if not found:
        raise InputFileError(folder, "no images to search (JPEG, PNG, TIFF or BMP files)")
    return found


@dataclass(frozen=True)
class LabelledImage:
    """One image and its boxes.

    Attributes
    ----------
    image
        The image file.
    boxes
        ``(n, 5)`` float32: ``class, cx, cy, w, h``, fractions of the image.
    """

    image: Path
    boxes: NDArray[np.float32]


@dataclass(frozen=True)
class YoloSplit:
    """A split's readable images and what was put aside.

    Attributes
    ----------
    names
        Class id → name.
    items
        The images whose labels are valid, sorted by name.
    skipped
        ``(file, reason)`` of every image left out (the reason names the line).
    """

    names: dict[int, str]
    items: list[LabelledImage]
    skipped: list[tuple[Path, str]]


def _names(raw: object, where: Path) -> dict[int, str]:
    if isinstance(raw, list) and all(isinstance(n, str) for n in raw):
        return dict(enumerate(raw))
    if isinstance(raw, dict) and all(isinstance(k, int) and isinstance(v, str) for k, v in raw.items()):
        return dict(raw)
    raise ConfigError(f"{where}: names must be a list of class names or a mapping id → name, not {raw!r}")


def read_labels(path: Path, names: dict[int, str]) -> NDArray[np.float32]:
    """Boxes ``(n, 5)`` ``class cx cy w h`` of one YOLO label file (a missing file: none;
    :func:`damwatch.localise.detections.read_yolo_rows`, without scores, of ``names``' classes).

    Raises
    ------
    InputFileError
        Naming the line of a malformed box.
    """
    if not path.exists():
        return np.zeros((0, 5), np.float32)
    return read_yolo_rows(path, scores=False, classes=names)[:, :5].astype(np.float32)


def read_split(folder: str | Path, split: str) -> YoloSplit:
    """Read split ``split`` of the dataset in ``folder`` (which holds ``data.yaml``).

    Raises
    ------
    ConfigError
        ``data.yaml`` is missing or bad, has no such split, or its split folder lies
        outside the dataset folder or does not exist.
    """
    root = Path(folder).resolve()
    spec_path = root / "data.yaml"
    spec = read_yaml(spec_path)
    names = _names(spec.get("names"), spec_path)
    rel = spec.get(split)
    if not isinstance(rel, str):
        raise ConfigError(
            f"{spec_path}: no split {split!r} (a folder of images, e.g. {split}: images/{split})"
        )
    images_dir = (root / rel).resolve()
    if not images_dir.is_relative_to(root):
        raise ConfigError(f"{spec_path}: split {split!r} ({rel}) lies outside the dataset folder")
    if not images_dir.is_dir():
        raise ConfigError(f"{spec_path}: split {split!r}: no folder {images_dir}")
    parts = images_dir.relative_to(root).parts
    if "images" not in parts:
        raise ConfigError(f"{spec_path}: split {split!r} ({rel}) must be under an 'images' folder")
    i = len(parts) - 1 - parts[::-1].index("images")
    labels_dir = root.joinpath(*parts[:i], "labels", *parts[i + 1 :])
    items, skipped = [], []
    for image in sorted(p for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
        try:
            boxes = read_labels(label_path(labels_dir, image), names)
        except InputFileError as exc:
            skipped.append((image, str(exc)))
            continue
        items.append(LabelledImage(image, boxes))
    return YoloSplit(names, items, skipped)


def load_image(path: Path, *, max_pixels: int = MAX_PIXELS) -> Tensor:
    """An image file as ``(3, H, W)`` float32 RGB in 0–1.

    Raises
    ------
    InputFileError
        It cannot be read or decoded, or is larger than ``max_pixels``.
    """
    try:
        data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    except OSError as exc:
        raise InputFileError(path, f"cannot read the image: {exc.strerror or exc}") from None
    bgr = cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION) if data.size else None
    if bgr is None:
        raise InputFileError(path, "cannot decode the image (not a JPEG/PNG/TIFF, or corrupt)")
    if bgr.shape[0] * bgr.shape[1] > max_pixels:
        raise InputFileError(
            path, f"image of {bgr.shape[1]}×{bgr.shape[0]} pixels exceeds {max_pixels} pixels"
        )
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)


def load_sample(item: LabelledImage, imgsz: int) -> tuple[Tensor, Tensor]:
    """An image letterboxed to ``imgsz`` square and its boxes ``(n, 5)`` ``class, x0, y0,
    x1, y1`` in the letterboxed pixels (a training :data:`~damwatch.detect.train.Sample`)."""
    image = load_image(item.image)
    _, h, w = image.shape
    boxed, lb = letterbox(image, (imgsz, imgsz))
    b = torch.from_numpy(item.boxes.astype(np.float32))
    scale = torch.tensor([w, h, w, h], dtype=torch.float32)
    xyxy = lb.to_input(xywh2xyxy(b[:, 1:5]) * scale) if len(b) else torch.zeros(0, 4)
    return boxed, torch.cat((b[:, :1], xyxy), 1)


def assign_folds(groups: Sequence[str], k: int, seed: int) -> list[int]:
    """A fold ``0 … k−1`` for each image, all images of a group (a source scene) together.

    Groups are dealt largest first (ties in a seeded random order) to the fold with the
    fewest images so far (the lowest index among equals), so folds differ in size by at
    most the largest group.

    Raises
    ------
    ConfigError
        ``k < 2`` or fewer groups than folds.
    """
    distinct = sorted(set(groups))
    if k < 2:
        raise ConfigError(f"K-fold needs k ≥ 2, not {k}")
    if len(distinct) < k:
        raise ConfigError(
            f"K-fold with k = {k} needs at least {k} groups (scenes); the data has {len(distinct)}"
        )
    sizes = Counter(groups)
    rng = np.random.default_rng(seed)
    shuffled = [distinct[i] for i in rng.permutation(len(distinct))]
    ordered = sorted(shuffled, key=lambda g: -sizes[g])  # stable: ties stay shuffled
    load = [0] * k
    fold_of: dict[str, int] = {}
    for g in ordered:
        f = min(range(k), key=lambda i: (load[i], i))
        fold_of[g] = f
        load[f] += sizes[g]
    return [fold_of[g] for g in groups]


def write_folds(
    path: Path, images: Sequence[str], groups: Sequence[str], folds: Sequence[int], k: int, seed: int
) -> None:
    """Save a fold assignment as JSON (``k``, ``seed`` and per image its group and fold)."""
    doc = {
        "k": k,
        "seed": seed,
        "images": [
            {"image": i, "group": g, "fold": f} for i, g, f in zip(images, groups, folds, strict=True)
        ],
    }
    write_json_atomic(doc, path)


def read_folds(path: Path) -> dict[str, int]:
    """Image → fold of a saved assignment.

    Raises
    ------
    InputFileError
        The file is missing or not a fold assignment.
    """
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        return {str(r["image"]): int(r["fold"]) for r in doc["images"]}
    except FileNotFoundError:
        raise InputFileError(path, "no fold assignment; run the kfold stage first") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputFileError(path, f"not a fold assignment: {exc}") from None
