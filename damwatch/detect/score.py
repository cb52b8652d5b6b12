"""A flight's detections (label files) against known boxes: which true person each
detection is, and which true people were found, by size.

Used where the truth is known by name — the twin's ``truth/boxes.csv`` (one row per
visible person per image: ``image, id, x_min, y_min, x_max, y_max``, pixels, corner
convention: ``x_max`` one past the last column) — to score the detector in the pipeline:
its ``localise`` target ids are ``<image>#<line>``, so a matched line says which person a
target, and an alert, is.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from damwatch.dataset import label_path
from damwatch.detect.boxes import box_iou
from damwatch.localise.detections import read_yolo_labels

__all__ = ["HEIGHT_BANDS_PX", "SIZE_BANDS_PX", "FlightMatch", "match_flight", "recall_by_size"]

SIZE_BANDS_PX = {"tiny": (0.0, 16.0), "small": (16.0, 32.0), "large": (32.0, float("inf"))}
"""``sqrt(w · h)`` pixel bands (as :data:`damwatch.detect.metrics.SIZE_BANDS`)."""

HEIGHT_BANDS_PX = {
    "below_8": (0.0, 8.0),
    "8_to_16": (8.0, 16.0),
    "16_to_32": (16.0, 32.0),
    "from_32": (32.0, float("inf")),
}
"""Box-height bands, pixels: a person under 8 px tall is hardly a person to anyone."""


@dataclass(frozen=True)
class FlightMatch:
    """Attributes
    ----------
    owner
        Detection target id (``<image>#<line>``, lines from 1) → true person id, for the
        detections matched at IoU ≥ ``iou``.
    boxes
        One row per true box: ``image``, ``id``, ``size_px`` (``sqrt(w · h)``),
        ``height_px``, ``found`` (matched at IoU ≥ ``iou``), ``centre_hit`` (some
        detection's centre within ``margin_px`` of the box).
    detections
        Detections read, in all.
    """

    owner: dict[str, str]
    boxes: pd.DataFrame
    detections: int


def match_flight(
    labels: Path,
    truth: pd.DataFrame,
    sizes: Mapping[str, tuple[int, int]],
    *,
    iou: float = 0.5,
    margin_px: float = 2.0,
) -> FlightMatch:
    """Match each image's detections (``labels/<stem>.txt``, YOLO with or without scores)
    to its true boxes: per true box in order, the unmatched detection of highest IoU, if
    that is at least ``iou``.

    Parameters
    ----------
    truth
        ``image, id, x_min, y_min, x_max, y_max`` rows (pixels, corner convention).
    sizes
        Image file name → ``(width, height)``, pixels: every image searched.
    """
    owner: dict[str, str] = {}
    rows: list[dict[str, Any]] = []
    n_det = 0
    by_image = dict(tuple(truth.groupby("image"))) if len(truth) else {}
    for image, (width, height) in sorted(sizes.items()):
        path = label_path(labels, image)
        dets = read_yolo_labels(path, width, height) if path.is_file() else []
        n_det += len(dets)
        boxes = by_image.get(image)
        if boxes is None:
            continue
        gt = torch.tensor(boxes[["x_min", "y_min", "x_max", "y_max"]].to_numpy(float))
        pred = torch.tensor([d.box_px for d in dets], dtype=torch.float64).reshape(-1, 4)
        overlaps = box_iou(gt, pred) if len(pred) else torch.zeros(len(gt), 0, dtype=torch.float64)
        taken: set[int] = set()
        centres = (pred[:, :2] + pred[:, 2:]) / 2
        for i, person in enumerate(boxes["id"].tolist()):
            best, best_k = iou, None
            for k in range(len(pred)):
                if k not in taken and float(overlaps[i, k]) >= best:
                    best, best_k = float(overlaps[i, k]), k
            if best_k is not None:
                taken.add(best_k)
                owner[f"{image}#{best_k + 1}"] = str(person)
            lo, hi = gt[i, :2] - margin_px, gt[i, 2:] + margin_px
            hit = bool(((centres >= lo) & (centres <= hi)).all(1).any()) if len(pred) else False
            w, h = (gt[i, 2:] - gt[i, :2]).tolist()
            rows.append(
                {
                    "image": image,
                    "id": person,
                    "size_px": float(np.sqrt(w * h)),
                    "height_px": float(h),
                    "found": best_k is not None,
                    "centre_hit": hit,
                }
            )
    return FlightMatch(
        owner,
        pd.DataFrame(rows, columns=["image", "id", "size_px", "height_px", "found", "centre_hit"]),
        n_det,
    )


def recall_by_size(
    boxes: pd.DataFrame, bands: Mapping[str, tuple[float, float]] = SIZE_BANDS_PX, column: str = "size_px"
) -> dict[str, dict[str, Any]]:
    """Per band of ``column`` (``[lo, hi)`` pixels; :data:`SIZE_BANDS_PX` of ``size_px``, or
    :data:`HEIGHT_BANDS_PX` of ``height_px``): ``boxes``, ``recall`` (IoU-matched share) and
    ``centre_recall`` (``None`` where the band is empty)."""
    out: dict[str, dict[str, Any]] = {}
    for name, (lo, hi) in bands.items():
        band = boxes[(boxes[column] >= lo) & (boxes[column] < hi)]
        n = len(band)
        out[name] = {
            "boxes": n,
            "recall": float(band["found"].mean()) if n else None,
            "centre_recall": float(band["centre_hit"].mean()) if n else None,
        }
    return out
