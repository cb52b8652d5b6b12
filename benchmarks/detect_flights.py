"""Benchmark: the detector on twin flights that no training or test used — recall and
precision by person height, what its false detections sit on, time per frame.

Usage::

    python benchmarks/detect_flights.py --work /tmp/flights \\
        [--out benchmarks/results/detect_flights.json] [--flights case1:tiny:41 case1:tiny:45:4056 …] \\
        [--weights data/models/detector.safetensors] [--external ultralytics=/tmp/ultra-labels]

A flight is ``dam:profile:seed[:image_width]``: a one-epoch twin (``damwatch synth`` with
those values; ``image_width`` 4056 is the H20T wide camera's own resolution, where people
are as big as the real camera shows them). Each is written once under ``--work``. The
detector runs on every frame as the pipeline runs it (``detect.predict``: sliced at the
model's input size, torch on this machine's cores, one frame at a time); the wall time of
each frame's detection is measured, reading the image included.

Scored against the twin's truth (``truth/boxes.csv``: every person with at least a few
visible pixels in a frame), over every frame and apart for the wide frames and the zoom
shots (a twin written since the zoom shots were added has one of each person):

* recall at IoU ≥ 0.5 and at "a detection's centre lies in the box" (2 px margin), by box
  height (< 8, 8–16, 16–32, ≥ 32 px) and for everybody;
* precision: the share of detections matched to a person at IoU ≥ 0.5, and the share whose
  centre lies in a person's box;
* the detections matched to nobody, by what they cover (:func:`damwatch.detect.boards.covering`):
  a GCP board's centre (where the twin's camera sees it, as the registration stage finds
  it), a distractor's (post, bush, boulder), or neither.

``--external NAME=ROOT`` scores another detector's label files too (YOLO lines with a
score, ``ROOT/<flight>/labels/<stem>.txt``, and its per-frame seconds in
``ROOT/<flight>/timing.json``): e.g. Ultralytics, run in its own venv by
``benchmarks/ultralytics_flights.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from _common import machine, write_result

from damwatch.camera import Pose, project
from damwatch.dataset import DamData
from damwatch.detect.backend import load_detector
from damwatch.detect.boards import covering
from damwatch.detect.data import load_image
from damwatch.detect.infer import predict_image
from damwatch.detect.output import write_yolo_predictions
from damwatch.detect.score import HEIGHT_BANDS_PX, match_flight, recall_by_size
from damwatch.detect.weights import model_hash, read_sidecar, resolve_weights
from damwatch.localise.detections import read_yolo_labels
from damwatch.params import Params, load_params
from damwatch.synth.twin import build_world, gcp_observations, plan_epoch, write_twin

DEFAULT_FLIGHTS = [
    "case1:tiny:41",
    "case1:tiny:42",
    "case2:tiny:43",
    "case2:tiny:44",
    "case1:tiny:45:4056",
]
"""Seeds no test, demo or training set uses; the last at the camera's native width."""


def flight_params(params: Params, spec: str) -> Any:
    """``dam:profile:seed[:image_width]`` → the twin's ``synth`` section (one epoch)."""
    dam, profile, seed, *width = spec.split(":")
    return params.synth.model_copy(
        update={
            "dam": dam,
            "profile": profile,
            "seed": int(seed),
            "epochs": 1,
            "image_width": int(width[0]) if width else None,
        }
    )


def look_alikes(synth: Any) -> dict[str, dict[str, np.ndarray]]:
    """Per frame name (wide and zoom), the pixels of the GCP boards' centres the camera sees
    and of the distractors' centres in the frame, from the twin's own poses (``(m, 2)`` each)."""
    world = build_world(synth)
    content = plan_epoch(world, 0)
    centres = np.array([o.centre_m for o in content.distractors]).reshape(-1, 3)
    out = {}
    for cap in content.captures:
        zoom = cap.kind == "zoom"
        cam = world.profile.camera_for(cap)
        pose = Pose.from_gimbal(cap.center_m, cap.azimuth_deg, cap.pitch_deg, cap.roll_deg)
        boards = np.array([(u, v) for _, u, v in gcp_observations(content.scene, cam, pose, world.markers)])
        uv, _, front = (
            project(cam, pose, centres) if len(centres) else (np.zeros((0, 2)), None, np.zeros(0, bool))
        )
        inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
        out[f"{cap.name}_{'Z' if zoom else 'W'}.JPG"] = {
            "boards": boards.reshape(-1, 2),
            "distractors": uv[inside].reshape(-1, 2),
        }
    return out


def detect_flight(images: list[Path], labels: Path, weights: Path, params: Params) -> list[float]:
    """Run the detector on every frame as ``detect.predict`` says; write the label files;
    the seconds each frame took (reading included)."""
    pp = params.detect.predict
    detector = load_detector(weights, pp, threads=torch.get_num_threads())
    imgsz, predictor = detector.imgsz, detector.predictor
    labels.mkdir(parents=True, exist_ok=True)
    seconds = []
    for path in images:
        t0 = time.perf_counter()
        frame = load_image(path)
        with torch.no_grad():
            dets = predict_image(
                frame,
                predictor,
                imgsz=imgsz,
                sliced=pp.sliced,
                tile=pp.tile or imgsz,
                overlap_ratio=pp.overlap,
                full_frame=pp.full_frame,
                min_score=pp.min_score,
            )
        seconds.append(time.perf_counter() - t0)
        write_yolo_predictions(labels / f"{path.stem}.txt", dets, frame.shape[2], frame.shape[1])
    return seconds


def _false_kind(box: np.ndarray, alike: dict[str, np.ndarray], people: np.ndarray) -> str:
    """What a detection matched to nobody covers, the first of: a GCP board's centre, a
    distractor's, a person (its centre in a true box, 2 px margin: a box too loose or a
    second box on one person), the ground beside a person (its centre within one
    person-height of a true box), or ``elsewhere``."""
    one = box.reshape(1, 4)
    if covering(one, alike["boards"]).any():
        return "gcp_boards"
    if covering(one, alike["distractors"]).any():
        return "distractors"
    centre = ((box[:2] + box[2:]) / 2).reshape(1, 2)
    if len(people) and covering(people, centre).any():
        return "on_a_person"
    if len(people):
        gap = np.maximum(np.maximum(people[:, :2] - centre, centre - people[:, 2:]), 0.0)
        if (np.hypot(gap[:, 0], gap[:, 1]) <= people[:, 3] - people[:, 1]).any():
            return "beside_a_person"
    return "elsewhere"


def score_flight(
    labels: Path,
    truth: pd.DataFrame,
    sizes: dict[str, tuple[int, int]],
    alike: dict[str, dict[str, np.ndarray]],
) -> dict[str, Any]:
    """Recall, precision and the false detections of one flight's label files."""
    m = match_flight(labels, truth, sizes)
    on = {"gcp_boards": 0, "distractors": 0, "on_a_person": 0, "beside_a_person": 0, "elsewhere": 0}
    centre_in_person = 0
    unmatched: list[dict[str, Any]] = []
    by_image = dict(tuple(truth.groupby("image"))) if len(truth) else {}
    for image, (w, h) in sizes.items():
        path = labels / f"{Path(image).stem}.txt"
        dets = read_yolo_labels(path, w, h) if path.is_file() else []
        if not dets:
            continue
        boxes = np.array([d.box_px for d in dets], dtype=float)
        centres = (boxes[:, :2] + boxes[:, 2:]) / 2
        gt = by_image.get(image)
        if gt is not None:
            people = gt[["x_min", "y_min", "x_max", "y_max"]].to_numpy(float)
            centre_in_person += int(covering(people, centres).any(axis=0).sum())
        free = np.array([f"{image}#{k + 1}" not in m.owner for k in range(len(dets))])
        if not free.any():
            continue
        a = alike.get(image, {"boards": np.zeros((0, 2)), "distractors": np.zeros((0, 2))})
        people = (
            gt[["x_min", "y_min", "x_max", "y_max"]].to_numpy(float) if gt is not None else np.zeros((0, 4))
        )
        kind = np.array([_false_kind(b, a, people) for b in boxes[free]])
        for k in on:
            on[k] += int((kind == k).sum())
        for b, k, d in zip(boxes[free], kind, np.array(dets, dtype=object)[free], strict=True):
            unmatched.append({"image": image, "box_px": [round(float(v), 1) for v in b], "on": str(k),
                              "score": None if d.score is None else round(float(d.score), 3)})  # fmt: skip
    n, b = m.detections, m.boxes
    tall = b[b["height_px"] >= 8]
    return {
        "true_boxes": len(b),
        "detections": n,
        "recall_iou50": float(b["found"].mean()) if len(b) else None,
        "recall_centre": float(b["centre_hit"].mean()) if len(b) else None,
        "recall_iou50_from_8px": float(tall["found"].mean()) if len(tall) else None,
        "recall_centre_from_8px": float(tall["centre_hit"].mean()) if len(tall) else None,
        "precision_iou50": len(m.owner) / n if n else None,
        "precision_centre": centre_in_person / n if n else None,
        "by_height": recall_by_size(b, HEIGHT_BANDS_PX, "height_px"),
        "false_detections_on": on,
        "false_detections": unmatched,
        "gcp_board_sightings": int(sum(len(alike[n]["boards"]) for n in sizes if n in alike)),
    }


def by_camera(
    labels: Path,
    truth: pd.DataFrame,
    sizes: dict[str, tuple[int, int]],
    alike: dict[str, dict[str, np.ndarray]],
    camera: dict[str, str],
    seconds: dict[str, float] | None,
) -> dict[str, Any]:
    """:func:`score_flight` over every frame, and for the wide and the zoom frames apart
    (with the seconds a frame, where known)."""
    out = score_flight(labels, truth, sizes, alike)
    for cam in sorted(set(camera.values())):
        mine = {n: wh for n, wh in sizes.items() if camera[n] == cam}
        part = score_flight(labels, truth[truth["image"].isin(mine)], mine, alike)
        if seconds is not None:
            part["seconds_per_frame"] = float(np.mean([seconds[n] for n in mine]))
        out[cam] = part
    if seconds is not None:
        out |= {
            "seconds_per_frame": float(np.mean(list(seconds.values()))),
            "seconds_max": max(seconds.values()),
        }
    return out


def false_detection_sheet(rows: list[dict[str, Any]], images: Path, stem: Path, most: int = 40) -> None:
    """A figure of the false detections' surroundings (three box sizes around each, the box
    drawn), titled with what they cover and their score; ``stem.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = rows[:most]
    if not shown:
        return
    cols = 8
    fig, axes = plt.subplots(-(-len(shown) // cols), cols, figsize=(2 * cols, 2.2 * -(-len(shown) // cols)))
    for ax in np.ravel(axes):
        ax.axis("off")
    for ax, r in zip(np.ravel(axes), shown, strict=False):
        frame = load_image(images / r["image"]).permute(1, 2, 0).numpy()
        x0, y0, x1, y1 = r["box_px"]
        half = 1.5 * max(x1 - x0, y1 - y0, 8.0)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        u0, v0 = int(max(cx - half, 0)), int(max(cy - half, 0))
        crop = frame[v0 : int(cy + half), u0 : int(cx + half)]
        ax.imshow(crop if crop.dtype == np.uint8 else np.clip(crop, 0, 1))
        ax.add_patch(plt.Rectangle((x0 - u0, y0 - v0), x1 - x0, y1 - y0, fill=False, ec="red", lw=1))
        ax.set_title(f"{r['image'][:8]} {r['on'].replace('_', ' ')} {r['score']}", fontsize=7)
    fig.tight_layout()
    stem.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(stem.with_suffix(".png"), dpi=110)
    plt.close(fig)


def main() -> None:
    from damwatch.ingest.cameras import read_cameras

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/detect_flights.json"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--flights", nargs="+", default=DEFAULT_FLIGHTS)
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--external", action="append", default=[], help="NAME=ROOT of another detector's labels")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--reuse-labels", action="store_true", help="score the label files of an earlier run")
    ap.add_argument("--sheet", type=Path, default=None, help="base path of a figure of the false detections")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    params = load_params(args.params)
    weights = resolve_weights(args.weights or params.detect.predict.weights)
    external = dict(e.split("=", 1) for e in args.external)
    flights = []
    for spec in args.flights:
        synth = flight_params(params, spec)
        twin = DamData(args.work / spec.replace(":", "-"))
        if not twin.truth.synth.is_file():
            write_twin(twin.path, synth)
        epoch = twin.epoch(twin.epoch_ids()[0])
        records = read_cameras(epoch.images()).records
        images = sorted(r.path for r in records)
        sizes = {r.path.name: (r.meta.width or 0, r.meta.height or 0) for r in records}
        truth = pd.read_csv(twin.truth.boxes)
        truth = truth[truth["epoch"] == epoch.id]
        alike = look_alikes(synth)
        labels = twin.path / "damwatch-labels"
        seconds = (
            None
            if args.reuse_labels and labels.is_dir()
            else dict(
                zip((p.name for p in images), detect_flight(images, labels, weights, params), strict=True)
            )
        )
        camera = {r.path.name: "zoom" if r.meta.image_source == "ZoomCamera" else "wide" for r in records}
        row: dict[str, Any] = {
            "flight": spec,
            "frames": {c: sum(v == c for v in camera.values()) for c in ("wide", "zoom")},
            "frame_px": {camera[n]: list(wh) for n, wh in sizes.items()},
            "people_visible": int(truth["id"].nunique()),
            "damwatch": by_camera(labels, truth, sizes, alike, camera, seconds),
        }
        for name, root in external.items():
            folder = Path(root) / spec.replace(":", "-")
            if not (folder / "labels").is_dir():
                print(f"{spec}: no {name} labels in {folder}", flush=True)
                continue
            timing = (
                json.loads((folder / "timing.json").read_text()) if (folder / "timing.json").is_file() else {}
            )
            row[name] = by_camera(folder / "labels", truth, sizes, alike, camera, None) | {
                "seconds_per_frame": timing.get("seconds_per_frame")
            }
        false = row["damwatch"].pop("false_detections")  # drawn, not listed
        for part in (row["damwatch"], *(row[name] for name in external if name in row)):
            part.pop("false_detections", None)
            for cam in ("wide", "zoom"):
                part.get(cam, {}).pop("false_detections", None)
        flights.append(row)
        if args.sheet is not None:
            rows = [r for r in false if r["on"] != "on_a_person"]
            false_detection_sheet(
                rows, epoch.images(), args.sheet.with_name(f"{args.sheet.stem}_{twin.path.name}")
            )
        for cam in ("wide", "zoom"):
            if cam in row["damwatch"]:
                ours = row["damwatch"][cam]
                rate = (
                    f"{ours['seconds_per_frame']:.2f} s/frame"
                    if "seconds_per_frame" in ours
                    else "labels reused"
                )
                print(
                    spec,
                    cam,
                    f"{row['frames'][cam]} frames: recall {ours['recall_iou50']}, precision "
                    f"{ours['precision_iou50']}, false on {ours['false_detections_on']}, {rate}",
                    flush=True,
                )
    side = read_sidecar(weights)
    doc = {
        "benchmark": "detect_flights",
        "machine": machine(),
        "torch_threads": args.threads,
        "load_average_end": os.getloadavg(),
        "model": {
            "weights": str(args.weights or params.detect.predict.weights),
            "hash": model_hash(weights),
            "variant": side.get("variant"),
            "scale": side.get("scale"),
            "imgsz": side.get("imgsz"),
        },
        "predict": params.detect.predict.model_dump(mode="json"),
        "height_bands_px": {k: list(v) for k, v in HEIGHT_BANDS_PX.items()},
        "flights": flights,
    }
    write_result(doc, args.out, default=str)


if __name__ == "__main__":
    main()
