"""Benchmark: the shipped detector's sliced pass over real-size 4056 × 3040 twin frames —
torch and ONNX Runtime, every tile and only the fence zones' tiles — beside Ultralytics
YOLOv8n over the same tiles of the same frames, in one run.

Usage::

    python benchmarks/detect_frame_latency.py --flight /tmp/flights/case1-tiny-45-4056 \\
        [--weights data/models/detector.safetensors] [--frames 6] \\
        [--ultralytics-python /tmp/ultra/bin/python --ultralytics-weights ULTRA/weights/last.pt] \\
        [--out benchmarks/results/detect_frame_latency.json]

The flight is a twin at the camera's native width (``benchmarks/detect_flights.py`` writes
them). Its first ``--frames`` frames (by name) are each detected once per way after one
warm-up frame; the median seconds per frame is reported (reading the image included, as in
a flight). The zone tiles are those :func:`damwatch.detect.zones.frame_tiles_to_search`
keeps with the twin's true transform and its laser scan as the surface. Torch runs on
``--threads`` threads with the batch norms folded; ONNX Runtime on as many. The
200-frame figure is 200 × the mean seconds per frame of these frames: a flight's
detection time on this machine at that size.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from _common import machine, write_result

from damwatch.damconfig import load_dam_config
from damwatch.dataset import DamData
from damwatch.detect.data import load_image
from damwatch.detect.export import OnnxPredictor, export_onnx
from damwatch.detect.fuse import fold_batch_norms
from damwatch.detect.infer import predict_image
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.weights import load_model, model_hash, read_sidecar, resolve_weights
from damwatch.detect.zones import frame_tiles_to_search, zone_outlines
from damwatch.fence.zones import Fence
from damwatch.ingest.dji import read_dji_metadata
from damwatch.localise.surface import Surface
from damwatch.params import load_params
from damwatch.transform.io import read_transform


def time_frames(frames: list[Path], run: Any) -> list[float]:
    """Seconds per frame of ``run(path)`` after one warm-up call."""
    run(frames[0])
    out = []
    for path in frames:
        t0 = time.perf_counter()
        run(path)
        out.append(time.perf_counter() - t0)
    return out


def summary(seconds: list[float]) -> dict[str, Any]:
    """Median and mean seconds per frame, and the 200-frame flight at the mean."""
    mean = statistics.fmean(seconds)
    return {
        "median_s": round(statistics.median(seconds), 3),
        "mean_s": round(mean, 3),
        "flight_200_frames_s": round(200 * mean, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--flight", type=Path, required=True)
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--ultralytics-python", type=Path, default=None)
    ap.add_argument("--ultralytics-weights", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/detect_frame_latency.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    params = load_params(args.params)
    pp = params.detect.predict
    weights = resolve_weights(args.weights or pp.weights)
    side = read_sidecar(weights)
    imgsz = int(side["imgsz"])
    tile = pp.tile or imgsz
    twin = DamData(args.flight)
    epoch = twin.epoch(twin.epoch_ids()[0])
    frames = sorted(epoch.images().glob("*_W.JPG"))[: args.frames]
    cfg = load_dam_config(twin.dam_config)
    transform, _, _ = read_transform(twin.truth.transform)
    loc = params.localise
    surface = Surface.read(
        epoch.scan_ply, cell_m=loc.surface_cell_m, fill_distance_m=loc.surface_fill_distance_m
    )
    outlines = zone_outlines(Fence.from_zones(cfg.fence_zones).zones, surface)
    masks = {
        f.name: frame_tiles_to_search(
            f, read_dji_metadata(f), transform, outlines, tile=tile, overlap=pp.overlap,
            lever_arm_m=params.ingest.lever_arm_m, gnss_sigma_m=(loc.gnss_horizontal_m, loc.gnss_vertical_m),
        )
        for f in frames
    }  # fmt: skip
    torch_pred = ModelPredictor(
        fold_batch_norms(load_model(weights)), pp.conf_thres, pp.iou_thres, pp.max_det
    )
    onnx_path = Path(tempfile.mkdtemp(prefix="damwatch-onnx-")) / "detector.onnx"
    export_onnx(weights, onnx_path)
    onnx_pred = OnnxPredictor(onnx_path, pp.conf_thres, pp.iou_thres, pp.max_det, threads=args.threads)

    def runner(predictor: Any, zones: bool) -> Any:
        def run(path: Path) -> None:
            with torch.no_grad():
                search = masks[path.name] if zones else None
                predict_image(
                    load_image(path), predictor, imgsz=imgsz, sliced=True, tile=tile,
                    overlap_ratio=pp.overlap, full_frame=pp.full_frame, search=search,
                )  # fmt: skip

        return run

    ways: dict[str, Any] = {}
    for name, predictor, zones in (
        ("torch_all_tiles", torch_pred, False),
        ("torch_zone_tiles", torch_pred, True),
        ("onnxruntime_all_tiles", onnx_pred, False),
        ("onnxruntime_zone_tiles", onnx_pred, True),
    ):
        ways[name] = summary(time_frames(frames, runner(predictor, zones)))
        print(name, ways[name], flush=True)
    if args.ultralytics_python and args.ultralytics_weights:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "u.json"
            script = str(Path(__file__).with_name("ultralytics_flights.py"))
            cmd = [
                str(args.ultralytics_python),
                script,
                "latency",
                "--weights",
                str(args.ultralytics_weights),
            ]
            cmd += ["--tile", str(tile), "--overlap", str(pp.overlap), "--threads", str(args.threads)]
            subprocess.run([*cmd, "--out", str(out), "--images", *map(str, frames)], check=True)
            u = json.loads(out.read_text())
        ways["ultralytics_yolov8n_all_tiles"] = summary(u["seconds"])
        best = min(ways[k]["median_s"] for k in ("torch_all_tiles", "onnxruntime_all_tiles"))
        ways["ratio_ours_to_ultralytics_all_tiles"] = round(
            best / ways["ultralytics_yolov8n_all_tiles"]["median_s"], 3
        )
    known = [m for m in masks.values() if m is not None]
    doc = {
        "benchmark": "detect_frame_latency",
        "machine": machine(),
        "threads": args.threads,
        "load_average_end": os.getloadavg(),
        "flight": str(args.flight),
        "frames": [f.name for f in frames],
        "frame_px": [int(load_image(frames[0]).shape[2]), int(load_image(frames[0]).shape[1])],
        "tile": tile,
        "overlap": pp.overlap,
        "tiles_per_frame": len(known[0]) if known else None,
        "zone_tiles_per_frame": [sum(m) for m in known],
        "model": {"hash": model_hash(weights), "variant": side.get("variant"), "scale": side.get("scale")},
        "seconds_per_frame": ways,
    }
    write_result(doc, args.out)


if __name__ == "__main__":
    main()
