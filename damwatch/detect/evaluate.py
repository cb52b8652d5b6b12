"""Scoring a detector on labelled images: its detections in each image's own pixels
against the image's labels.

The detector sees each image as it would in use — letterboxed whole, or sliced into
tiles (:func:`damwatch.detect.infer.predict_image`) — and the detections and labels are
compared in the image's pixels, so the size bands of
:data:`damwatch.detect.metrics.SIZE_BANDS` are sizes in the picture, not in the model's
input. The report (:func:`evaluation_doc`) is what ``damwatch detect evaluate --out``
writes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from damwatch.detect.boxes import xywh2xyxy
from damwatch.detect.data import LabelledImage, load_image
from damwatch.detect.infer import predict_image
from damwatch.detect.metrics import EvalResult, evaluate
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.sliced import Predictor
from damwatch.detect.weights import load_model, model_hash, read_sidecar
from damwatch.errors import InputFileError
from damwatch.params import PredictParams

__all__ = [
    "EVAL_CONF",
    "DatasetEvaluation",
    "evaluate_images",
    "evaluate_weights",
    "evaluation_doc",
    "labels_px",
    "plot_pr_curve",
]

EVAL_CONF = 0.001
"""Score threshold when scoring a model: the whole PR curve, as COCO evaluates."""


def labels_px(item: LabelledImage, width: int, height: int) -> Tensor:
    """An image's labels as ``(n, 5)`` ``class, x0, y0, x1, y1`` in its pixels."""
    b = torch.from_numpy(np.asarray(item.boxes, dtype=np.float32)).reshape(-1, 5)
    scale = torch.tensor([width, height, width, height], dtype=torch.float32)
    return torch.cat((b[:, :1], xywh2xyxy(b[:, 1:5]) * scale), 1)


@dataclass
class DatasetEvaluation:
    """Attributes
    ----------
    result
        The metrics over the images that could be read.
    predictions, labels
        Per scored image, ``(n, 6)`` detections and ``(m, 5)`` labels, its pixels.
    images
        The scored images' files, in order.
    skipped
        Image file → why it was not scored.
    """

    result: EvalResult
    predictions: list[Tensor] = field(default_factory=list)
    labels: list[Tensor] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)


def evaluate_images(
    predictor: Predictor,
    items: Sequence[LabelledImage],
    *,
    imgsz: int,
    sliced: bool = False,
    tile: int | None = None,
    overlap_ratio: float = 0.2,
    full_frame: bool = True,
    on_image: Callable[[str], None] | None = None,
) -> DatasetEvaluation:
    """Detect in every image of ``items`` and score the detections against its labels.

    Parameters
    ----------
    predictor
        E.g. :class:`damwatch.detect.predict.ModelPredictor` with a low score threshold
        (0.001: the whole PR curve).
    imgsz
        The model's input side, pixels (letterbox size, and the full-frame pass's).
    sliced, tile, overlap_ratio, full_frame
        As :func:`damwatch.detect.infer.predict_image` (``tile`` ``None``: ``imgsz``).
    on_image
        Called with each image's name when it is done.
    """
    preds: list[Tensor] = []
    gts: list[Tensor] = []
    files: list[Path] = []
    skipped: dict[str, str] = {}
    for item in items:
        try:
            image = load_image(item.image)
        except InputFileError as exc:
            skipped[item.image.name] = str(exc)
            continue
        _, h, w = image.shape
        with torch.no_grad():
            dets = predict_image(
                image,
                predictor,
                imgsz=imgsz,
                sliced=sliced,
                tile=tile or imgsz,
                overlap_ratio=overlap_ratio,
                full_frame=full_frame,
            )
        preds.append(dets)
        gts.append(labels_px(item, w, h))
        files.append(item.image)
        if on_image is not None:
            on_image(item.image.name)
    return DatasetEvaluation(evaluate(preds, gts), preds, gts, files, skipped)


def evaluate_weights(
    weights: str | Path,
    items: Sequence[LabelledImage],
    predict: PredictParams,
    *,
    sliced: bool = False,
    on_image: Callable[[str], None] | None = None,
) -> tuple[DatasetEvaluation, dict[str, Any]]:
    """Score the model in ``weights`` on ``items`` as ``predict`` runs it (its NMS IoU,
    ``max_det`` and, ``sliced``, its tiles; every score from :data:`EVAL_CONF`).

    Returns
    -------
    DatasetEvaluation, dict
        The evaluation, and its report: :func:`evaluation_doc` with the model's hash,
        ``variant``, ``scale``, ``imgsz`` (its input side, px), ``sliced`` and ``nms_iou``.
    """
    model, side = load_model(weights), read_sidecar(weights)
    imgsz = int(side["imgsz"])
    ev = evaluate_images(
        ModelPredictor(model, EVAL_CONF, predict.iou_thres, predict.max_det),
        items,
        imgsz=imgsz,
        sliced=sliced,
        tile=predict.tile,
        overlap_ratio=predict.overlap,
        full_frame=predict.full_frame,
        on_image=on_image,
    )
    doc = evaluation_doc(ev.result) | {
        "model": model_hash(weights),
        "variant": side.get("variant"),
        "scale": side.get("scale"),
        "imgsz": imgsz,
        "sliced": sliced,
        "nms_iou": predict.iou_thres,
    }
    return ev, doc


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def evaluation_doc(result: EvalResult) -> dict[str, Any]:
    """The report's numbers: ``precision``, ``recall``, ``f1`` (at ``conf_threshold``),
    ``map50``, ``map50_95``, ``ap50_tiny``, ``ap50_small``, ``ap50_large``,
    ``fp_per_background_image``, ``n_images``, ``n_boxes`` (NaN — a band without labels,
    no background images — as ``null``); the PR curve is left to :func:`plot_pr_curve`."""
    doc: dict[str, Any] = {}
    for f in dataclasses.fields(result):
        if f.name in ("pr_recall", "pr_precision"):
            continue
        v = getattr(result, f.name)
        doc[f.name] = _finite(float(v)) if isinstance(v, float) else v
    return doc


def plot_pr_curve(result: EvalResult, stem: Path, *, title: str = "") -> list[Path]:
    """The precision–recall curve at IoU 0.5 (PNG + SVG at ``stem``), its AP and the
    best-F1 point marked."""
    from damwatch import plots

    with plots.figure() as (fig, ax):
        ax.plot(result.pr_recall, result.pr_precision, lw=1.6, label=f"mAP50 {result.map50:.3f}")
        ax.plot(
            [result.recall],
            [result.precision],
            "o",
            label=f"best F1 {result.f1:.3f} at score {result.conf_threshold:.2f}",
        )
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("recall")
        ax.set_ylabel("precision")
        ax.set_title(title or f"{result.n_boxes} people in {result.n_images} images")
        ax.legend(loc="lower left")
        return plots.save(fig, stem)
