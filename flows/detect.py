"""Flows ``detect`` (people in a flight's images), ``detector-kfold`` (cross-validation),
``detector-train`` (the model to use) and ``detector-ablation`` (variants compared).

detect: a flight's images → one ``detect`` task per image (cached by content: the image,
the weights, the settings), run in threads or on Dask workers →
:class:`damwatch.dataset.DetectOutputs` (``labels/``, ``detect.json``,
``detections.parquet``) and the ``detections`` table; the YOLO label files are what
``localise`` locates.

detector-kfold: datasets → folds assigned once, grouped by scene, saved → one ``train``
task per fold (cached by content; resumed after a kill) → per-fold scores and their mean
± std (the paper's Table 3) in :class:`damwatch.dataset.DetectorModels`' ``kfold/``.

detector-train: datasets → one ``train`` task on every image → the weights, their
sidecar (with the cross-validation's summary when there is one) and the per-epoch
metrics in ``MODELS/``.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from prefect import flow, unmapped

from damwatch import store
from damwatch.atomic import write_json_atomic
from damwatch.dataset import DetectorModels, DetectOutputs
from damwatch.detect.boards import detections_on_boards, read_board_sightings
from damwatch.detect.data import assign_folds, image_files, write_folds
from damwatch.detect.gsd import too_coarse
from damwatch.detect.kfold import fold_indices, image_keys, summarise_folds
from damwatch.detect.outputs import save_detections, save_labels, save_summary
from damwatch.detect.sources import read_dataset
from damwatch.detect.summary import DetectSummary, TileCounts
from damwatch.detect.weights import (
    model_hash,
    read_sidecar,
    read_tensors,
    resolve_weights,
    sidecar_path,
    write_tensors,
)
from damwatch.params import Params, PredictParams
from flows.runners import Gathered, gather, task_runner
from tasks.detect import detect_task, train_task

__all__ = ["ablation_flow", "detect_flow", "kfold_flow", "train_flow"]


@flow(name="detect-images", persist_result=False)
def _detect_images(
    images: list[Path], weights: Path, params: PredictParams, search: list[list[bool] | None]
) -> Gathered:
    """One ``detect`` task per image, run by the flow's task runner (threads, or Dask)."""
    return gather(detect_task.map(images, unmapped(weights), unmapped(params), search), "detect")


@flow(name="detect", persist_result=False)
def detect_flow(
    images: Path,
    out: Path,
    params: Params | None = None,
    *,
    dam: str,
    epoch: str,
    tables: Path | None = None,
    weights: Path | None = None,
    dask: str | None = None,
    boards: Path | None = None,
    search: Mapping[str, list[bool] | None] | None = None,
) -> DetectSummary:
    """Detect people in every image of ``images``; record them in ``out`` and the tables.

    Parameters
    ----------
    weights
        The model (default ``detect.predict.weights``: the shipped one).
    tables
        Parquet tables root (``out/tables`` by default); the rows go to ``detections``
        under ``dam`` and ``epoch``, producer the model's hash.
    dask
        Run the per-image tasks on Dask workers: a scheduler's address, or ``local`` for
        a two-worker cluster on this machine (:func:`flows.runners.task_runner`);
        ``None``: threads here.
    boards
        Where the registration stage found the GCP boards (``gcp_boards.csv`` of the sfm
        flow): the detections on them are listed (:mod:`damwatch.detect.boards`).
    search
        Image file name → the tiles of its sliced pass to run (``zone_tiles_task``); an
        image not named, or ``None``, has every tile searched.
    """
    p = params or Params()
    outputs = DetectOutputs(out)
    path = resolve_weights(weights if weights is not None else p.detect.predict.weights)
    files = image_files(Path(images))
    coarse = too_coarse(files, p.detect.predict.max_gsd_m)
    files = [f for f in files if f.name not in coarse]
    masks = [(search or {}).get(f.name) for f in files]
    t0, threads = time.perf_counter(), torch.get_num_threads()
    try:
        gathered = _detect_images.with_options(task_runner=task_runner(dask))(
            files, path, p.detect.predict, masks
        )
    finally:
        torch.set_num_threads(threads)
    seconds = time.perf_counter() - t0
    done = {r["image"]: r for r in gathered.results if "error" not in r}
    dets = {n: torch.tensor(r["detections"], dtype=torch.float64).reshape(-1, 6) for n, r in done.items()}
    sizes = {n: (int(r["width"]), int(r["height"])) for n, r in done.items()}
    save_labels(outputs, dets, sizes)
    model = model_hash(path)
    rows = save_detections(outputs, dets, sizes, path, model)
    summary = DetectSummary.of_pass(
        images=len(dets), skipped={r["image"]: r["error"] for r in gathered.results if "error" in r},
        seconds=seconds, weights=str(path), model=model, detections=len(rows),
        labels=str(outputs.labels), settings=p.detect.predict.model_dump(mode="json"), epoch=epoch,
        task_runner=dask or "threads", cached=gathered.cached, too_coarse=coarse,
        on_gcp_boards=None if boards is None else detections_on_boards(dets, read_board_sightings(boards)),
        tiles=None if search is None else TileCounts.of_masks(masks), provenance=p.provenance(),
    )  # fmt: skip
    save_summary(outputs, summary)
    store.append(
        tables or outputs.tables, "detections", rows, dam=dam, epoch=epoch, crs="", frame="image",
        producer=summary.model,
    )  # fmt: skip
    return summary


@flow(name="detector-kfold", persist_result=False)
def kfold_flow(
    data: list[Path], out: Path, params: Params | None = None, cache_root: Path | None = None
) -> dict[str, Any]:
    """Assign folds (once: an existing ``folds.json`` for the same images is kept) and
    train and score one model per fold.

    Parameters
    ----------
    data
        Dataset folders or files (:func:`damwatch.detect.sources.read_dataset`).
    out
        The models folder (:class:`damwatch.dataset.DetectorModels`).
    cache_root
        Where the fold models are trained (``out/.cache`` by default).
    """
    p = params or Params()
    models = DetectorModels(out)
    cache = cache_root or models.cache
    dataset = read_dataset(data)
    keys = image_keys([i.image for i in dataset.items], data)
    k, seed = p.detect.kfold.k, p.detect.kfold.seed
    training, nms_iou = p.detect.kfold_training(), p.detect.predict.iou_thres
    folds = assign_folds(dataset.groups, k, seed)
    write_folds(models.folds, keys, dataset.groups, folds, k, seed)
    fold_indices(folds, k)  # every fold has images
    rows = []
    for fold in range(k):
        res = train_task(list(data), models.folds, fold, training, str(cache), nms_iou=nms_iou)
        rows.append(
            {"fold": fold, "n_train": res["n_train"], "n_validate": res["n_validate"]} | res["validation"]
        )
    summary = {
        "k": k,
        "seed": seed,
        "images": len(dataset.items),
        "groups": len(set(dataset.groups)),
        "skipped": [{"file": str(f), "reason": r} for f, r in dataset.skipped],
        "training": training,
        "folds": rows,
        "summary": summarise_folds(rows),
    } | p.provenance()
    write_json_atomic(summary, models.kfold)
    return summary


@flow(name="detector-train", persist_result=False)
def train_flow(
    data: list[Path],
    out: Path,
    params: Params | None = None,
    cache_root: Path | None = None,
    val: list[Path] | None = None,
) -> dict[str, Any]:
    """Train the model to use on every image of ``data``; copy it into ``out``. ``val``:
    datasets scored after every epoch (the validation curve; they choose nothing).

    The sidecar gains ``kfold`` (the cross-validation's mean ± std, when
    ``out/kfold/kfold.json`` was made from the same training values, the folds' own
    ``kfold.epochs`` aside) and the params
    file's name.
    """
    p = params or Params()
    models = DetectorModels(out)
    cache = cache_root or models.cache
    res = train_task(
        list(data),
        None,
        None,
        p.detect.training(),
        str(cache),
        list(val) if val else None,
        nms_iou=p.detect.predict.iou_thres,
    )
    side = read_sidecar(res["weights"])
    if models.kfold.is_file():
        cv = json.loads(models.kfold.read_text(encoding="utf-8"))
        if cv.get("training") == p.detect.kfold_training():
            side["kfold"] = {"k": cv["k"], "summary": cv["summary"]}
    side["params_file"] = p.source
    side.pop("format", None)
    tensors = read_tensors(res["weights"])
    write_tensors(models.weights, tensors, side)
    shutil.copyfile(res["metrics_csv"], models.metrics_csv)
    return {
        "weights": str(models.weights),
        "sidecar": str(sidecar_path(models.weights)),
        "epochs": len(res["history"]),
        "final_loss": res["history"][-1]["loss"],
        "n_images": res["n_train"],
    }


@flow(name="detector-ablation", persist_result=False)
def ablation_flow(
    data: list[Path],
    test: list[Path],
    configs: list[tuple[str, str]],
    out: Path,
    params: Params | None = None,
    cache_root: Path | None = None,
) -> dict[str, Any]:
    """Train each ``(variant, box_loss)`` on the same images with the same budget and seed
    (the rest of ``detect``), score each on ``test``: the paper's Tables 2 and 4.

    Writes ``out`` (JSON): the budget, one row per configuration (the
    :func:`damwatch.detect.evaluate.evaluation_doc` keys, parameters, training seconds)
    and each row's difference in mAP50 from the first.
    """
    import time

    import torch

    from damwatch.detect.evaluate import evaluate_weights
    from damwatch.detect.weights import load_model

    p = params or Params()
    cache = cache_root or DetectorModels(out.parent).cache
    test_set = read_dataset(test)
    n_train = len(read_dataset(data).items)
    rows = []
    for variant, box_loss in configs:
        training = p.detect.training() | {"variant": variant, "box_loss": box_loss}
        t0 = time.perf_counter()
        res = train_task(list(data), None, None, training, str(cache), nms_iou=p.detect.predict.iou_thres)
        _, scores = evaluate_weights(res["weights"], test_set.items, p.detect.predict)
        rows.append(
            {
                "variant": variant,
                "box_loss": box_loss,
                "parameters": sum(t.numel() for t in load_model(res["weights"]).parameters()),
                "seconds": round(time.perf_counter() - t0, 1),
                "final_loss": res["history"][-1]["loss"],
            }
            | scores
        )
    base = rows[0]["map50"] if rows else None
    for r in rows:
        r["map50_minus_first"] = r["map50"] - base if base is not None else None
    doc = {
        "training": p.detect.training(),
        "train_images": n_train,
        "test_images": len(test_set.items),
        "test_boxes": int(sum(len(i.boxes) for i in test_set.items)),
        "torch_threads": torch.get_num_threads(),
        "rows": rows,
    } | p.provenance()
    write_json_atomic(doc, out)
    return doc
