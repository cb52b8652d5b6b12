"""Inference-time folding of each :class:`~damwatch.detect.layers.conv.Conv`'s batch norm
into its convolution: one kernel and a bias instead of a convolution and a per-channel
affine, the same outputs to float rounding, fewer passes over memory on the CPU.
"""

from __future__ import annotations

import copy
from typing import TypeVar

import torch
from torch import nn

from damwatch.detect.layers.conv import Conv

__all__ = ["fold_batch_norms"]

M = TypeVar("M", bound=nn.Module)


def _folded(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """A ``Conv2d`` with bias equal to ``bn(conv(x))`` for ``bn`` in evaluation mode."""
    out = nn.Conv2d(
        conv.in_channels,
        conv.out_channels,
        conv.kernel_size,  # type: ignore[arg-type]
        conv.stride,  # type: ignore[arg-type]
        conv.padding,  # type: ignore[arg-type]
        conv.dilation,  # type: ignore[arg-type]
        conv.groups,
        bias=True,
    )
    assert bn.running_var is not None and bn.running_mean is not None
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    with torch.no_grad():
        out.weight.copy_(conv.weight * scale.reshape(-1, 1, 1, 1))
        bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
        out.bias.copy_((bias - bn.running_mean) * scale + bn.bias)  # type: ignore[union-attr]
    return out


def fold_batch_norms(model: M) -> M:
    """A copy of ``model`` in evaluation mode with every ``Conv``'s batch norm folded into
    its convolution (the original is untouched; the copy is for inference only: training
    it would no longer normalise)."""
    fused = copy.deepcopy(model).eval()
    for m in fused.modules():
        if isinstance(m, Conv) and isinstance(m.bn, nn.BatchNorm2d):
            m.conv = _folded(m.conv, m.bn)
            m.bn = nn.Identity()  # type: ignore[assignment]
    return fused
