"""Models declared as data: every variant builds, runs forward and backward, and the
YOLOv8 files reproduce Ultralytics' published sizes."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from damwatch.detect.layers import ConvNeXtV2, Detect, ODConv
from damwatch.detect.model import VARIANTS, DetectionModel, build_model
from damwatch.detect.profile import count_macs, count_parameters, model_summary
from damwatch.errors import ConfigError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_variant_runs_forward_and_backward_without_nans(variant: str) -> None:
    model = build_model(variant, "n", nc=2).train()
    x = torch.randn(2, 3, 64, 96, generator=torch.Generator().manual_seed(0))
    feats = model(x)
    levels = 4 if variant != "yolov8" else 3
    assert len(feats) == levels
    for f, s in zip(feats, model.stride.tolist(), strict=True):
        assert f.shape == (2, 2 + 64, 64 // s, 96 // s)
    sum(f.square().mean() for f in feats).backward()  # type: ignore[union-attr]
    for name, p in model.named_parameters():
        if p.requires_grad:
            assert p.grad is not None and torch.isfinite(p.grad).all(), name
    model.eval()
    with torch.no_grad():
        pred = model.predict(x)
    assert pred.shape == (2, 4 + 2, sum(f.shape[-1] * f.shape[-2] for f in feats))
    assert torch.isfinite(pred).all()


def test_strides_of_the_variants() -> None:
    assert build_model("yolov8", "n").stride.tolist() == [8, 16, 32]
    assert build_model("yolov8-p2", "n").stride.tolist() == [4, 8, 16, 32]
    assert build_model("dam", "n").stride.tolist() == [4, 8, 16, 32]


def test_dam_has_the_papers_blocks_where_it_says() -> None:
    model = build_model("dam", "n")
    kinds = [type(m).__name__ for m in model.model]
    assert kinds[1] == kinds[3] == "ODConv"
    assert all(isinstance(model.model[i], ConvNeXtV2) for i in (2, 4, 15, 18, 21))
    assert isinstance(model.model[-1], Detect)
    assert not any(isinstance(m, ODConv) for m in model.model[5:])


@pytest.mark.parametrize(
    ("scale", "params", "gflops"),
    # Ultralytics' YOLOv8 model table (COCO, nc = 80, 640 px): 3,157,200 / 8.7 and 11,166,560 / 28.6
    [("n", 3_157_200, 8.7), ("s", 11_166_560, 28.6)],
)
def test_yolov8_matches_the_published_size(scale: str, params: int, gflops: float) -> None:
    model = build_model("yolov8", scale, nc=80)
    assert count_parameters(model) == params
    assert round(model_summary(model, (640,))["gflops_640"], 1) == gflops


def test_width_and_depth_multiples() -> None:
    n, s = build_model("yolov8", "n"), build_model("yolov8", "s")
    c2f_n, c2f_s = n.model[4], s.model[4]
    assert c2f_n.cv2.conv.out_channels == 64 and c2f_s.cv2.conv.out_channels == 128  # 256 · w
    assert len(c2f_n.m) == len(c2f_s.m) == 2  # round(6 · 0.33)
    assert len(n.model[2].m) == 1  # round(3 · 0.33)


def test_macs_of_single_layers_by_hand() -> None:
    conv = nn.Sequential(nn.Conv2d(3, 8, 3, 2, 1, bias=False))
    assert count_macs(conv, 16) == 8 * 8 * 8 * 3 * 9
    od = nn.Sequential(ODConv(3, 8, 3, 1, kernel_num=4))
    # the dynamic conv + its aggregation + the attention's five 1×1 FCs (hidden 16)
    fcs = 3 * 16 + 16 * 3 + 16 * 8 + 16 * 9 + 16 * 4
    assert count_macs(od, 16) == 16 * 16 * 8 * 27 + 4 * 8 * 27 + fcs
    lin = nn.Sequential(nn.Conv2d(3, 3, 1, bias=False), _Nhwc(), nn.Linear(3, 5))
    assert count_macs(lin, 4) == 16 * 3 * 3 + 16 * 5 * 3


class _Nhwc(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.permute(0, 2, 3, 1)


def test_the_registry_is_the_only_source_of_modules() -> None:
    spec = {"scales": {"n": [1.0, 1.0, 64]}, "backbone": [[-1, 1, "nn.Conv2d", [8, 3]]], "head": []}
    with pytest.raises(ConfigError, match=r"layer 0: unknown module 'nn.Conv2d'"):
        DetectionModel(spec, "n")
    spec["backbone"] = [[-1, 1, "__import__('os')", [8]]]
    with pytest.raises(ConfigError, match="unknown module"):
        DetectionModel(spec, "n")


@pytest.mark.parametrize(
    ("layers", "message"),
    [
        (
            [[-1, 1, "Conv", [8, 3, 2]], [3, 1, "Conv", [8]]],
            "layer 1: 'from' 3 refers to a layer that is not before",
        ),
        ([[-1, 0, "Conv", [8]]], "layer 0: repeats must be a positive integer"),
        ([[-1, 1, "Conv", [8, 3, 2]]], "the last layer must be Detect"),
        ([[-1, 1, "Conv"]], r"layer 0: expected \[from, repeats, module, args\]"),
        ([[-1, 1, "Conv", ["wide"]]], "layer 0: Conv cannot be built"),
    ],
)
def test_bad_model_files_name_the_layer(layers: list[object], message: str) -> None:
    spec = {"scales": {"n": [1.0, 1.0, 64]}, "backbone": layers, "head": []}
    with pytest.raises(ConfigError, match=message):
        DetectionModel(spec, "n")


def test_unknown_variant_and_scale() -> None:
    with pytest.raises(ConfigError, match="unknown detector variant 'yolov9'"):
        build_model("yolov9")
    with pytest.raises(ConfigError, match=r"no scale 'x' \(the file has \['n', 's'\]\)"):
        build_model("yolov8", "x")
