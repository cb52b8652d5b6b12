"""Flows ``detect`` (people in a flight's images), ``detector-kfold`` (cross-validation),
``detector-train`` (the model to use) and ``detector-ablation`` (variants compared).

detect: a flight's images → ``detect`` task (cached by content: the images, the weights,
the settings) → :class:`damwatch.dataset.DetectOutputs` (``detect.json``,
``detections.parquet``) and the ``detections`` table; the YOLO label files it returns are
what ``localise`` locates.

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
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import flow

from damwatch import store
from damwatch.atomic import write_json_atomic
from damwatch.dataset import DetectorModels, DetectOutputs
from damwatch.detect.data import assign_folds, write_folds
from damwatch.detect.kfold import fold_indices, image_keys, summarise_folds
from damwatch.detect.sources import read_dataset
from damwatch.detect.weights import read_sidecar, read_tensors, resolve_weights, sidecar_path, write_tensors
from damwatch.params import Params
from tasks.detect import detect_task, train_task

__all__ = ["ablation_flow", "detect_flow", "kfold_flow", "train_flow"]


@flow(name="detect", persist_result=False)
def detect_flow(
    images: Path,
    out: Path,
    params: Params | None = None,
    *,
    dam: str,
    epoch: str,
    tables: Path | None = None,
    cache_root: Path | None = None,
    weights: Path | None = None,
) -> dict[str, Any]:
    """Detect people in every image of ``images``; record them in ``out`` and the tables.

    Parameters
    ----------
    weights
        The model (default ``detect.predict.weights``: the shipped one).
    tables
        Parquet tables root (``out/tables`` by default); the rows go to ``detections``
        under ``dam`` and ``epoch``, producer the model's hash.

    Returns
    -------
    dict
        ``labels`` (the YOLO files with scores, for ``localise``), ``detections`` (count),
        ``images``, ``skipped`` (image → reason), ``model``, ``seconds_per_image``.
    """
    p = params or Params()
    outputs = DetectOutputs(out)
    path = resolve_weights(weights if weights is not None else p.detect.predict.weights)
    cache = cache_root or out / ".cache"
    res = detect_task(images, path, p.detect.predict, str(cache))
    rows = pd.read_parquet(res["detections"])
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(res["detections"], outputs.detections)
    store.append(
        tables or out / "tables", "detections", rows, dam=dam, epoch=epoch, crs="", frame="image",
        producer=res["model"],
    )  # fmt: skip
    details = json.loads(Path(res["details"]).read_text(encoding="utf-8"))
    summary = {
        "damwatch_detect": 1,
        "epoch": epoch,
        "weights": str(path),
        "model": res["model"],
        "images": res["images_done"],
        "detections": res["n_detections"],
        "skipped": res["skipped"],
        "seconds_per_image": details["seconds_per_image"],
        "labels": res["labels"],
    } | p.provenance()
    write_json_atomic(summary, outputs.summary)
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
    cache = cache_root or out / ".cache"
    dataset = read_dataset(data)
    keys = image_keys([i.image for i in dataset.items], data)
    k, seed = p.detect.kfold.k, p.detect.kfold.seed
    folds = assign_folds(dataset.groups, k, seed)
    write_folds(models.folds, keys, dataset.groups, folds, k, seed)
    fold_indices(folds, k)  # every fold has images
    rows = []
    for fold in range(k):
        res = train_task(list(data), models.folds, fold, p.detect.training(), str(cache))
        rows.append(
            {"fold": fold, "n_train": res["n_train"], "n_validate": res["n_validate"]} | res["validation"]
        )
    summary = {
        "k": k,
        "seed": seed,
        "images": len(dataset.items),
        "groups": len(set(dataset.groups)),
        "skipped": [{"file": str(f), "reason": r} for f, r in dataset.skipped],
        "training": p.detect.training(),
        "folds": rows,
        "summary": summarise_folds(rows),
    } | p.provenance()
    write_json_atomic(summary, models.kfold)
    return summary


@flow(name="detector-train", persist_result=False)
def train_flow(
    data: list[Path], out: Path, params: Params | None = None, cache_root: Path | None = None
) -> dict[str, Any]:
    """Train the model to use on every image of ``data``; copy it into ``out``.

    The sidecar gains ``kfold`` (the cross-validation's mean ± std, when
    ``out/kfold/kfold.json`` was made from the same training values) and the params
    file's name.
    """
    p = params or Params()
    models = DetectorModels(out)
    cache = cache_root or out / ".cache"
    res = train_task(list(data), None, None, p.detect.training(), str(cache))
    side = read_sidecar(res["weights"])
    if models.kfold.is_file():
        cv = json.loads(models.kfold.read_text(encoding="utf-8"))
        if cv.get("training") == p.detect.training():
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

    from damwatch.detect.evaluate import evaluate_images, evaluation_doc
    from damwatch.detect.predict import ModelPredictor
    from damwatch.detect.weights import load_model
    from tasks.detect import EVAL_CONF

    p = params or Params()
    cache = cache_root or out.parent / ".cache"
    test_set = read_dataset(test)
    rows = []
    for variant, box_loss in configs:
        training = p.detect.training() | {"variant": variant, "box_loss": box_loss}
        t0 = time.perf_counter()
        res = train_task(list(data), None, None, training, str(cache))
        model = load_model(res["weights"])
        ev = evaluate_images(
            ModelPredictor(model, EVAL_CONF, p.detect.predict.iou_thres), test_set.items, imgsz=p.detect.imgsz
        )
        rows.append(
            {
                "variant": variant,
                "box_loss": box_loss,
                "parameters": sum(t.numel() for t in model.parameters()),
                "seconds": round(time.perf_counter() - t0, 1),
                "final_loss": res["history"][-1]["loss"],
            }
            | evaluation_doc(ev.result)
        )
    base = rows[0]["map50"] if rows else None
    for r in rows:
        r["map50_minus_first"] = r["map50"] - base if base is not None else None
    doc = {
        "training": p.detect.training(),
        "train_images": len(read_dataset(data).items),
        "test_images": len(test_set.items),
        "test_boxes": int(sum(len(i.boxes) for i in test_set.items)),
        "torch_threads": torch.get_num_threads(),
        "rows": rows,
    } | p.provenance()
    write_json_atomic(doc, out)
    return doc
