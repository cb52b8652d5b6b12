"""The pedestrian detector: ``damwatch detect …`` (data, K-fold, training, scoring, detection, export)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from cli.common import (
    ParamsOpt,
    VerboseOpt,
    WeightsOpt,
    app,
    long_run,
    read_params,
    weights_file,
    with_options,
)
from damwatch.errors import DamwatchError

detect_app = typer.Typer(
    help="The pedestrian detector: data, K-fold, training, scoring, detection, export.",
    no_args_is_help=True,
)
app.add_typer(detect_app, name="detect")

DataOpt = Annotated[
    list[Path],
    typer.Option(
        "--data",
        help="Dataset: a YOLO folder (data.yaml), a COCO JSON (or a folder with annotations/*.json) "
        "or a VisDrone-DET folder; repeat to combine.",
    ),
]
SlicedOpt = Annotated[
    bool | None,
    typer.Option("--sliced/--whole", help="Tiles of the model's input size, or the whole image letterboxed."),
]


def _existing(paths: list[Path], what: str) -> list[Path]:
    for path in paths:
        if not path.exists():
            raise DamwatchError(f"{path}: no such file or folder ({what})")
    return paths


@detect_app.command("data")
def detect_data(
    out: Annotated[Path, typer.Option("--out", help="Folder: OUT/train, OUT/val and OUT/test.")],
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Render the twin's detector dataset: training images, and validation and test sets from other seeds."""
    from damwatch.synth.detector import write_detector_dataset

    params = read_params(params_file)
    d, size = params.detect.data, params.detect.imgsz
    with long_run(None, verbose, prefect=False):
        made = {
            name: write_detector_dataset(
                out / name, n_images=n, imgsz=size, seed=seed, dam=d.dam, val_fraction=vf
            )
            for name, n, seed, vf in (
                ("train", d.images, d.seed, 0.2),
                ("val", d.val_images, d.val_seed, 0.0),
                ("test", d.test_images, d.test_seed, 0.0),
            )
        }
    for name, s in made.items():
        typer.echo(
            f"{name}: {s['n_images']} images of {size} px, {s['people_labelled']} people, "
            f"{s['seconds_total']:.0f} s → {out / name}"
        )


@detect_app.command("kfold")
def detect_kfold(
    data: DataOpt,
    out: Annotated[Path, typer.Option("--out", help="Models folder (OUT/kfold/ is written).")],
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """K-fold cross-validation: folds grouped by scene, one model per fold, mean ± std."""
    from damwatch.dataset import DetectorModels
    from flows.detect import kfold_flow

    params = read_params(params_file)
    models = DetectorModels(out)
    with long_run(models.log, verbose):
        res = kfold_flow(_existing(data, "--data"), out, params)
    for row in res["folds"]:
        typer.echo(
            f"fold {row['fold']}: {row['n_train']} train / {row['n_validate']} validate images, "
            f"mAP50 {row['map50']:.3f}, F1 {row['f1']:.3f}"
        )
    s = res["summary"]
    typer.echo(
        "mean ± std: "
        + ", ".join(
            f"{k} {s[k]['mean']:.3f} ± {s[k]['std'] or 0:.3f}"
            for k in ("map50", "map50_95", "f1")
            if s[k]["n"]
        )
    )
    typer.echo(f"→ {models.kfold}; full log → {models.log}")


@detect_app.command("train")
def detect_train(
    data: DataOpt,
    out: Annotated[
        Path, typer.Option("--out", help="Models folder: OUT/detector.safetensors and its record.")
    ],
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
    val: Annotated[
        list[Path] | None,
        typer.Option(
            "--val", help="Dataset scored after every epoch (the validation curve); repeat to combine."
        ),
    ] = None,
) -> None:
    """Train the detector (detect.variant, scale, box_loss, imgsz, epochs …) on every image.

    A killed run, started again, resumes from its last finished epoch to the same weights.
    """
    from damwatch.dataset import DetectorModels
    from flows.detect import train_flow

    params = read_params(params_file)
    models = DetectorModels(out)
    with long_run(models.log, verbose):
        res = train_flow(_existing(data, "--data"), out, params, val=_existing(val or [], "--val") or None)
    typer.echo(
        f"{params.detect.variant}-{params.detect.scale} ({params.detect.box_loss}) on "
        f"{res['n_images']} images, {res['epochs']} epochs, final loss {res['final_loss']:.3f} "
        f"→ {res['weights']}"
    )


@detect_app.command("evaluate")
def detect_evaluate(
    data: DataOpt,
    out: Annotated[
        Path, typer.Option("--out", help="Scores (JSON); the PR curve beside it (OUT_pr.png/.svg).")
    ],
    weights: WeightsOpt = None,
    split: Annotated[
        str | None, typer.Option("--split", help="A YOLO dataset's split (default: all).")
    ] = None,
    sliced: SlicedOpt = False,
    params_file: ParamsOpt = None,
) -> None:
    """Score a model on labelled images: P, R, F1, mAP50, mAP50-95, AP by person size."""
    from damwatch.atomic import write_json_atomic
    from damwatch.detect.evaluate import evaluate_weights, plot_pr_curve
    from damwatch.detect.sources import read_dataset

    params = read_params(params_file)
    path = weights_file(weights, params)
    dataset = read_dataset(_existing(data, "--data"), split=split)
    with long_run(None, False, prefect=False):
        ev, scores = evaluate_weights(path, dataset.items, params.detect.predict, sliced=bool(sliced))
    for f, reason in [*dataset.skipped, *ev.skipped.items()]:
        typer.echo(f"skipped: {f}: {reason}", err=True)
    doc = scores | {
        "weights": str(weights or params.detect.predict.weights),
        "data": [str(d) for d in data],
        "skipped": len(dataset.skipped) + len(ev.skipped),
    }
    write_json_atomic(doc, out)
    stem = out.with_name(out.stem + "_pr")
    plot_pr_curve(
        ev.result,
        stem,
        title=f"{doc['variant']}-{doc['scale']} on {', '.join(d.name for d in data)}",
    )
    r = ev.result
    typer.echo(
        f"{r.n_images} images, {r.n_boxes} people: P {r.precision:.3f} R {r.recall:.3f} F1 {r.f1:.3f} "
        f"(score ≥ {r.conf_threshold:.2f}), mAP50 {r.map50:.3f}, mAP50-95 {r.map50_95:.3f}; "
        f"AP50 tiny {r.ap50_tiny:.3f} small {r.ap50_small:.3f} large {r.ap50_large:.3f} → {out}"
    )


@detect_app.command("predict")
def detect_predict(
    images: Annotated[Path, typer.Option("--images", help="Folder of images.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: OUT/labels/, OUT/detections.parquet.")],
    weights: WeightsOpt = None,
    sliced: SlicedOpt = None,
    params_file: ParamsOpt = None,
) -> None:
    """Detect people in a folder of images: YOLO labels with scores and a parquet table."""
    import time

    from damwatch.dataset import DetectOutputs
    from damwatch.detect.backend import load_detector
    from damwatch.detect.infer import predict_folder
    from damwatch.detect.outputs import save_detections, save_summary
    from damwatch.detect.summary import DetectSummary
    from damwatch.detect.weights import model_hash

    if not images.is_dir():
        raise DamwatchError(f"{images}: no such folder (--images)")
    params = read_params(params_file)
    p = params.detect.predict
    p = with_options(p, sliced=sliced)
    path = weights_file(weights, params)
    detector = load_detector(path, p, threads=os.cpu_count() or 1)
    imgsz = detector.imgsz
    outputs = DetectOutputs(out)
    t0 = time.perf_counter()
    with long_run(None, False, prefect=False):
        done = predict_folder(
            images,
            outputs.labels,
            detector.predictor,
            imgsz=imgsz,
            sliced=p.sliced,
            tile=p.tile or imgsz,
            overlap_ratio=p.overlap,
            full_frame=p.full_frame,
            min_score=p.min_score,
        )
    seconds = time.perf_counter() - t0
    model = model_hash(path)
    rows = save_detections(outputs, done.detections, done.sizes, path, model)
    summary = DetectSummary.of_pass(
        images=len(done.detections), skipped=done.skipped, seconds=seconds, weights=str(path),
        model=model, detections=len(rows), labels=str(outputs.labels),
        settings=p.model_dump(mode="json"), provenance=params.provenance(),
    )  # fmt: skip
    save_summary(outputs, summary)
    for line in summary.warnings():
        typer.echo(line, err=True)
    typer.echo(
        f"{summary.detections} detections in {summary.images} images "
        f"({'sliced' if p.sliced else 'whole'}, {summary.seconds_per_image:.2f} s an image) → {out}"
    )
    if not done.detections and done.skipped:
        raise DamwatchError(f"{images}: no image could be read")


@detect_app.command("ablate")
def detect_ablate(
    data: DataOpt,
    test: Annotated[
        list[Path], typer.Option("--test", help="Test set (formats as --data); repeat to combine.")
    ],
    out: Annotated[Path, typer.Option("--out", help="The comparison (JSON).")],
    config: Annotated[
        list[str] | None,
        typer.Option(
            "--config",
            help="VARIANT:BOX_LOSS to train (repeatable; default the paper's four: "
            "yolov8:ciou yolov8-p2:ciou dam:ciou dam:wiou3).",
        ),
    ] = None,
    params_file: ParamsOpt = None,
    verbose: VerboseOpt = False,
) -> None:
    """Train chosen variants on the same data and budget; score them on one test set (Tables 2/4)."""
    from flows.detect import ablation_flow

    chosen = config or ["yolov8:ciou", "yolov8-p2:ciou", "dam:ciou", "dam:wiou3"]
    configs = []
    for c in chosen:
        variant, _, loss = c.partition(":")
        if variant not in ("yolov8", "yolov8-p2", "dam") or loss not in ("ciou", "wiou3"):
            raise typer.BadParameter(
                f"{c!r}: VARIANT:BOX_LOSS, VARIANT yolov8|yolov8-p2|dam, BOX_LOSS ciou|wiou3",
                param_hint="--config",
            )
        configs.append((variant, loss))
    params = read_params(params_file)
    with long_run(out.with_suffix(".log"), verbose):
        doc = ablation_flow(_existing(data, "--data"), _existing(test, "--test"), configs, out, params)
    for r in doc["rows"]:
        typer.echo(
            f"{r['variant']:<10} {r['box_loss']:<6} mAP50 {r['map50']:.3f} ({r['map50_minus_first']:+.3f}) "
            f"mAP50-95 {r['map50_95']:.3f} F1 {r['f1']:.3f} AP50 tiny {r['ap50_tiny'] or 0:.3f} "
            f"small {r['ap50_small'] or 0:.3f}, {r['seconds']:.0f} s"
        )
    typer.echo(f"→ {out}")


@detect_app.command("export")
def detect_export(
    out: Annotated[Path, typer.Option("--out", help="ONNX file to write (its JSON sidecar beside it).")],
    weights: WeightsOpt = None,
    params_file: ParamsOpt = None,
) -> None:
    """Export a model to ONNX (raw predictions before NMS) and check it against torch."""
    from damwatch.detect.export import export_onnx

    params = read_params(params_file)
    res = export_onnx(weights_file(weights, params), out)
    typer.echo(f"{res.onnx} (max |onnxruntime − torch| {res.max_abs_diff:.2e})")
