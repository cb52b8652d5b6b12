"""ONNX export: ONNX Runtime against torch on every variant (raw output, a free batch, the
detections after NMS, sliced inference), the sidecar, and clear errors for bad inputs.

The weights are random but seeded and redrawn at trained-like scales (convolutions at
He's variance, batch-norm statistics and GRN away from their identity start, biases
without the head's prior): a fresh model's activations fade through the network and its
outputs sit at the bias, which would compare nothing. Exporting is the slow part (10–30 s
a variant on a loaded 2-core machine: torch.export traces op by op), so each variant is
exported once for the module, at 64 px.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import pytest
import torch

from damwatch.detect import export as export_mod
from damwatch.detect.boxes import box_iou
from damwatch.detect.export import (
    ExportCheckError,
    ExportResult,
    OnnxPredictor,
    _BatchedODConv2d,
    export_onnx,
    onnx_sidecar_path,
    read_onnx_sidecar,
)
from damwatch.detect.layers.odconv import ODConv2d
from damwatch.detect.model import VARIANTS, DetectionModel, build_model
from damwatch.detect.predict import ModelPredictor
from damwatch.detect.sliced import sliced_predict
from damwatch.detect.weights import load_model, state_tensors, write_tensors
from damwatch.errors import ConfigError, InputFileError

IMGSZ = 64
NAMES = {"0": "person", "1": "vehicle"}
BOX_ATOL = 1e-3  # pixels; measured ≤ 3.1e-4 px (dam) on coordinates up to ~600 px (float32 ulp 6e-5)
SCORE_ATOL = 2e-5  # measured ≤ 2.9e-6


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _randomise(model: DetectionModel, seed: int) -> DetectionModel:
    """Redraw every float tensor but DFL's fixed bins at trained-like scales (in place)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in model.state_dict().items():
            leaf = name.rsplit(".", 1)[-1]
            if not t.is_floating_point() or ".dfl." in name or leaf == "stride":
                continue
            if leaf == "running_var":
                t.copy_(torch.rand(t.shape, generator=gen) * 1.5 + 0.5)
            elif leaf in ("running_mean", "beta", "gamma"):
                t.copy_(torch.randn(t.shape, generator=gen) * 0.1)
            elif leaf == "bias":
                t.copy_(torch.randn(t.shape, generator=gen) * 0.5)
            elif t.ndim >= 2:  # conv / linear weights; ODConv's (K, c2, c1/g, k, k)
                fan_in = t[0, 0].numel() if t.ndim == 5 else t[0].numel()
                t.copy_(torch.randn(t.shape, generator=gen) * math.sqrt(2 / fan_in))
            else:  # batch-norm and layer-norm scales
                t.copy_(torch.rand(t.shape, generator=gen) + 0.5)
        # the head's last convolutions shifted and scaled to logits of mean 0 and spread 1.5
        # on a probe batch
        # (deep random stacks grow or fade them: saturated scores would tie)
        model.eval()
        head, probe = model.head, torch.rand(2, 3, IMGSZ, IMGSZ, generator=gen)
        for level, feat in enumerate(model(probe)):
            box_logits, cls_logits = feat.split([4 * head.reg_max, head.nc], 1)
            for branch, logits in ((head.cv2[level], box_logits), (head.cv3[level], cls_logits)):
                last = branch[-1]
                assert isinstance(last, torch.nn.Conv2d) and last.bias is not None
                spread = float(logits.std()) / 1.5
                last.weight /= spread
                last.bias.sub_(logits.mean((0, 2, 3))).div_(spread)
    return model


def _write_weights(path: Path, variant: str, seed: int) -> DetectionModel:
    model = _randomise(build_model(variant, "n", len(NAMES), seed=seed), seed)
    side = {"variant": variant, "scale": "n", "nc": len(NAMES), "imgsz": IMGSZ, "box_loss": "ciou"}
    write_tensors(path, state_tensors(model, "model."), side | {"names": NAMES})
    return model


@pytest.fixture(scope="module", params=list(VARIANTS))
def exported(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    """(variant, weights path, the torch model as loaded, the export's result)."""
    torch.set_num_threads(1)
    variant = str(request.param)
    folder = tmp_path_factory.mktemp(f"export-{variant}")
    weights = folder / "model.safetensors"
    _write_weights(weights, variant, seed=3)
    result = export_onnx(weights, folder / "model.onnx")
    return variant, weights, load_model(weights), result


def _images(n: int, seed: int) -> torch.Tensor:
    return torch.rand(n, 3, IMGSZ, IMGSZ, generator=torch.Generator().manual_seed(seed))


def test_onnxruntime_matches_torch_on_a_free_batch(exported: Any) -> None:
    """Boxes (pixels) and scores agree after the sigmoid and DFL decoding, at batches 1 and 3."""
    variant, _, model, res = exported
    assert isinstance(res, ExportResult)
    onnx.checker.check_model(onnx.load(res.onnx), full_check=True)
    assert res.input_shape == ("batch", 3, IMGSZ, IMGSZ)
    anchors = sum((IMGSZ // int(s)) ** 2 for s in model.stride)
    assert res.output_shape == ("batch", 4 + len(NAMES), anchors)
    assert res.max_abs_diff_boxes <= BOX_ATOL and res.max_abs_diff_scores <= SCORE_ATOL
    pred = OnnxPredictor(res.onnx, threads=1)
    assert pred.batch is None and pred.imgsz == (IMGSZ, IMGSZ)
    for n in (1, 3):
        x = _images(n, seed=10 + n)
        with torch.no_grad():
            want = model.predict(x)
        got = pred.raw(x)
        assert got.shape == want.shape == (n, 4 + len(NAMES), anchors)
        assert (got[:, :4] - want[:, :4]).abs().max().item() <= BOX_ATOL, variant
        assert (got[:, 4:] - want[:, 4:]).abs().max().item() <= SCORE_ATOL, variant
        # the comparison is not between two near-constant outputs
        assert want[:, 4:].std().item() > 0.05 and want[:, 2:4].std().item() > 5.0


def test_the_sidecar_says_what_the_graph_is(exported: Any) -> None:
    variant, weights, model, res = exported
    assert res.sidecar == onnx_sidecar_path(res.onnx) == res.onnx.with_name("model.onnx.json")
    side = read_onnx_sidecar(res.onnx)
    assert (side["variant"], side["scale"], side["nc"], side["imgsz"]) == (variant, "n", 2, IMGSZ)
    assert side["train_imgsz"] == IMGSZ and side["names"] == NAMES
    assert side["strides"] == [int(s) for s in model.stride]
    assert side["input"]["name"] == "images" and side["input"]["shape"] == ["batch", 3, IMGSZ, IMGSZ]
    assert side["output"]["name"] == "pred" and side["output"]["shape"] == list(res.output_shape)
    assert side["weights"]["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    assert side["opset"] == 18 and side["torch"] == torch.__version__
    meta = {p.key: json.loads(p.value) for p in onnx.load(res.onnx).metadata_props}
    assert meta["damwatch.variant"] == variant and meta["damwatch.names"] == NAMES
    # the weights' own sidecar (model.json) is left alone
    assert json.loads(weights.with_suffix(".json").read_text())["format"] == "damwatch-detector-1"


def _stable_conf(pred: torch.Tensor, iou_thres: float, want: int = 12) -> float:
    """A score threshold passing some ``want`` anchors per image, in a gap of the torch
    scores far wider than ONNX Runtime's rounding (so no box crosses it), that leaves no
    pair of passing boxes of one class with an IoU near ``iou_thres``, nor an overlapping
    pair with near-equal scores (whose order decides which is kept): the widest such gap."""
    best = pred[:, 4:].amax(1)  # (B, A)
    top = best.flatten().sort(descending=True).values
    lo, hi = want * len(pred) // 4, want * len(pred) * 2
    gaps = top[lo:hi] - top[lo + 1 : hi + 1]
    for i in (gaps.argsort(descending=True) + lo).tolist():
        if float(top[i] - top[i + 1]) < 10 * SCORE_ATOL:
            break
        conf = float(top[i] + top[i + 1]) / 2
        if all(
            _clear_of_ties(p, s > conf, iou_thres) for p, s in zip(pred.transpose(1, 2), best, strict=True)
        ):
            return conf
    raise AssertionError("no score threshold clear of near-ties")


def _clear_of_ties(p: torch.Tensor, keep: torch.Tensor, iou_thres: float) -> bool:
    boxes = torch.cat((p[keep, :2] - p[keep, 2:4] / 2, p[keep, :2] + p[keep, 2:4] / 2), 1)
    cls, score = p[keep, 4:].argmax(1), p[keep, 4:].amax(1)
    same = (cls[:, None] == cls[None, :]) & ~torch.eye(len(cls), dtype=torch.bool)
    iou = box_iou(boxes, boxes)
    near_equal = (score[:, None] - score[None, :]).abs() < 10 * SCORE_ATOL
    return bool(
        ((iou - iou_thres).abs()[same] > 1e-4).all() and not (same & (iou > iou_thres) & near_equal).any()
    )


def _same_detections(a: list[torch.Tensor], b: list[torch.Tensor]) -> None:
    assert [len(d) for d in a] == [len(d) for d in b]
    assert sum(len(d) for d in a) > 0
    for da, db in zip(a, b, strict=True):
        assert torch.equal(da[:, 5], db[:, 5])
        assert (da[:, :4] - db[:, :4]).abs().max().item() <= BOX_ATOL
        assert (da[:, 4] - db[:, 4]).abs().max().item() <= SCORE_ATOL


def test_onnx_and_torch_predictors_find_the_same_detections(exported: Any) -> None:
    _, _, model, res = exported
    x = _images(3, seed=21)
    with torch.no_grad():
        conf = _stable_conf(model.predict(x), iou_thres=0.7)
    torch_dets = ModelPredictor(model, conf_thres=conf, iou_thres=0.7)(x)
    onnx_dets = OnnxPredictor(res.onnx, conf_thres=conf, iou_thres=0.7, threads=1)(x)
    _same_detections(onnx_dets, torch_dets)


@pytest.mark.parametrize("exported", ["dam"], indirect=True)
def test_sliced_inference_runs_on_onnx(exported: Any) -> None:
    """A 100 × 150 frame in 64-px tiles (six, in batches of four) and a full-frame pass."""
    _, _, model, res = exported
    frame = torch.rand(3, 100, 150, generator=torch.Generator().manual_seed(4))
    kw: dict[str, Any] = {"tile": IMGSZ, "overlap_ratio": 0.2, "batch": 4, "full_frame": True}
    onnx_pred = OnnxPredictor(res.onnx, conf_thres=0.9, threads=1)
    torch_pred = ModelPredictor(model, conf_thres=0.9)
    got, want = sliced_predict(frame, onnx_pred, **kw), sliced_predict(frame, torch_pred, **kw)
    _same_detections([got], [want])


def test_a_fixed_batch_runs_larger_calls_in_chunks(tmp_path: Path) -> None:
    weights = tmp_path / "m.safetensors"
    model = _write_weights(weights, "yolov8", seed=5)
    res = export_onnx(weights, tmp_path / "m.onnx", dynamic_batch=False)
    assert res.input_shape == (1, 3, IMGSZ, IMGSZ) and res.check_batch == 1
    pred = OnnxPredictor(res.onnx, threads=1)
    assert pred.batch == 1
    x = _images(3, seed=6)
    with torch.no_grad():
        want = model.predict(x)
    got = pred.raw(x)
    assert got.shape == want.shape
    assert (got - want).abs().max().item() <= BOX_ATOL
    assert pred.raw(x[:0]).shape == (0, 4 + len(NAMES), want.shape[2])


@pytest.mark.parametrize("exported", ["yolov8"], indirect=True)
def test_a_graph_that_disagrees_with_torch_is_not_written(tmp_path: Path, exported: Any) -> None:
    """The check compares with the weights given: another model's graph fails it."""
    variant, _, _, res = exported
    other = tmp_path / "other.safetensors"
    _write_weights(other, variant, seed=99)
    proto = onnx.load(res.onnx)
    mp = pytest.MonkeyPatch()
    mp.setattr(export_mod, "_trace", lambda *a, **k: proto)
    try:
        with pytest.raises(ExportCheckError, match="disagrees with torch"):
            export_onnx(other, tmp_path / "other.onnx")
    finally:
        mp.undo()
    assert not (tmp_path / "other.onnx").exists()
    assert not onnx_sidecar_path(tmp_path / "other.onnx").exists()


def test_batched_odconv_equals_the_grouped_convolution() -> None:
    """Strides, groups, dilation, a 1×1 kernel, one candidate kernel, depthwise."""
    gen = torch.Generator().manual_seed(0)
    cases = [
        {"c1": 16, "c2": 32, "k": 3, "s": 2},
        {"c1": 16, "c2": 24, "k": 3, "s": 1, "g": 2, "d": 2},
        {"c1": 8, "c2": 16, "k": 1, "s": 1},
        {"c1": 8, "c2": 8, "k": 3, "s": 1, "g": 8, "kernel_num": 1},
        {"c1": 8, "c2": 16, "k": 5, "s": 3, "p": 1},
    ]
    for case in cases:
        torch.manual_seed(1)
        conv = ODConv2d(**case).eval()
        with torch.no_grad():
            conv.weight.normal_(generator=gen)
            x = torch.randn(3, case["c1"], 19, 17, generator=gen)
            want, got = conv(x), _BatchedODConv2d(conv)(x)
        assert got.shape == want.shape, case
        np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-5, atol=1e-4, err_msg=str(case))


def _valid_weights(tmp_path: Path) -> Path:
    weights = tmp_path / "w.safetensors"
    _write_weights(weights, "yolov8", seed=0)
    return weights


def test_missing_or_corrupt_weights_give_damwatch_errors(tmp_path: Path) -> None:
    out = tmp_path / "x.onnx"
    with pytest.raises(InputFileError, match="no such weights file"):
        export_onnx(tmp_path / "absent.safetensors", out)
    weights = _valid_weights(tmp_path)
    weights.write_bytes(b"\x00\x01 not safetensors at all")
    with pytest.raises(InputFileError, match="not a readable safetensors file"):
        export_onnx(weights, out)
    bare = tmp_path / "bare.safetensors"
    bare.write_bytes(weights.read_bytes())
    with pytest.raises(InputFileError, match="no sidecar"):
        export_onnx(bare, out)
    assert not out.exists() and not onnx_sidecar_path(out).exists()


def test_bad_export_options_give_config_errors(tmp_path: Path) -> None:
    weights = _valid_weights(tmp_path)
    with pytest.raises(ConfigError, match=r"must end in \.onnx"):
        export_onnx(weights, tmp_path / "model.safetensors")
    with pytest.raises(ConfigError, match="multiple of 32"):
        export_onnx(weights, tmp_path / "m.onnx", imgsz=50)
    side = weights.with_suffix(".json")
    side.write_text(json.dumps(json.loads(side.read_text()) | {"variant": "yolov9"}))
    with pytest.raises(ConfigError, match="unknown variant"):
        export_onnx(weights, tmp_path / "m.onnx")


@pytest.mark.parametrize("exported", ["yolov8"], indirect=True)
def test_onnx_predictor_errors(tmp_path: Path, exported: Any) -> None:
    _, _, _, res = exported
    with pytest.raises(InputFileError, match="no such ONNX file"):
        OnnxPredictor(tmp_path / "absent.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"garbage, not a protobuf")
    with pytest.raises(InputFileError, match="not a model ONNX Runtime can load"):
        OnnxPredictor(bad)
    with pytest.raises(InputFileError, match="no sidecar"):
        read_onnx_sidecar(bad)
    pred = OnnxPredictor(res.onnx, threads=1)
    with pytest.raises(ConfigError, match=r"exported for \(N, 3, 64, 64\)"):
        pred(torch.zeros(1, 3, 96, 96))


@pytest.mark.parametrize("variant", ["yolov8", "dam"])
def test_folded_batch_norms_give_the_same_predictions(variant: str) -> None:
    """Folding each Conv's batch norm (with running statistics far from identity) changes
    the predictions by float rounding only, and leaves the trained model as it was."""
    from torch import nn

    from damwatch.detect.fuse import fold_batch_norms
    from damwatch.detect.model import build_model

    model = build_model(variant, "n", 1, seed=0).eval()
    gen = torch.Generator().manual_seed(1)
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.copy_(torch.rand(n, generator=gen) - 0.5)
            m.running_var.copy_(torch.rand(n, generator=gen) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=gen) + 0.5)
    folded = fold_batch_norms(model)
    x = torch.rand(2, 3, 128, 128, generator=gen)
    with torch.no_grad():
        want, got = model.predict(x), folded.predict(x)
    assert torch.allclose(got, want, rtol=1e-4, atol=1e-3)
    n_bn = sum(isinstance(m, nn.BatchNorm2d) for m in model.modules())
    assert sum(isinstance(m, nn.BatchNorm2d) for m in folded.modules()) < n_bn // 2
    assert sum(isinstance(m, nn.BatchNorm2d) for m in model.modules()) == n_bn  # the original untouched


def test_the_pipeline_backends_give_the_same_detections(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``detect.predict.backend``: torch (folded) and onnxruntime (exported once into the
    cache folder, then reused) find the same people in a sliced frame."""
    from damwatch.detect.backend import load_detector, onnx_cache_dir
    from damwatch.params import PredictParams

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    weights = tmp_path / "model.safetensors"
    model = _write_weights(weights, "yolov8", seed=5)
    frame = torch.rand(3, 100, 150, generator=torch.Generator().manual_seed(6))
    with torch.no_grad():
        conf = _stable_conf(model.eval().predict(_images(2, seed=7)), iou_thres=0.7)
    found = {}
    for backend in ("torch", "onnxruntime"):
        det = load_detector(weights, PredictParams(backend=backend, conf_thres=conf), threads=1)
        assert (det.backend, det.imgsz) == (backend, IMGSZ)
        found[backend] = sliced_predict(frame, det.predictor, tile=IMGSZ, overlap_ratio=0.2)
    _same_detections([found["onnxruntime"]], [found["torch"]])
    (onnx,) = onnx_cache_dir().glob("*.onnx")
    assert onnx.name.endswith(f"-{IMGSZ}.onnx") and onnx.with_name(onnx.name + ".json").is_file()
    with pytest.raises(ConfigError, match="runs tiles of the model's input size"):
        load_detector(weights, PredictParams(backend="onnxruntime", tile=2 * IMGSZ))
