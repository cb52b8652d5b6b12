"""A detector pass on disk (:class:`damwatch.dataset.DetectOutputs`): ``labels/`` (one YOLO
file with scores per image), ``detections.parquet`` (the ``detections`` table's rows) and
``detect.json`` (the pass's :class:`~damwatch.detect.summary.DetectSummary`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd
from torch import Tensor

from damwatch.atomic import atomic_file, write_json_atomic
from damwatch.dataset import DetectOutputs, label_path, load_json_as
from damwatch.detect.output import clear_labels, detections_frame, write_yolo_predictions
from damwatch.detect.summary import DetectSummary
from damwatch.detect.weights import read_sidecar

__all__ = ["load_summary", "save_detections", "save_labels", "save_summary"]


def save_labels(
    out: DetectOutputs, detections: Mapping[str, Tensor], sizes: Mapping[str, tuple[int, int]]
) -> None:
    """One YOLO label file with scores per image under ``out.labels``, in place of every
    label file an earlier pass left there (a frame not searched this time, too coarse or
    unreadable, must not keep an old pass's people for ``localise`` to locate).

    Parameters
    ----------
    detections, sizes
        Image file name → ``(n, 6)`` detections in its pixels, and its ``(width, height)``.
    """
    clear_labels(out.labels)
    for name, d in detections.items():
        write_yolo_predictions(label_path(out.labels, name), d, *sizes[name])


def save_detections(
    out: DetectOutputs,
    detections: Mapping[str, Tensor],
    sizes: Mapping[str, tuple[int, int]],
    weights: Path,
    model: str,
) -> pd.DataFrame:
    """Write ``detections.parquet`` (atomically) and return its rows
    (:func:`damwatch.detect.output.detections_frame`, stamped with ``model``, the weights'
    hash, and the class names of their sidecar)."""
    side = read_sidecar(weights)
    names = {int(k): str(v) for k, v in (side.get("names") or {"0": "person"}).items()}
    rows = detections_frame(detections, sizes, names, model)
    out.path.mkdir(parents=True, exist_ok=True)
    with atomic_file(out.detections) as fh:
        rows.to_parquet(fh, index=False)
    return rows


def save_summary(out: DetectOutputs, summary: DetectSummary) -> None:
    """Write ``detect.json`` under ``out`` (atomically)."""
    write_json_atomic(summary.to_json(), out.summary)


def load_summary(out: DetectOutputs) -> DetectSummary:
    """Read ``detect.json`` from ``out``.

    Raises
    ------
    InputFileError
        The file is missing, not JSON, or not a detection summary.
    """
    return load_json_as(
        out.summary, DetectSummary.from_json, "detection summary", "run `damwatch detect predict`"
    )
