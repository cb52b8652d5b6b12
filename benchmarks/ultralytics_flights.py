"""Side-by-side only: Ultralytics YOLOv8 on the same twin flights and frames as damwatch.

Runs in a scratch venv that has Ultralytics (never a damwatch dependency)::

    python3.11 -m venv /tmp/ultra && /tmp/ultra/bin/pip install torch==2.14.1 torchvision==0.29.1 ultralytics
    /tmp/ultra/bin/python benchmarks/ultralytics_flights.py train --train data/detector/train \\
        --val data/detector/val --scratch /tmp/ultra-data --imgsz 320 --epochs 20 --batch 16 \\
        --project /tmp/ultra-runs --name yolov8n
    /tmp/ultra/bin/python benchmarks/ultralytics_flights.py predict \\
        --weights /tmp/ultra-runs/yolov8n/weights/last.pt --work /tmp/flights --out /tmp/ultra-labels
    /tmp/ultra/bin/python benchmarks/ultralytics_flights.py latency --weights … --tile 320 --out latency.json

``train``: ``yolov8n.yaml`` from scratch (no weights download) on the same images damwatch's
``detect train`` uses — every image of the ``--train`` dataset (all its splits), scored
after each epoch on the ``--val`` one — copied with their labels under ``--scratch`` (so
Ultralytics' label caches stay out of the DVC-tracked data), at the budget given
(``amp=False, plots=False``, CPU); ``--recipe damwatch`` (the default) trains with
damwatch's own optimiser settings, ``ultralytics`` with Ultralytics' defaults.
``predict``: each flight under ``--work`` (``*/epochs/*/rgb/*.JPG``) sliced into the
same tiles as damwatch's sliced pass (``tile``, ``overlap``; origins as
``damwatch.detect.sliced.tiles``), the tiles of a frame in batches, the detections merged
by class-agnostic NMS at IoU 0.5; YOLO label lines with scores in
``OUT/<flight>/labels/`` and the mean seconds per frame (reading included) in
``OUT/<flight>/timing.json``, for ``benchmarks/detect_flights.py --external``.
``latency``: the ``--images`` frames (reading included; else one random 4056 × 3040 frame
three times), sliced the same way, after a warm-up.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torchvision


def tile_origins(length: int, tile: int, overlap: int) -> list[int]:
    """As ``damwatch.detect.sliced.tile_origins``."""
    if length <= tile:
        return [0]
    origins = list(range(0, length - tile, tile - overlap))
    return [*origins, length - tile]


def sliced(model, frame: np.ndarray, tile: int, overlap_ratio: float, conf: float, batch: int) -> np.ndarray:
    """``(n, 5)`` boxes ``x0, y0, x1, y1, score`` in the pixels of a BGR frame."""
    h, w = frame.shape[:2]
    if h < tile or w < tile:
        pad = np.full((max(h, tile), max(w, tile), 3), 114, np.uint8)
        pad[:h, :w] = frame
        frame = pad
    ov = round(tile * overlap_ratio)
    origins = [
        (x, y) for y in tile_origins(frame.shape[0], tile, ov) for x in tile_origins(frame.shape[1], tile, ov)
    ]
    found = []
    for k in range(0, len(origins), batch):
        chunk = origins[k : k + batch]
        crops = [frame[y : y + tile, x : x + tile] for x, y in chunk]
        for (x, y), r in zip(chunk, model.predict(crops, imgsz=tile, conf=conf, verbose=False), strict=True):
            b = r.boxes
            if len(b):
                xyxy = b.xyxy.cpu().numpy() + np.array([x, y, x, y])
                found.append(np.column_stack([xyxy, b.conf.cpu().numpy()]))
    if not found:
        return np.zeros((0, 5))
    d = np.concatenate(found)
    keep = torchvision.ops.nms(torch.tensor(d[:, :4]), torch.tensor(d[:, 4]), 0.5).numpy()
    d = d[keep]
    d[:, [0, 2]] = d[:, [0, 2]].clip(0, w)
    d[:, [1, 3]] = d[:, [1, 3]].clip(0, h)
    return d


def path_is_random(paths: list[Path | None]) -> bool:
    """Whether the latency frame is the random one (then timed three times)."""
    return paths == [None]


def _scratch_dataset(train: Path, val: Path, scratch: Path) -> Path:
    """Copies of ``train`` (every split) and ``val`` as one Ultralytics dataset; its yaml."""
    import shutil

    splits = []
    for role, root in (("train", train), ("val", val)):
        for images in sorted((root / "images").iterdir()):
            dst = scratch / role / images.name
            for kind in ("images", "labels"):
                if (dst / kind).exists():
                    shutil.rmtree(dst / kind)
                src = root / kind / images.name
                if src.is_dir():
                    shutil.copytree(src, dst / kind, ignore=shutil.ignore_patterns("*.cache"))
            splits.append((role, f"{role}/{images.name}/images"))
    spec = scratch / "data.yaml"
    lines = [f"path: {scratch.resolve()}"]
    for role in ("train", "val"):
        lines.append(f"{role}: [{', '.join(p for r, p in splits if r == role)}]")
    spec.write_text("\n".join([*lines, "names:", "  0: person", "nc: 1", ""]))
    return spec


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--train", type=Path, required=True, help="a damwatch YOLO dataset (data.yaml)")
    t.add_argument("--val", type=Path, required=True, help="the validation dataset")
    t.add_argument("--scratch", type=Path, required=True, help="where the copies and data.yaml go")
    t.add_argument("--imgsz", type=int, default=320)
    t.add_argument("--epochs", type=int, default=30)
    t.add_argument("--batch", type=int, default=16)
    t.add_argument("--model", default="yolov8n.yaml")
    t.add_argument("--project", default="/tmp/ultra-runs")
    t.add_argument("--name", default="yolov8n")
    t.add_argument("--recipe", choices=["damwatch", "ultralytics"], default="damwatch")
    for name in ("predict", "latency"):
        p = sub.add_parser(name)
        p.add_argument("--weights", required=True)
        p.add_argument("--tile", type=int, default=320)
        p.add_argument("--overlap", type=float, default=0.2)
        p.add_argument("--conf", type=float, default=0.25)
        p.add_argument("--batch", type=int, default=8)
        p.add_argument("--out", type=Path, required=True)
        p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
        if name == "predict":
            p.add_argument("--work", type=Path, required=True)
        else:
            p.add_argument("--images", type=Path, nargs="*", default=[], help="frames (default: one random)")
    a = ap.parse_args()
    from ultralytics import YOLO

    if a.cmd == "train":
        data = _scratch_dataset(a.train, a.val, a.scratch)
        t0 = time.perf_counter()
        # --recipe damwatch: damwatch's own training recipe (params.yaml detect:): SGD at
        # lr0 0.01 decaying linearly to 1 %, one optimiser step per batch (nbs = batch),
        # one warm-up epoch, mosaic to the end; else Ultralytics' defaults
        same = (
            {"optimizer": "SGD", "lr0": 0.01, "lrf": 0.01, "momentum": 0.937, "weight_decay": 0.0005,
             "nbs": a.batch, "warmup_epochs": 1.0, "close_mosaic": 0, "seed": 0}
            if a.recipe == "damwatch" else {}
        )  # fmt: skip
        YOLO(a.model).train(
            data=str(data), imgsz=a.imgsz, epochs=a.epochs, batch=a.batch, pretrained=False, amp=False,
            plots=False, device="cpu", workers=0, project=a.project, name=a.name, exist_ok=True, **same,
        )  # fmt: skip
        print(f"trained in {time.perf_counter() - t0:.0f} s")
        return
    torch.set_num_threads(a.threads)
    model = YOLO(a.weights)
    if a.cmd == "latency":
        paths = a.images or [None]

        def frame_of(path: Path | None) -> np.ndarray:
            if path is None:
                return np.random.default_rng(0).integers(0, 256, (3040, 4056, 3), dtype=np.uint8)
            return cv2.imread(str(path))

        sliced(model, frame_of(paths[0]), a.tile, a.overlap, a.conf, a.batch)  # warm-up
        runs = []
        for path in paths * (3 if path_is_random(paths) else 1):
            t0 = time.perf_counter()
            sliced(model, frame_of(path), a.tile, a.overlap, a.conf, a.batch)
            runs.append(time.perf_counter() - t0)
        doc = {"seconds": runs, "median_s": statistics.median(runs), "tile": a.tile, "threads": a.threads}
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(doc, indent=2) + "\n")
        print(doc)
        return
    for flight in sorted(p for p in a.work.iterdir() if (p / "epochs").is_dir()):
        images = sorted(flight.glob("epochs/*/rgb/*.JPG"))
        labels = a.out / flight.name / "labels"
        labels.mkdir(parents=True, exist_ok=True)
        seconds = []
        for path in images:
            t0 = time.perf_counter()
            frame = cv2.imread(str(path))
            d = sliced(model, frame, a.tile, a.overlap, a.conf, a.batch)
            seconds.append(time.perf_counter() - t0)
            h, w = frame.shape[:2]
            cx, cy, bw, bh = (
                (d[:, 0] + d[:, 2]) / 2 / w,
                (d[:, 1] + d[:, 3]) / 2 / h,
                (d[:, 2] - d[:, 0]) / w,
                (d[:, 3] - d[:, 1]) / h,
            )
            lines = [
                f"0 {a:.6f} {b:.6f} {c:.6f} {e:.6f} {sc:.4f}"
                for a, b, c, e, sc in zip(cx, cy, bw, bh, d[:, 4], strict=True)
            ]
            (labels / f"{path.stem}.txt").write_text("".join(ln + "\n" for ln in lines))
        doc = {"seconds_per_frame": float(np.mean(seconds)), "frames": len(images), "threads": a.threads}
        (a.out / flight.name / "timing.json").write_text(json.dumps(doc, indent=2) + "\n")
        print(flight.name, doc, flush=True)


if __name__ == "__main__":
    main()
