"""Training a detector on labelled images: the model the params name, on the images given,
with what it was trained on recorded in its sidecar."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from damwatch.detect.data import LabelledImage, load_sample
from damwatch.detect.model import build_model
from damwatch.detect.train import TrainResult, train
from damwatch.errors import ConfigError
from damwatch.params import DetectParams
from damwatch.progress import advance

__all__ = ["dataset_hash", "fit_detector", "training_hash"]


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
) -> TrainResult:
    """Train ``params.variant``/``params.scale`` from its seeded initial weights on ``items``
    letterboxed to ``params.imgsz``; the weights land in ``out_dir`` (see
    :func:`damwatch.detect.train.train`).

    The sidecar records ``names``, ``data_sha256`` (:func:`dataset_hash`),
    ``training_sha256`` (:func:`training_hash`), ``n_images``, ``n_boxes`` and ``extra``.
    Each finished epoch advances the progress of ``stage`` (:mod:`damwatch.progress`).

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

    advance(stage, 0, params.epochs)
    return train(
        model,
        samples,
        params,
        out_dir,
        resume=resume,
        stop_after_epochs=stop_after_epochs,
        sidecar_extra=side,
        on_epoch=epoch_done,
    )
