"""Conv layers with the same parameters, init and outputs as torch's, and a faster backward
on CPU (oneDNN), found by profiling the world-model update (bf16, channels_last).

Both run in the autocast dtype when autocast is on (autocast does not reach into custom
autograd functions); the parameters keep their fp32 gradients.
"""
from __future__ import annotations

from typing import Any, Callable

import torch
from torch import nn
from torch.nn import functional as F


class _Conv(torch.autograd.Function):
    """`conv(x, weight, bias, stride=stride)` (no padding); subclasses give the backward."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
                stride: int, conv: Callable[..., torch.Tensor]) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        ctx.stride = stride
        return conv(x, weight, bias, stride=stride)


def _apply_in_autocast_dtype(function: type[_Conv], conv: Callable[..., torch.Tensor],
                             layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
    device = x.device.type
    dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else x.dtype
    with torch.autocast(device, enabled=False):
        return function.apply(x.to(dtype), layer.weight.to(dtype), layer.bias.to(dtype),
                              layer.stride[0], conv)


class _PatchGradConv(_Conv):
    """conv2d whose weight gradient is one matmul over the patches.

    For a conv with a small output (the encoder's last: 6x6 -> 2x2) oneDNN's backward-weights
    kernel ran at ~6% of the bf16 matmul peak, 3-4x slower than unfold + matmul.
    """

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, weight = ctx.saved_tensors
        need_x, need_weight, need_bias = ctx.needs_input_grad[:3]
        out, k = weight.shape[0], weight.shape[-1]
        grad_x = grad_weight = None
        if need_x:
            grad_x = torch.ops.aten.convolution_backward(
                grad, x, weight, None, [ctx.stride] * 2, [0, 0], [1, 1], False, [0, 0], 1,
                [True, False, False])[0]
        if need_weight:  # patches [N, h, w, C, k, k] -> [N h w, C k k]
            patches = x.permute(0, 2, 3, 1).unfold(1, k, ctx.stride).unfold(2, k, ctx.stride)
            patches = patches.reshape(-1, weight[0].numel())
            grad_rows = grad.permute(0, 2, 3, 1).reshape(-1, out)  # [N h w, out]
            grad_weight = (grad_rows.t() @ patches).view_as(weight)
        return grad_x, grad_weight, grad.sum((0, 2, 3)) if need_bias else None, None, None


class PatchGradConv2d(nn.Conv2d):
    """nn.Conv2d (stride s, no padding) with the patch-matmul weight gradient: for convs
    with a few output positions."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _apply_in_autocast_dtype(_PatchGradConv, F.conv2d, self, x)


class _TransposedConv(_Conv):
    """conv_transpose2d with the bias gradient taken as a plain sum.

    Asked for the bias gradient too, PyTorch's oneDNN backward for transposed convs ran the
    weight gradient 2-3x slower (the decoder's layers, bf16, channels_last, batch 500).
    """

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, weight = ctx.saved_tensors
        need_x, need_weight, need_bias = ctx.needs_input_grad[:3]
        grad_x, grad_weight, _ = torch.ops.aten.convolution_backward(
            grad, x, weight, None, [ctx.stride] * 2, [0, 0], [1, 1], True, [0, 0], 1,
            [need_x, need_weight, False])
        return grad_x, grad_weight, grad.sum((0, 2, 3)) if need_bias else None, None, None


class TransposedConv2d(nn.ConvTranspose2d):
    """nn.ConvTranspose2d (stride s, no padding) with the separate bias gradient."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _apply_in_autocast_dtype(_TransposedConv, F.conv_transpose2d, self, x)
