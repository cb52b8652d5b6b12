"""The detector's layers: shapes, gradients and each block's defining property."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from damwatch.detect.boxes import dist2bbox
from damwatch.detect.layers import (
    DFL,
    GRN,
    SPPF,
    C2f,
    Concat,
    Conv,
    ConvNeXtV2,
    ConvNeXtV2Block,
    Detect,
    DropPath,
    ODConv,
    ODConv2d,
    Upsample,
    make_anchors,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _x(*shape: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed))


def _grads_flow(module: nn.Module, x: torch.Tensor) -> None:
    x = x.clone().requires_grad_(True)
    out = module(x)
    out.square().mean().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    for name, p in module.named_parameters():
        if p.requires_grad:
            assert p.grad is not None, name
            assert torch.isfinite(p.grad).all(), name


@pytest.mark.parametrize(
    ("module", "shape_in", "shape_out"),
    [
        (Conv(4, 8, 3, 2), (2, 4, 15, 16), (2, 8, 8, 8)),
        (Conv(4, 8, 1, 1), (2, 4, 5, 7), (2, 8, 5, 7)),
        (C2f(8, 16, n=2, shortcut=True), (2, 8, 6, 6), (2, 16, 6, 6)),
        (SPPF(16, 8, 5), (2, 16, 7, 7), (2, 8, 7, 7)),
        (ConvNeXtV2Block(8), (2, 8, 9, 9), (2, 8, 9, 9)),
        (ConvNeXtV2(12, 8, n=2), (2, 12, 9, 9), (2, 8, 9, 9)),
        (ODConv(4, 8, 3, 2), (2, 4, 16, 16), (2, 8, 8, 8)),
        (ODConv2d(8, 8, 1, kernel_num=1), (2, 8, 5, 5), (2, 8, 5, 5)),
        (Upsample(2), (2, 3, 4, 5), (2, 3, 8, 10)),
    ],
)
def test_shapes_and_gradients(
    module: nn.Module, shape_in: tuple[int, ...], shape_out: tuple[int, ...]
) -> None:
    module.train()
    x = _x(*shape_in)
    assert tuple(module(x).shape) == shape_out
    _grads_flow(module, x)


def test_concat_joins_channels() -> None:
    a, b = _x(2, 3, 4, 4), _x(2, 5, 4, 4, seed=1)
    out = Concat(1)([a, b])
    assert out.shape == (2, 8, 4, 4)
    assert torch.equal(out[:, 3:], b)


def test_c2f_shortcut_only_at_equal_width() -> None:
    assert C2f(8, 8, 1, shortcut=True).m[0].add
    assert not C2f(8, 16, 1, shortcut=False).m[0].add


def test_grn_with_zero_gamma_beta_is_identity() -> None:
    grn = GRN(6)
    x = _x(2, 5, 4, 6)
    assert torch.equal(grn(x), x)


def test_grn_matches_its_definition_and_is_homogeneous() -> None:
    grn = GRN(4)
    with torch.no_grad():
        grn.gamma.copy_(torch.tensor([0.5, -1.0, 2.0, 0.1]).view(1, 1, 1, 4))
        grn.beta.copy_(torch.tensor([0.0, 0.3, 0.0, -0.2]).view(1, 1, 1, 4))
    x = _x(3, 4, 5, 4)
    g = x.square().sum(dim=(1, 2)).sqrt()  # (B, C): L2 over the positions
    n = g / (g.mean(dim=1, keepdim=True) + 1e-6)
    expected = grn.gamma * (x * n[:, None, None, :]) + grn.beta + x
    torch.testing.assert_close(grn(x), expected)
    # N is scale-free: with β = 0 the response scales with the input
    grn.beta.data.zero_()
    torch.testing.assert_close(grn(3.0 * x), 3.0 * grn(x), rtol=1e-5, atol=1e-5)


def test_convnext_block_starts_as_identity_when_its_output_layer_is_zero() -> None:
    block = ConvNeXtV2Block(8).eval()
    nn.init.zeros_(block.pwconv2.weight)
    nn.init.zeros_(block.pwconv2.bias)
    x = _x(2, 8, 6, 6)
    assert torch.equal(block(x), x)


def test_drop_path_drops_whole_samples_and_keeps_the_mean() -> None:
    dp = DropPath(0.5).train()
    dp.generator = torch.Generator().manual_seed(3)
    x = torch.ones(4000, 2, 3)
    y = dp(x)
    per_sample = y.view(4000, -1)
    assert set(per_sample.unique().tolist()) <= {0.0, 2.0}
    assert (per_sample == per_sample[:, :1]).all()
    assert abs(y.mean().item() - 1.0) < 0.08
    assert torch.equal(dp.eval()(x), x)
    with pytest.raises(ValueError, match="drop-path"):
        DropPath(1.0)


def test_odconv_with_one_kernel_and_uniform_attention_is_a_plain_conv() -> None:
    conv = ODConv2d(4, 6, 3, s=1, kernel_num=1)
    x = _x(2, 4, 8, 8)
    b = x.shape[0]
    ones = (
        torch.ones(b, 4, 1, 1),
        torch.ones(b, 6, 1, 1),
        torch.ones(b, 1, 1, 1, 3, 3),
        torch.ones(b, 1, 1, 1, 1, 1),
    )
    out = conv.dynamic_conv(x, *ones)
    torch.testing.assert_close(out, F.conv2d(x, conv.weight[0], None, 1, 1))
    # and a constant attention scales it
    half = (*(0.5 * a for a in ones[:3]), ones[3])
    torch.testing.assert_close(conv.dynamic_conv(x, *half), 0.125 * F.conv2d(x, conv.weight[0], None, 1, 1))


def test_odconv_batched_grouped_conv_equals_a_per_sample_loop() -> None:
    conv = ODConv2d(4, 6, 3, s=2, kernel_num=3).train()
    x = _x(3, 4, 9, 9)
    ch, fi, sp, ke = conv.attention(x)
    assert ch.shape == (3, 4, 1, 1) and fi.shape == (3, 6, 1, 1)
    assert sp.shape == (3, 1, 1, 1, 3, 3) and ke.shape == (3, 3, 1, 1, 1, 1)
    torch.testing.assert_close(ke.sum(1), torch.ones(3, 1, 1, 1, 1))
    out = conv.dynamic_conv(x, ch, fi, sp, ke)
    for i in range(3):
        w = (sp[i] * ke[i] * conv.weight).sum(0)  # (6, 4, 3, 3), Eq. 4 of the paper
        ref = F.conv2d(x[i : i + 1] * ch[i : i + 1], w, None, 2, 1) * fi[i : i + 1]
        torch.testing.assert_close(out[i : i + 1], ref, rtol=1e-5, atol=1e-5)


def test_odconv_attentions_follow_the_temperature() -> None:
    conv = ODConv2d(8, 8, 3, kernel_num=4).eval()
    x = _x(2, 8, 6, 6)
    conv.temperature = 1e6  # a very hot softmax/sigmoid is uniform
    ch, _, _, ke = conv.attention(x)
    torch.testing.assert_close(ke, torch.full_like(ke, 0.25))
    torch.testing.assert_close(ch, torch.full_like(ch, 0.5))


def test_dfl_of_a_one_hot_distribution_is_its_bin() -> None:
    dfl = DFL(16)
    bins = torch.tensor([[0, 3, 15, 7], [9, 1, 2, 12]])  # (A=2, 4 sides)
    logits = torch.full((1, 4, 16, 2), -50.0)
    for a in range(2):
        for side in range(4):
            logits[0, side, bins[a, side], a] = 50.0
    out = dfl(logits.view(1, 64, 2))
    torch.testing.assert_close(out[0].T, bins.float())


def test_dfl_is_the_expectation() -> None:
    dfl = DFL(4)
    logits = _x(2, 16, 5)
    prob = logits.view(2, 4, 4, 5).softmax(2)
    expected = (prob * torch.arange(4.0).view(1, 1, 4, 1)).sum(2)
    torch.testing.assert_close(dfl(logits), expected)


def test_anchors_are_cell_centres_level_by_level() -> None:
    feats = [torch.zeros(1, 1, 2, 3), torch.zeros(1, 1, 1, 1)]
    points, stride = make_anchors(feats, torch.tensor([8.0, 16.0]))
    assert points.tolist() == [
        [0.5, 0.5],
        [1.5, 0.5],
        [2.5, 0.5],
        [0.5, 1.5],
        [1.5, 1.5],
        [2.5, 1.5],
        [0.5, 0.5],
    ]
    assert stride.squeeze(1).tolist() == [8.0] * 6 + [16.0]


def test_detect_head_shapes_and_decoding() -> None:
    head = Detect(nc=2, ch=(8, 16), reg_max=16)
    head.stride.copy_(torch.tensor([8.0, 16.0]))
    head.bias_init()
    feats = head([_x(2, 8, 4, 4), _x(2, 16, 2, 2, seed=1)])
    assert [tuple(f.shape) for f in feats] == [(2, 66, 4, 4), (2, 66, 2, 2)]
    # put every distribution one-hot on bin 2 (left, top) and 4 (right, bottom)
    for f in feats:
        f[:, :64] = -50.0
        for side, b in enumerate((2, 2, 4, 4)):
            f[:, side * 16 + b] = 50.0
    out = head.decode(feats)
    assert out.shape == (2, 6, 20)
    points, stride = make_anchors(feats, head.stride)
    xyxy = dist2bbox(torch.tensor([2.0, 2.0, 4.0, 4.0]).expand(20, 4), points) * stride
    torch.testing.assert_close(out[0, 0], (xyxy[:, 0] + xyxy[:, 2]) / 2)
    torch.testing.assert_close(out[0, 2], xyxy[:, 2] - xyxy[:, 0])  # 6 cells wide
    assert torch.equal(out[0, 2], 6 * stride.squeeze(1))
    assert ((out[:, 4:] > 0) & (out[:, 4:] < 1)).all()
