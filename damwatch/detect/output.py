"""Detections written as YOLO label files with the score (as the fence's reader takes
them), and as rows of the ``detections`` table.

One ``NAME.txt`` per image, a line ``class cx cy w h score`` per detection: the box centre
and size as fractions of the image's width and height, six decimals (what ``yolo predict
--save-txt --save-conf`` writes, and what :func:`damwatch.localise.detections.read_yolo_labels`
reads). Boxes are clipped to the image first, so a detection reaching past an edge keeps
its visible part; one that clips to nothing is dropped.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd
from torch import Tensor

from damwatch.atomic import atomic_file
from damwatch.store import TABLES

__all__ = [
    "DETECTION_COLUMNS",
    "clear_labels",
    "detections_frame",
    "format_yolo_lines",
    "write_yolo_predictions",
]

DETECTION_COLUMNS = tuple(f.name for f in TABLES["detections"].fields)
"""The ``detections`` table's own columns, in order (its schema in :mod:`damwatch.store`)."""


def format_yolo_lines(dets: Tensor, width: int, height: int) -> list[str]:
    """Lines for ``(n, 6)`` detections ``x0, y0, x1, y1, score, class`` in pixels of a
    ``width × height`` image."""
    lines = []
    clipped = dets.double().clone()
    clipped[:, [0, 2]] = clipped[:, [0, 2]].clamp(0, width)
    clipped[:, [1, 3]] = clipped[:, [1, 3]].clamp(0, height)
    for x0, y0, x1, y1, score, cls in clipped.tolist():
        if x1 - x0 <= 0 or y1 - y0 <= 0:
            continue
        cx, cy = (x0 + x1) / 2 / width, (y0 + y1) / 2 / height
        w, h = (x1 - x0) / width, (y1 - y0) / height
        lines.append(f"{int(cls)} {cx:.6f} {cy:.6f} {w:.6f} {h:.6f} {score:.6f}")
    return lines


def clear_labels(folder: Path) -> None:
    """Remove the YOLO label files (``*.txt``) a detection pass left in ``folder``, before
    another pass writes its own there."""
    if folder.is_dir():
        for old in folder.glob("*.txt"):
            old.unlink()


def write_yolo_predictions(path: str | Path, dets: Tensor, width: int, height: int) -> None:
    """Write one image's detections (an empty file when there are none), atomically."""
    text = "".join(f"{line}\n" for line in format_yolo_lines(dets, width, height))
    with atomic_file(path, durable=False) as fh:
        fh.write(text.encode("utf-8"))


def detections_frame(
    detections: Mapping[str, Tensor],
    sizes: Mapping[str, tuple[int, int]],
    names: Mapping[int, str],
    model: str,
) -> pd.DataFrame:
    """The ``detections`` table's rows (:data:`damwatch.store.TABLES`): one per detection,
    images in name order, boxes clipped to the image, pixels.

    Parameters
    ----------
    detections
        Image file name → ``(n, 6)`` ``x0, y0, x1, y1, score, class``, its pixels.
    sizes
        Image file name → ``(width, height)``.
    names
        Class id → name.
    model
        The weights' hash (``model`` column).
    """
    rows: list[dict[str, object]] = []
    for image in sorted(detections):
        width, height = sizes[image]
        dets = detections[image].double()
        for bx0, by0, bx1, by1, score, cls in dets.tolist():
            x0, x1 = min(max(bx0, 0.0), width), min(max(bx1, 0.0), width)
            y0, y1 = min(max(by0, 0.0), height), min(max(by1, 0.0), height)
            if x1 <= x0 or y1 <= y0:
                continue
            rows.append(
                {
                    "image": image,
                    "class_name": names.get(int(cls), str(int(cls))),
                    "class_id": int(cls),
                    "x0_px": x0,
                    "y0_px": y0,
                    "x1_px": x1,
                    "y1_px": y1,
                    "score": score,
                    "width_px": int(width),
                    "height_px": int(height),
                    "model": model,
                }
            )
    return pd.DataFrame(rows, columns=DETECTION_COLUMNS)
