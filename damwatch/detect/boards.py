"""Detections on the GCP boards: the one hard negative whose place in each image the
pipeline already knows (the registration stage found the boards to register the flight).

A detection is *on* a board when its box covers the board's centre pixel. Such a detection
is not dropped — a person may stand on a board — but reported and counted, so that a model
that takes boards for people shows it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from damwatch.detect.summary import BoardHit
from damwatch.errors import InputFileError

__all__ = [
    "BOARD_COLUMNS",
    "covering",
    "detections_on_boards",
    "read_board_sightings",
    "write_board_sightings",
]

BOARD_COLUMNS = ["gcp", "image", "u_px", "v_px"]
"""One GCP board seen in one image: its name, the image's file name, the centre's pixel
(corner convention: the image's top-left corner is 0, 0)."""


def covering(boxes_px: np.ndarray, points_px: np.ndarray, margin_px: float = 2.0) -> np.ndarray:
    """Which boxes cover which points: ``(n, m)`` bool, box ``i`` (``x0, y0, x1, y1``,
    pixels, grown by ``margin_px`` each side) holds point ``j`` (``u, v``, pixels)."""
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    q = np.asarray(points_px, dtype=float).reshape(-1, 2)
    u, v = q[None, :, 0], q[None, :, 1]
    return (
        (u >= b[:, :1] - margin_px)
        & (u <= b[:, 2:3] + margin_px)
        & (v >= b[:, 1:2] - margin_px)
        & (v <= b[:, 3:4] + margin_px)
    )


def write_board_sightings(rows: Iterable[tuple[str, str, float, float]], path: Path) -> None:
    """Write ``(gcp, image, u_px, v_px)`` rows as a CSV of :data:`BOARD_COLUMNS`."""
    pd.DataFrame(list(rows), columns=BOARD_COLUMNS).to_csv(path, index=False)


def read_board_sightings(path: Path) -> dict[str, list[tuple[str, float, float]]]:
    """Image file name → ``[(gcp, u_px, v_px)]`` from a CSV of :data:`BOARD_COLUMNS`.

    Raises
    ------
    InputFileError
        The file is unreadable or lacks a column.
    """
    try:
        table = pd.read_csv(path, dtype={"gcp": str, "image": str})
    except (OSError, ValueError) as exc:
        raise InputFileError(path, f"cannot read the GCP board sightings: {exc}") from exc
    missing = [c for c in BOARD_COLUMNS if c not in table.columns]
    if missing:
        raise InputFileError(path, f"no column {', '.join(missing)} (need {', '.join(BOARD_COLUMNS)})")
    out: dict[str, list[tuple[str, float, float]]] = {}
    for gcp, image, u, v in zip(table["gcp"], table["image"], table["u_px"], table["v_px"], strict=True):
        out.setdefault(str(image), []).append((str(gcp), float(u), float(v)))
    return out


def detections_on_boards(
    detections: Mapping[str, torch.Tensor],
    boards: Mapping[str, list[tuple[str, float, float]]],
    margin_px: float = 2.0,
) -> tuple[BoardHit, ...]:
    """The detections that cover a board's centre.

    Parameters
    ----------
    detections
        Image file name → ``(n, ≥5)`` rows ``x0, y0, x1, y1, score, …``, pixels.
    boards
        Image file name → ``[(gcp, u_px, v_px)]`` (:func:`read_board_sightings`).

    Returns
    -------
    tuple of BoardHit
        In image and line order (``line``: the detection's in the image's label file, from 1).
    """
    out = []
    for image in sorted(detections):
        dets, seen = detections[image], boards.get(image, [])
        if not len(dets) or not seen:
            continue
        d = dets.detach().cpu().double().numpy()
        hits = covering(d[:, :4], np.array([(u, v) for _, u, v in seen]), margin_px)
        for k in range(len(d)):
            if hits[k].any():
                gcp = seen[int(np.argmax(hits[k]))][0]
                out.append(BoardHit(image, k + 1, gcp, round(float(d[k, 4]), 4)))
    return tuple(out)
