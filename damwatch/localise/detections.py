"""Detections to locate: boxes in YOLO label files, one ``.txt`` per image.

A label file ``labels/DJI_0031_W.txt`` belongs to the image ``DJI_0031_W.*``; each line is
``class cx cy w h [confidence]`` with the box centre and size as fractions of the image's
width and height (Ultralytics' format, what ``yolo predict --save-txt --save-conf`` writes
and what the twin's ``labels/`` hold). A file that cannot be read, or a line that is
malformed, puts that file aside with its reason; the other files are still read.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from damwatch.dataset import label_path
from damwatch.errors import InputFileError

__all__ = ["CLASS_NAMES", "Detection", "read_yolo_folder", "read_yolo_labels", "read_yolo_rows"]

EDGE_TOLERANCE = 1e-4
"""How far a box may reach past the image's edge, as a fraction of its size: the rounding
of coordinates written with 6 decimals (a box touching the edge can come out a few
millionths beyond it)."""

CLASS_NAMES: dict[int, str] = {0: "person"}
"""Class ids of damwatch's detector (the twin's labels and the trained model)."""


@dataclass(frozen=True)
class Detection:
    """One detected object's box in an image.

    Attributes
    ----------
    kind : str
        Its class name (``person``).
    box_px : tuple of float
        ``(x_min, y_min, x_max, y_max)`` pixels, corner convention.
    score : float or None
        The detector's confidence, where the file gives one.
    """

    kind: str
    box_px: tuple[float, float, float, float]
    score: float | None = None

    @property
    def bottom_centre_px(self) -> tuple[float, float]:
        """Where the feet are: the middle of the box's lower edge, pixels."""
        x0, _, x1, y1 = self.box_px
        return (x0 + x1) / 2, y1

    @property
    def centre_px(self) -> tuple[float, float]:
        """The box's centre, pixels (the paper's target point)."""
        x0, y0, x1, y1 = self.box_px
        return (x0 + x1) / 2, (y0 + y1) / 2

    def contains(self, u: float, v: float) -> bool:
        """Whether a pixel lies inside the box."""
        x0, y0, x1, y1 = self.box_px
        return x0 <= u <= x1 and y0 <= v <= y1


def read_yolo_rows(
    path: str | Path, *, scores: bool = True, classes: Collection[int] | None = None
) -> NDArray[np.float64]:
    """The boxes of one YOLO label file: rows ``class, cx, cy, w, h, score``.

    Parameters
    ----------
    path
        The label file: a line ``class cx cy w h`` per box (and ``confidence`` after it
        where ``scores``), centre and size as fractions of the image's width and height.
    scores
        Whether a line may carry a sixth value, the detector's confidence.
    classes
        The class ids allowed; ``None``: any whole number from 0.

    Returns
    -------
    ndarray
        ``(n, 6)`` float64; the score is NaN where a line gives none.

    Raises
    ------
    InputFileError
        The file cannot be read, or a line is malformed (named with its line number):
        the wrong number of values, not finite numbers, a class that is not one of
        ``classes`` (or no class id), no width or height, or a box beyond the image.
    """
    src = Path(path)
    try:
        text = src.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(src, f"cannot read the label file: {exc}") from None
    form = "class cx cy w h [confidence]" if scores else "class cx cy w h"
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) not in ((5, 6) if scores else (5,)):
            raise InputFileError(src, f"expected '{form}', got {len(parts)} fields", line=number)
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputFileError(src, f"not a number in {line.strip()!r}", line=number) from None
        if not all(math.isfinite(v) for v in values):
            raise InputFileError(src, f"not a finite number in {line.strip()!r}", line=number)
        cls, cx, cy, w, h = values[:5]
        if cls != int(cls) or cls < 0:
            raise InputFileError(src, f"class {parts[0]} is not a class id (0, 1, …)", line=number)
        if classes is not None and int(cls) not in classes:
            raise InputFileError(src, f"class {parts[0]} is not one of {sorted(classes)}", line=number)
        if w <= 0 or h <= 0:
            raise InputFileError(src, "a box needs a positive width and height", line=number)
        t = EDGE_TOLERANCE
        if cx - w / 2 < -t or cy - h / 2 < -t or cx + w / 2 > 1 + t or cy + h / 2 > 1 + t:
            raise InputFileError(
                src, "box reaches outside the image (coordinates are fractions 0–1 of its size)", line=number
            )
        rows.append([*values[:5], values[5] if len(values) == 6 else math.nan])
    return np.asarray(rows, np.float64).reshape(-1, 6)


def read_yolo_labels(
    path: str | Path, width: int, height: int, *, class_names: Mapping[int, str] = CLASS_NAMES
) -> list[Detection]:
    """Read one YOLO label file (:func:`read_yolo_rows`) for an image of ``width`` ×
    ``height`` pixels.

    Raises
    ------
    InputFileError
        Naming the file and line of a malformed line.
    """
    out = []
    for cls, cx, cy, w, h, score in read_yolo_rows(path):
        box = ((cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width, (cy + h / 2) * height)
        kind = class_names.get(int(cls), f"class{int(cls)}")
        out.append(Detection(kind, box, None if math.isnan(score) else float(score)))
    return out


def read_yolo_folder(
    folder: str | Path, images: Mapping[str, tuple[int, int]], *, class_names: Mapping[int, str] = CLASS_NAMES
) -> tuple[dict[str, list[Detection]], dict[str, str]]:
    """Read the label files of the given images from a folder.

    Parameters
    ----------
    folder
        Holds ``<image stem>.txt`` files.
    images
        Image file name → ``(width, height)`` pixels. Images without a label file have no
        detections (an empty list).

    Returns
    -------
    detections, skipped
        Image name → its detections; label file name → why it was put aside.
    """
    root = Path(folder)
    detections: dict[str, list[Detection]] = {}
    skipped: dict[str, str] = {}
    for name, (width, height) in sorted(images.items()):
        label = label_path(root, name)
        if not label.is_file():
            detections[name] = []
            continue
        try:
            detections[name] = read_yolo_labels(label, width, height, class_names=class_names)
        except InputFileError as exc:
            skipped[label.name] = str(exc)
    return detections, skipped
