"""Benchmark: the detector in torch against its ONNX export in ONNX Runtime, CPU, 960×960.

Usage::

    python benchmarks/detect_onnx.py --out benchmarks/results/detect_onnx.json \
        [--models yolov8:n yolov8-p2:n dam:n yolov8:s dam:s] [--threads 1 2] [--repeats 5]

Per model: export at 960 px (:func:`damwatch.detect.export.export_onnx`, its time and file
size), then the wall time of one 960 × 960 image's raw prediction (forward and decoding,
before NMS, which is the same torch code behind both) in torch (``model.predict``) and in
ONNX Runtime's CPU provider (``OnnxPredictor.raw``), at each thread count (torch's intra-op
threads; ONNX Runtime's intra-op threads, one inter-op), median of ``repeats`` after a
warm-up, and the largest ``|onnxruntime − torch|`` over those images. The weights are
random (seed 0) but redrawn at trained-like scales, as in the tests, so that the outputs
vary and the difference means something (speed does not depend on them). The load
average is recorded at the start and the end: the machine is shared, so times are upper
bounds.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import onnxruntime as ort
import torch
from _common import machine, write_result

from damwatch.detect.export import OnnxPredictor, export_onnx
from damwatch.detect.model import DetectionModel, build_model
from damwatch.detect.weights import state_tensors, write_tensors

IMGSZ = 960


def _trained_like(model: DetectionModel, seed: int) -> DetectionModel:
    """Every float tensor but DFL's bins redrawn: He-scaled weights, batch-norm statistics
    and GRN off their identity start, small biases (a fresh model's outputs sit at its bias)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in model.state_dict().items():
            leaf = name.rsplit(".", 1)[-1]
            if not t.is_floating_point() or ".dfl." in name or leaf == "stride":
                continue
            if leaf == "running_var":
                t.copy_(torch.rand(t.shape, generator=gen) * 1.5 + 0.5)
            elif leaf in ("running_mean", "beta", "gamma", "bias"):
                t.copy_(torch.randn(t.shape, generator=gen) * 0.1)
            elif t.ndim >= 2:
                fan_in = t[0, 0].numel() if t.ndim == 5 else t[0].numel()
                t.copy_(torch.randn(t.shape, generator=gen) * math.sqrt(2 / fan_in))
            else:
                t.copy_(torch.rand(t.shape, generator=gen) + 0.5)
    return model.eval()


def _median_s(fn: Any, x: torch.Tensor, repeats: int) -> float:
    """Median wall time of ``fn(x)``, seconds, after a warm-up call."""
    fn(x)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(x)
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times), 4)


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON file to write")
    parser.add_argument(
        "--models", nargs="+", default=["yolov8:n", "yolov8-p2:n", "dam:n", "yolov8:s", "dam:s"]
    )
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    load_start = os.getloadavg()
    image = torch.rand(1, 3, IMGSZ, IMGSZ, generator=torch.Generator().manual_seed(1))
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="damwatch-onnx-bench-") as tmp:
        for spec in args.models:
            variant, scale = spec.split(":")
            torch.set_num_threads(max(args.threads))
            model = _trained_like(build_model(variant, scale, 1, seed=0), seed=0)
            weights = Path(tmp) / f"{variant}-{scale}.safetensors"
            side = {"variant": variant, "scale": scale, "nc": 1, "imgsz": IMGSZ, "box_loss": "ciou"}
            write_tensors(weights, state_tensors(model, "model."), side)
            t0 = time.perf_counter()
            res = export_onnx(weights, weights.with_suffix(".onnx"), check_batch=1)
            export_s = time.perf_counter() - t0
            row: dict[str, Any] = {
                "variant": variant,
                "scale": scale,
                "export_s": round(export_s, 1),
                "onnx_mb": round(res.onnx.stat().st_size / 2**20, 1),
                "export_check_max_abs_diff_boxes_px": res.max_abs_diff_boxes,
                "export_check_max_abs_diff_scores": res.max_abs_diff_scores,
            }
            diff_box = diff_score = 0.0
            for threads in args.threads:
                torch.set_num_threads(threads)
                pred = OnnxPredictor(res.onnx, threads=threads)
                with torch.no_grad():
                    row[f"torch_{threads}t_s"] = _median_s(model.predict, image, args.repeats)
                    want = model.predict(image)
                row[f"onnxruntime_{threads}t_s"] = _median_s(pred.raw, image, args.repeats)
                got = pred.raw(image)
                diff_box = max(diff_box, float((got[:, :4] - want[:, :4]).abs().max()))
                diff_score = max(diff_score, float((got[:, 4:] - want[:, 4:]).abs().max()))
            row["max_abs_diff_boxes_px"] = diff_box
            row["max_abs_diff_scores"] = diff_score
            row["max_box_coordinate_px"] = round(float(want[:, :4].abs().max()), 1)
            print(row, flush=True)
            rows.append(row)
    doc = {
        "machine": machine()
        | {"torch": torch.__version__, "onnxruntime": ort.__version__, "providers": ["CPUExecutionProvider"]},
        "imgsz": IMGSZ,
        "batch": 1,
        "repeats": args.repeats,
        "timed": "one image's raw prediction (forward + decoding, before NMS), median after a warm-up",
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "rows": rows,
    }
    write_result(doc, args.out)


if __name__ == "__main__":
    main()
