"""Training a detector on labelled images: the model the params name, on the images given,
with what it was trained on recorded in its sidecar."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from damwatch.detect.data import LabelledImage, load_sample
from damwatch.detect.metrics import evaluate
from damwatch.detect.model import build_model
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.train import CHECKPOINT, TrainResult, train
from damwatch.detect.weights import sidecar_path
from damwatch.errors import ConfigError
from damwatch.params import DetectParams
from damwatch.progress import advance

__all__ = ["dataset_hash", "fit_detector", "lengthened", "training_hash", "validation_scorer"]

VAL_CONF = 0.001
"""Score threshold of the per-epoch validation: the whole PR curve."""


def dataset_hash(items: Sequence[LabelledImage]) -> str:
    """SHA-256 over the images' names, bytes and labels, in order (what the weights saw)."""
    h = hashlib.sha256()
    for item in items:
        h.update(item.image.name.encode())
        h.update(hashlib.sha256(item.image.read_bytes()).digest())
        h.update(np.ascontiguousarray(item.boxes, dtype=np.float32).tobytes())
    return h.hexdigest()


def training_hash(params: DetectParams) -> str:
    """SHA-256 of the training values (:meth:`DetectParams.training`), canonical JSON."""
    return hashlib.sha256(json.dumps(params.training(), sort_keys=True).encode()).hexdigest()


def fit_detector(
    items: Sequence[LabelledImage],
    names: Mapping[int, str],
    params: DetectParams,
    out_dir: str | Path,
    *,
    resume: bool = False,
    stop_after_epochs: int | None = None,
    extra: Mapping[str, Any] | None = None,
    on_epoch: Callable[[dict[str, float]], None] | None = None,
    stage: str = "train",
    val_items: Sequence[LabelledImage] = (),
    iou_thres: float = 0.7,
) -> TrainResult:
    """Train ``params.variant``/``params.scale`` from its seeded initial weights on ``items``
    letterboxed to ``params.imgsz``; the weights land in ``out_dir`` (see
    :func:`damwatch.detect.train.train`).

    A lengthened schedule (``params.extended_from_epochs`` = n) first trains the n-epoch run
    in ``out_dir/first-n-epochs``, then continues its last checkpoint in ``out_dir`` to
    ``params.epochs`` (:func:`lengthened`). ``resume`` continues each part from its own
    checkpoint where one exists and starts it afresh where none does.

    The sidecar records ``names``, ``data_sha256`` (:func:`dataset_hash`),
    ``training_sha256`` (:func:`training_hash`), ``n_images``, ``n_boxes`` and ``extra``.
    Each finished epoch advances the progress of ``stage`` (:mod:`damwatch.progress`).
    With ``val_items``, the EMA weights are scored on them after every epoch
    (:func:`validation_scorer`, NMS at ``iou_thres``): the validation curve.

    Raises
    ------
    ConfigError
        No images, or class ids in the labels that ``names`` lacks.
    """
    if not items:
        raise ConfigError("detector training: no labelled images")
    ids = {int(c) for item in items for c in np.asarray(item.boxes)[:, 0].tolist()}
    if not ids <= set(names):
        raise ConfigError(f"detector training: class ids {sorted(ids - set(names))} have no name")
    samples = [load_sample(item, params.imgsz) for item in items]
    model = build_model(params.variant, params.scale, len(names), seed=params.seed)
    side = {
        "names": {str(k): v for k, v in sorted(names.items())},
        "data_sha256": dataset_hash(items),
        "training_sha256": training_hash(params),
        "n_images": len(items),
        "n_boxes": int(sum(len(i.boxes) for i in items)),
        **(extra or {}),
    }

    def epoch_done(row: dict[str, float]) -> None:
        advance(stage, int(row["epoch"]), params.epochs)
        if on_epoch is not None:
            on_epoch(row)

    validate = None
    if val_items:
        validate = validation_scorer([load_sample(i, params.imgsz) for i in val_items], iou_thres)
    out = Path(out_dir)
    advance(stage, 0, params.epochs)
    if params.extended_from_epochs is not None and not (resume and _has_checkpoint(out)):
        first, short = lengthened(params)
        part = out / f"first-{first}-epochs"
        done = train(
            model,
            samples,
            short,
            part,
            resume=resume and _has_checkpoint(part),
            stop_after_epochs=stop_after_epochs,
            sidecar_extra=side,
            on_epoch=epoch_done,
            validate=validate,
        )
        if len(done.history) < first:  # stopped inside the first part
            return done
        out.mkdir(parents=True, exist_ok=True)
        for src in (part / CHECKPOINT, sidecar_path(part / CHECKPOINT)):
            shutil.copyfile(src, out / src.name)
        model, resume = build_model(params.variant, params.scale, len(names), seed=params.seed), True
    return train(
        model,
        samples,
        params,
        out,
        resume=resume and _has_checkpoint(out),
        stop_after_epochs=stop_after_epochs,
        sidecar_extra=side,
        on_epoch=epoch_done,
        validate=validate,
    )


def _has_checkpoint(folder: Path) -> bool:
    """A whole checkpoint in ``folder``: the tensors and their sidecar (a run killed between
    the two writes left neither usable)."""
    return (folder / CHECKPOINT).is_file() and sidecar_path(folder / CHECKPOINT).is_file()


def lengthened(params: DetectParams) -> tuple[int, DetectParams]:
    """The finished run that a lengthened schedule continues: its epochs, and its params
    (one schedule of ``params.extended_from_epochs`` epochs, the rest as ``params``).

    Raises
    ------
    ConfigError
        ``params`` is one schedule (``extended_from_epochs`` is ``None``), or its first part
        is not shorter than the whole.
    """
    first = params.extended_from_epochs
    if first is None:
        raise ConfigError("detector training: the schedule is not lengthened (extended_from_epochs is null)")
    if first >= params.epochs:  # a model_copy skips the params' own check
        raise ConfigError(
            f"detector training: extended_from_epochs ({first}) must be fewer than epochs ({params.epochs})"
        )
    return first, params.model_copy(update={"epochs": first, "extended_from_epochs": None})


def validation_scorer(
    samples: Sequence[tuple[torch.Tensor, torch.Tensor]], iou_thres: float = 0.7, batch: int = 32
) -> Callable[[nn.Module], dict[str, float]]:
    """A scorer of a model on letterboxed ``(image (3, S, S), boxes (n, 5) class, x0, y0, x1,
    y1 px)`` samples: ``val_map50``, ``val_map50_95``, ``val_precision``, ``val_recall``
    (at the F1-best threshold), from the model's predictions at :data:`VAL_CONF`."""

    def score(model: nn.Module) -> dict[str, float]:
        predictor = ModelPredictor(model, VAL_CONF, iou_thres)  # type: ignore[arg-type]
        preds: list[torch.Tensor] = []
        for i in range(0, len(samples), batch):
            preds += predictor(torch.stack([img for img, _ in samples[i : i + batch]]))
        r = evaluate(preds, [boxes for _, boxes in samples])
        return {
            "val_map50": r.map50,
            "val_map50_95": r.map50_95,
            "val_precision": r.precision,
            "val_recall": r.recall,
        }

    return score
