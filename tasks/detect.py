"""Stages ``detect`` and ``train`` as Prefect tasks, cached by content.

``detect`` runs a trained model over one image and returns its detections (a small JSON
document; :func:`flows.detect.detect_flow` fans it out over a flight's images and writes
the label files and the table). ``train`` trains one model (one fold of a K-fold split,
or all the images) into a content-addressed folder under ``cache_root`` and returns where.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from prefect import task

from damwatch.atomic import write_json_atomic
from damwatch.damconfig import FenceZone
from damwatch.detect.backend import load_detector
from damwatch.detect.data import load_image, read_folds
from damwatch.detect.evaluate import evaluate_weights, evaluation_doc
from damwatch.detect.fit import fit_detector
from damwatch.detect.infer import predict_image
from damwatch.detect.kfold import image_keys
from damwatch.detect.sources import read_dataset
from damwatch.detect.weights import read_sidecar
from damwatch.detect.zones import frame_tiles_to_search, zone_outlines
from damwatch.errors import ConfigError, ImageMetadataError, InputFileError
from damwatch.fence.zones import Fence
from damwatch.ingest.dji import read_dji_metadata
from damwatch.params import DetectParams, Params, PredictParams
from damwatch.transform.io import read_transform
from tasks.caching import RESULT_SERIALIZER, cache_key_ignoring, code_hash, content_cache_key, task_cache_key
from tasks.retry import RETRY_TRANSIENT
from tasks.surface import surface_model

__all__ = ["detect_task", "detect_workdir", "train_task", "zone_tiles_task"]


def detect_workdir(cache_root: Path, stage: str, inputs: dict[str, Any]) -> Path:
    """The content-addressed folder of a stage's files: its inputs and this module's code."""
    key = task_cache_key(stage, code_hash(__name__), inputs)
    return cache_root / f"{stage}-{key.rpartition('-')[2][:20]}"


@task(
    **RETRY_TRANSIENT,
    name="detect",
    cache_key_fn=content_cache_key,
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def detect_task(
    image: Path, weights: Path, params: PredictParams, search: list[bool] | None = None
) -> dict[str, Any]:
    """Detect people in one image (the fan-out unit: one task per image, cached by the
    image's and the weights' contents and the settings). ``search``: the tiles to run
    (:func:`zone_tiles_task`), ``None``: all.

    Runs on one thread (torch's or ONNX Runtime's, ``params.backend``), so that a task
    gives the same bits wherever it runs (here, beside other tasks in threads, or on a
    Dask worker).

    Returns
    -------
    dict
        ``image`` (file name), ``width``, ``height``, ``detections`` (``[x0, y0, x1, y1,
        score, class]`` rows, pixels) — or ``image`` and ``error`` (why it was not read).
    """
    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)
    detector = load_detector(weights, params, threads=1)
    imgsz = detector.imgsz
    try:
        frame = load_image(image)
    except InputFileError as exc:
        return {"image": image.name, "error": str(exc)}
    with torch.no_grad():
        dets = predict_image(
            frame,
            detector.predictor,
            imgsz=imgsz,
            sliced=params.sliced,
            tile=params.tile or imgsz,
            overlap_ratio=params.overlap,
            full_frame=params.full_frame,
            search=search,
            min_score=params.min_score,
        )
    _, h, w = frame.shape
    return {"image": image.name, "width": w, "height": h, "detections": dets.double().tolist()}


@task(name="zone-tiles", persist_result=False)
def zone_tiles_task(
    images: list[Path],
    transform_json: Path,
    surface_file: Path,
    zones: list[FenceZone],
    weights: Path,
    params: Params,
) -> list[list[bool] | None]:
    """Per image, the tiles of the sliced pass that can show someone in a fence zone
    (:func:`damwatch.detect.zones.frame_tiles_to_search`); ``None`` where it cannot tell."""
    pp, loc = params.detect.predict, params.localise
    tile = pp.tile or int(read_sidecar(weights)["imgsz"])
    transform, _, _ = read_transform(transform_json)
    surface = surface_model(
        surface_file, cell_m=loc.surface_cell_m, fill_distance_m=loc.surface_fill_distance_m
    )
    outlines = zone_outlines(Fence.from_zones(zones).zones, surface)
    out: list[list[bool] | None] = []
    for image in images:
        try:
            meta = read_dji_metadata(image)
        except ImageMetadataError:
            out.append(None)
            continue
        out.append(
            frame_tiles_to_search(
                image,
                meta,
                transform,
                outlines,
                tile=tile,
                overlap=pp.overlap,
                lever_arm_m=params.ingest.lever_arm_m,
                gnss_sigma_m=(loc.gnss_horizontal_m, loc.gnss_vertical_m),
            )
        )
    return out


@task(
    **RETRY_TRANSIENT,
    name="train",
    cache_key_fn=cache_key_ignoring("cache_root"),
    persist_result=True,
    result_serializer=RESULT_SERIALIZER,
)
def train_task(
    data: list[Path],
    folds_file: Path | None,
    fold: int | None,
    training: dict[str, Any],
    cache_root: str,
    val: list[Path] | None = None,
    *,
    nms_iou: float,
) -> dict[str, Any]:
    """Train one model: on every image of ``data``, or (``fold`` given) on the images the
    saved assignment ``folds_file`` puts in other folds, scored on fold ``fold``'s. With
    ``val`` (datasets), the weights are scored on them after every epoch (the validation
    curve in ``metrics.csv``). Both scorings suppress overlaps at ``nms_iou``
    (``detect.predict.iou_thres``, as the pipeline runs the model).

    The key holds the datasets' and the assignment's contents, the fold, the training
    values (:meth:`DetectParams.training`) and this module's code; a killed run resumes
    from its last epoch's checkpoint (a lengthened schedule's first part too).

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
    inputs = {
        "data": data,
        "folds_file": folds_file,
        "fold": fold,
        "training": training,
        "val": val,
        "nms_iou": nms_iou,
    }
    workdir = detect_workdir(Path(cache_root), f"train-{label}", inputs)
    result = fit_detector(
        train_items,
        dataset.names,
        params,
        workdir,
        resume=True,
        extra={"fold": fold},
        stage=f"train {label}",
        val_items=read_dataset(val).items if val else (),
        iou_thres=nms_iou,
    )
    validation = None
    if val_items:
        ev, _ = evaluate_weights(result.weights, val_items, PredictParams(iou_thres=nms_iou))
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
