"""Conv layers (optionally followed by ReLU) with the same parameters, init and outputs as
torch's, and a faster forward and backward on CPU (oneDNN), found by profiling the
world-model update (bf16, channels_last).

- Forward: in bf16 on CPU the conv and its ReLU run as one oneDNN kernel (a post-op; the
  `mkldnn::_convolution_pointwise` ops that Inductor emits), not as a conv and a separate
  pass over the output (bf16, batch 1250: 21.0 -> 13.0 ms for the encoder's 32 -> 64 conv).
- Backward: the ReLU mask runs over a flat view of the memory (2x faster than the 4-D op for
  bf16 channels_last), transposed convs take the bias gradient as a plain sum, and the
  encoder's last conv takes its weight gradient as one patch matmul.
- `FlopCounterMode` counts the fused ops as the convs they compute.

All run in the autocast dtype when autocast is on (autocast does not reach into custom
autograd functions); the parameters keep their fp32 gradients.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torch.nn import functional as F
from torch.utils.flop_counter import conv_flop_count, register_flop_formula

# The fused ops by `transposed`; empty in a torch build without them (plain ops then).
FUSED = ({False: torch.ops.mkldnn._convolution_pointwise,
          True: torch.ops.mkldnn._convolution_transpose_pointwise}
         if torch.backends.mkldnn.is_available()
         and hasattr(torch.ops.mkldnn, "_convolution_transpose_pointwise") else {})


def _fused_conv_flops(x_shape: Any, w_shape: Any, *args: Any, out_shape: Any = None,
                      **kwargs: Any) -> int:
    """FlopCounterMode's count for the fused ops (the unary overloads called here): that of
    the conv they compute. After X and W the transposed op has 9 arguments, the other 8."""
    return conv_flop_count(x_shape, w_shape, out_shape, transposed=len(args) == 9)


if FUSED:
    register_flop_formula(list(FUSED.values()))(_fused_conv_flops)


def conv_act(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, stride: int,
             transposed: bool, relu: bool) -> torch.Tensor:
    """relu(conv(x)) (or conv(x)), no padding; one oneDNN kernel for bf16 on CPU (fp32 gained
    nothing fused, and the decoder's 128 -> 64 transposed conv ran 4x slower). Under
    torch.compile the plain ops: Inductor fuses them itself."""
    cpu_bf16 = x.device.type == "cpu" and x.dtype == torch.bfloat16
    if relu and cpu_bf16 and FUSED and not torch.compiler.is_compiling():
        padding = [[0, 0], [0, 0]] if transposed else [[0, 0]]  # (output_)padding
        return FUSED[transposed].default(x, weight, bias, *padding, [stride] * 2, [1, 1], 1,
                                         "relu", [], "")
    out = (F.conv_transpose2d if transposed else F.conv2d)(x, weight, bias, stride=stride)
    return out.relu_() if relu else out


def relu_backward(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """grad * (out > 0); over flat views when both are channels_last (one contiguous run
    each: up to 2x faster than the 4-D op for bf16 here)."""
    dense = [t.dim() == 4 and t.is_contiguous(memory_format=torch.channels_last)
             for t in (grad, out)]
    if not all(dense):
        return torch.ops.aten.threshold_backward(grad, out, 0)
    flat = torch.ops.aten.threshold_backward(grad.permute(0, 2, 3, 1).reshape(-1),
                                             out.permute(0, 2, 3, 1).reshape(-1), 0)
    return flat.view(grad.permute(0, 2, 3, 1).shape).permute(0, 3, 1, 2)


def bias_grad(grad: torch.Tensor) -> torch.Tensor:
    """grad [N, C, H, W] summed over (N, H, W). For a few channels-last channels (the
    decoder's RGB output) rows of 64 pixels are summed first: the plain reduction, 3 values
    wide, ran 3x slower (bf16, [2500, 3, 64, 64]: 31 -> 9 ms)."""
    channels = grad.shape[1]
    rows = 64 * channels
    if (channels < 16 and grad.is_contiguous(memory_format=torch.channels_last)
            and grad.numel() % rows == 0):
        return grad.permute(0, 2, 3, 1).reshape(-1, rows).sum(0).view(64, channels).sum(0)
    return grad.sum((0, 2, 3))


class _Conv(torch.autograd.Function):
    """`conv_act(x, weight, bias, stride, transposed, relu)`; the backward takes the ReLU
    mask from the saved output and the gradients from oneDNN's conv backward."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
                stride: int, transposed: bool, relu: bool) -> torch.Tensor:
        out = conv_act(x, weight, bias, stride, transposed, relu)
        ctx.save_for_backward(x, weight, out if relu else None)
        ctx.stride, ctx.transposed = stride, transposed
        return out

    @classmethod
    def backward(cls, ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, weight, out = ctx.saved_tensors
        if out is not None:
            grad = relu_backward(grad, out)
        return *cls.conv_grads(ctx, grad, x, weight, ctx.needs_input_grad[:3]), None, None, None

    @staticmethod
    def conv_grads(ctx: Any, grad: torch.Tensor, x: torch.Tensor, weight: torch.Tensor,
                   needs: tuple[bool, ...]) -> tuple[torch.Tensor | None, ...]:
        """Gradients of (x, weight, bias) where `needs` says so."""
        return torch.ops.aten.convolution_backward(
            grad, x, weight, [0], [ctx.stride] * 2, [0, 0], [1, 1], ctx.transposed, [0, 0], 1,
            list(needs))


class _TransposedConv(_Conv):
    """The bias gradient as a plain sum: asked for it too, PyTorch's oneDNN backward for
    transposed convs ran the weight gradient 2-3x slower (the decoder's layers, bf16,
    channels_last, batch 500)."""

    @staticmethod
    def conv_grads(ctx: Any, grad: torch.Tensor, x: torch.Tensor, weight: torch.Tensor,
                   needs: tuple[bool, ...]) -> tuple[torch.Tensor | None, ...]:
        grad_x, grad_weight = _Conv.conv_grads(ctx, grad, x, weight, (*needs[:2], False))[:2]
        return grad_x, grad_weight, bias_grad(grad) if needs[2] else None


class _PatchGradConv(_Conv):
    """The weight gradient as one matmul over the patches.

    For a conv with a small output (the encoder's last: 6x6 -> 2x2) oneDNN's backward-weights
    kernel ran at ~6% of the bf16 matmul peak, 3-4x slower than unfold + matmul.
    """

    @staticmethod
    def conv_grads(ctx: Any, grad: torch.Tensor, x: torch.Tensor, weight: torch.Tensor,
                   needs: tuple[bool, ...]) -> tuple[torch.Tensor | None, ...]:
        grad_x = grad_weight = None
        if needs[0]:
            grad_x = _Conv.conv_grads(ctx, grad, x, weight, (True, False, False))[0]
        if needs[1]:  # patches [N, h, w, C, k, k] -> [N h w, C k k]
            out, k = weight.shape[0], weight.shape[-1]
            patches = x.permute(0, 2, 3, 1).unfold(1, k, ctx.stride).unfold(2, k, ctx.stride)
            patches = patches.reshape(-1, weight[0].numel())
            grad_rows = grad.permute(0, 2, 3, 1).reshape(-1, out)  # [N h w, out]
            grad_weight = (grad_rows.t() @ patches).view_as(weight)
        return grad_x, grad_weight, bias_grad(grad) if needs[2] else None


class _ConvAct:
    """Mixin for nn.Conv2d / nn.ConvTranspose2d (stride s, no padding): the conv, then ReLU
    if `relu`, through `function`, in the autocast dtype when autocast is on."""

    function: type[_Conv]

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int,
                 relu: bool = False) -> None:
        super().__init__(in_channels, out_channels, kernel_size,  # type: ignore[call-arg]
                         stride=stride)
        self.relu = relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        device = x.device.type
        dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else x.dtype
        with torch.autocast(device, enabled=False):
            return self.function.apply(x.to(dtype), self.weight.to(dtype), self.bias.to(dtype),
                                       self.stride[0], self.transposed, self.relu)


class Conv2d(_ConvAct, nn.Conv2d):
    """nn.Conv2d (stride s, no padding), followed by ReLU if `relu`."""

    function = _Conv


class PatchGradConv2d(Conv2d):
    """Conv2d with the patch-matmul weight gradient: for convs with a few output positions."""

    function = _PatchGradConv


class TransposedConv2d(_ConvAct, nn.ConvTranspose2d):
    """nn.ConvTranspose2d (stride s, no padding), followed by ReLU if `relu`."""

    function = _TransposedConv
