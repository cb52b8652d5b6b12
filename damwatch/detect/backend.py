"""The detector as the pipeline runs it: a weights file → a predictor on torch or ONNX Runtime.

``detect.predict.backend`` chooses: ``torch`` (the model with its batch norms folded into
the convolutions, :func:`damwatch.detect.fuse.fold_batch_norms`) or ``onnxruntime`` (the
same model exported once by :func:`damwatch.detect.export.export_onnx`, which checks the
graph's outputs against torch's before writing it, and kept in :func:`onnx_cache_dir` under
the weights' hash and the input size). Both give the same detections to rounding; ONNX
Runtime is the faster on a CPU (``benchmarks/detect_frame_latency.py``). Models and
sessions are made once per process and weights file's contents.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Any

from damwatch.detect.export import OnnxPredictor, export_onnx
from damwatch.detect.fuse import fold_batch_norms
from damwatch.detect.model import DetectionModel
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.sliced import Predictor
from damwatch.detect.weights import load_model, model_hash, read_sidecar
from damwatch.errors import ConfigError
from damwatch.params import PredictParams

__all__ = ["LoadedDetector", "load_detector", "onnx_cache_dir"]


def onnx_cache_dir() -> Path:
    """Where exported models are kept: ``$XDG_CACHE_HOME/damwatch/onnx`` (``~/.cache`` by default)."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "damwatch" / "onnx"


class LoadedDetector:
    """A predictor of ``(N, 3, S, S)`` batches (see :data:`~damwatch.detect.sliced.Predictor`)
    with what the weights say about it.

    Attributes
    ----------
    predictor
        Torch's or ONNX Runtime's.
    sidecar
        The weights' JSON sidecar (variant, classes, ``imgsz``…).
    imgsz
        The model's input size, pixels: the tile side of a sliced pass.
    backend
        ``torch`` or ``onnxruntime``.
    """

    def __init__(self, predictor: Predictor, sidecar: dict[str, Any], backend: str) -> None:
        self.predictor, self.sidecar, self.backend = predictor, sidecar, backend
        self.imgsz = int(sidecar["imgsz"])


def load_detector(weights: str | Path, params: PredictParams, *, threads: int = 1) -> LoadedDetector:
    """The weights as a predictor on ``params.backend``, with ``params``' thresholds.

    Parameters
    ----------
    weights
        ``NAME.safetensors`` with its sidecar.
    params
        ``detect.predict``: backend, ``conf_thres``, ``iou_thres``, ``max_det``, ``tile``.
    threads
        ONNX Runtime's threads (torch's are the caller's to set).

    Raises
    ------
    ConfigError
        ``onnxruntime`` with a ``tile`` other than the model's input size (the graph takes
        that size only).
    InputFileError
        Missing or damaged weights.
    ExportCheckError
        The exported graph disagrees with torch (then nothing is written or used).
    """
    path = Path(weights)
    digest = model_hash(path)
    sidecar = read_sidecar(path)
    if params.backend == "torch":
        model = _torch_model(str(path), digest)
        return LoadedDetector(
            ModelPredictor(model, params.conf_thres, params.iou_thres, params.max_det), sidecar, "torch"
        )
    imgsz = int(sidecar["imgsz"])
    if params.tile not in (None, imgsz):
        raise ConfigError(
            f"detect.predict.tile {params.tile}: the onnxruntime backend runs tiles of the model's "
            f"input size ({imgsz} px) only; set tile: null, or backend: torch"
        )
    predictor = _onnx_predictor(
        str(path), digest, params.conf_thres, params.iou_thres, params.max_det, threads
    )
    return LoadedDetector(predictor, sidecar, "onnxruntime")


@lru_cache(maxsize=2)
def _torch_model(weights: str, digest: str) -> DetectionModel:
    del digest  # part of the cache key: another file's contents at the same path
    return fold_batch_norms(load_model(weights))


@lru_cache(maxsize=4)
def _onnx_predictor(
    weights: str, digest: str, conf_thres: float, iou_thres: float, max_det: int, threads: int
) -> OnnxPredictor:
    imgsz = int(read_sidecar(weights)["imgsz"])
    onnx = onnx_cache_dir() / f"{digest}-{imgsz}.onnx"
    if not onnx.is_file():  # written atomically, and only once it has passed its checks
        export_onnx(Path(weights), onnx, imgsz=imgsz)
    return OnnxPredictor(onnx, conf_thres, iou_thres, max_det, threads=threads)
