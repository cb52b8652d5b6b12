"""Stages ``detect`` and ``train`` as Prefect tasks, cached by content.

``detect`` runs a trained model over a flight's images and writes, into a
content-addressed folder under ``cache_root``, one YOLO label file per image (the score
as a sixth column: what ``localise`` reads), ``detections.parquet`` (the ``detections``
table's rows) and ``details.json``; ``train`` trains one model (one fold of a K-fold
split, or all the images) into a content-addressed folder. Both return small JSON
documents saying where.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from prefect import task

from damwatch.atomic import atomic_file, write_json_atomic
from damwatch.detect.data import read_folds
from damwatch.detect.evaluate import evaluate_images, evaluation_doc
from damwatch.detect.fit import fit_detector
from damwatch.detect.infer import predict_folder
from damwatch.detect.kfold import image_keys
from damwatch.detect.output import detections_frame
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.sources import read_dataset
from damwatch.detect.weights import load_model, model_hash, read_sidecar
from damwatch.errors import ConfigError
from damwatch.params import DetectParams, PredictParams
from tasks.caching import RESULT_SERIALIZER, cache_key_ignoring, code_hash, task_cache_key

__all__ = ["detect_task", "detect_workdir", "train_task"]

EVAL_CONF = 0.001
"""Score threshold when scoring a model (the whole PR curve, as COCO evaluates)."""


def detect_workdir(cache_root: Path, stage: str, inputs: dict[str, Any]) -> Path:
    """The content-addressed folder of a stage's files: its inputs and this module's code."""
    key = task_cache_key(stage, code_hash(__name__), inputs)
    return cache_root / f"{stage}-{key.rpartition('-')[2][:20]}"


@task(
    name="detect",
    cache_key_fn=cache_key_ignoring("cache_root"),
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def detect_task(images: Path, weights: Path, params: PredictParams, cache_root: str) -> dict[str, Any]:
    """Detect people in every image of ``images``; write labels and detections under ``cache_root``.

    Returns
    -------
    dict
        ``labels`` (folder of YOLO files with scores), ``detections`` (parquet path),
        ``details`` (JSON path: per-image counts, skipped images and why, seconds),
        ``n_detections``, ``images_done``, ``skipped`` (image → reason), ``model`` (the
        weights' hash), ``names``.
    """
    t0 = time.perf_counter()
    side = read_sidecar(weights)
    model = load_model(weights)
    imgsz = int(side["imgsz"])
    names = {int(k): str(v) for k, v in (side.get("names") or {"0": "person"}).items()}
    workdir = detect_workdir(
        Path(cache_root), "detect", {"images": images, "weights": weights, "params": params}
    )
    predictor = ModelPredictor(model, params.conf_thres, params.iou_thres, params.max_det)
    done = predict_folder(
        images,
        workdir / "labels",
        predictor,
        imgsz=imgsz,
        sliced=params.sliced,
        tile=params.tile or imgsz,
        overlap_ratio=params.overlap,
        full_frame=params.full_frame,
    )
    mhash = model_hash(weights)
    frame = detections_frame(done.detections, done.sizes, names, mhash)
    table = workdir / "detections.parquet"
    with atomic_file(table) as fh:
        frame.to_parquet(fh, index=False)
    seconds = time.perf_counter() - t0
    details = {
        "per_image": {name: len(d) for name, d in sorted(done.detections.items())},
        "skipped": done.skipped,
        "seconds": seconds,
        "seconds_per_image": seconds / max(len(done.detections), 1),
        "weights": str(weights),
        "model": mhash,
        "imgsz": imgsz,
        "params": params.model_dump(mode="json"),
    }
    write_json_atomic(details, workdir / "details.json")
    return {
        "labels": str(workdir / "labels"),
        "detections": str(table),
        "details": str(workdir / "details.json"),
        "n_detections": len(frame),
        "images_done": len(done.detections),
        "skipped": done.skipped,
        "model": mhash,
        "names": {str(k): v for k, v in names.items()},
    }


@task(
    name="train",
    cache_key_fn=cache_key_ignoring("cache_root"),
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def train_task(
    data: list[Path], folds_file: Path | None, fold: int | None, training: dict[str, Any], cache_root: str
) -> dict[str, Any]:
    """Train one model: on every image of ``data``, or (``fold`` given) on the images the
    saved assignment ``folds_file`` puts in other folds, scored on fold ``fold``'s.

    The key holds the datasets' and the assignment's contents, the fold, the training
    values (:meth:`DetectParams.training`) and this module's code; a killed run resumes
    from its last epoch's checkpoint.

    Returns
    -------
    dict
        ``weights`` (the EMA weights, ``best.safetensors``), ``metrics_csv`` (per epoch),
        ``history``, ``validation`` (:func:`damwatch.detect.evaluate.evaluation_doc` on the
        held-out fold, or ``None``), ``fold``, ``n_train``, ``n_validate``.
    """
    params = DetectParams.model_validate(training)
    dataset = read_dataset(data)
    train_items, val_items = dataset.items, []
    if fold is not None:
        if folds_file is None:
            raise ConfigError("a fold to train needs the saved fold assignment (folds.json)")
        fold_of = read_folds(folds_file)
        keys = image_keys([item.image for item in dataset.items], data)
        missing = [k for k in keys if k not in fold_of]
        if missing:
            raise ConfigError(
                f"{folds_file}: {len(missing)} images have no fold (e.g. {missing[0]}); the data "
                "changed since the folds were assigned: run the kfold stage again"
            )
        train_items = [i for i, k in zip(dataset.items, keys, strict=True) if fold_of[k] != fold]
        val_items = [i for i, k in zip(dataset.items, keys, strict=True) if fold_of[k] == fold]
    label = "all" if fold is None else f"fold{fold}"
    inputs = {"data": data, "folds_file": folds_file, "fold": fold, "training": training}
    workdir = detect_workdir(Path(cache_root), f"train-{label}", inputs)
    resume = (workdir / "last.safetensors").is_file() and (workdir / "last.json").is_file()
    result = fit_detector(
        train_items,
        dataset.names,
        params,
        workdir,
        resume=resume,
        extra={"fold": fold},
        stage=f"train {label}",
    )
    validation = None
    if val_items:
        model = load_model(result.weights)
        ev = evaluate_images(ModelPredictor(model, EVAL_CONF, 0.7), val_items, imgsz=params.imgsz)
        validation = evaluation_doc(ev.result) | {"skipped": ev.skipped}
        write_json_atomic(validation, workdir / "validation.json")
    return {
        "weights": str(result.weights),
        "metrics_csv": str(workdir / "metrics.csv"),
        "history": result.history,
        "validation": validation,
        "fold": fold,
        "n_train": len(train_items),
        "n_validate": len(val_items),
    }
