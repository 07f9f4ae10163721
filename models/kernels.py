"""Fast CPU kernels for the conv nets, swapped in after construction (`kernels` key).

The networks (`models/networks.py`) are plain torch layers. `use_kernels(module, mode, ...)`
replaces, in place, each conv of an `nn.Sequential` (and the `nn.ReLU` after it, if any) by
one `FastConv` holding the same Parameter objects under the same names, so the state_dict
keys, the initialisation and the outputs are those of the plain layers (tested), and a
checkpoint saved with either setting loads with the other. What each kernel replaces, and
why (found by profiling the world-model update on a CPU with AMX, bf16, channels_last;
`make bench` times the two settings side by side):

- conv + ReLU: in bf16 on CPU one oneDNN kernel with ReLU as a post-op (the
  `mkldnn::_convolution_pointwise` ops Inductor emits) instead of the conv and a second
  pass over its output; the backward takes the ReLU mask over flat views of channels-last
  memory (the 4-D op is slower there).
- transposed convs: the bias gradient as a plain sum (asked for it, oneDNN's backward ran
  the weight gradient several times slower); for a few channels (the decoder's RGB
  output) rows of 64 pixels are summed first (a reduction a few values wide is slow).
- convs with at most 4 output positions (the encoder's last, 6x6 -> 2x2): the weight
  gradient as one matmul over the patches (oneDNN's backward-weights kernel is slow for
  so few positions).
- a transposed conv of a 1x1 input (the decoder's first): the matmul it is, with bias and
  ReLU, its output columns in (k, k, channels) order, so the result is channels-last
  without a layout pass (oneDNN's transposed conv is far slower for the same FLOPs).

The functions run in the autocast dtype when autocast is on (autocast does not reach into
custom autograd functions); the parameters keep their fp32 gradients. `FlopCounterMode`
counts the fused ops as the convs they compute.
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

# Whether this CPU runs bf16 on oneDNN's fast kernels: AVX-512 (BW, VL, DQ), AMX or
# AVX-NE-CONVERT. Elsewhere (e.g. AVX2 only) bf16 matmuls and convs take reference kernels,
# many times slower than fp32, and the fused op below raises.
CPU_BF16 = torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
FUSED_BF16 = bool(FUSED) and CPU_BF16


def conv_act(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, stride: int,
             transposed: bool, relu: bool) -> torch.Tensor:
    """relu(conv(x)) (or conv(x)), no padding; one oneDNN kernel for bf16 on CPU (in fp32 the
    fused kernel gained nothing, and for a transposed conv it was slower). Under torch.compile the plain ops: Inductor fuses them itself."""
    cpu_bf16 = x.device.type == "cpu" and x.dtype == torch.bfloat16
    if relu and cpu_bf16 and FUSED_BF16 and not torch.compiler.is_compiling():
        padding = [[0, 0], [0, 0]] if transposed else [[0, 0]]  # (output_)padding
        return FUSED[transposed].default(x, weight, bias, *padding, [stride] * 2, [1, 1], 1,
                                         "relu", [], "")
    out = (F.conv_transpose2d if transposed else F.conv2d)(x, weight, bias, stride=stride)
    return out.relu_() if relu else out


def relu_backward(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """grad * (out > 0); over flat views when both are channels_last (one contiguous run
    each)."""
    dense = [t.dim() == 4 and t.is_contiguous(memory_format=torch.channels_last)
             for t in (grad, out)]
    if not all(dense):
        return torch.ops.aten.threshold_backward(grad, out, 0)
    flat = torch.ops.aten.threshold_backward(grad.permute(0, 2, 3, 1).reshape(-1),
                                             out.permute(0, 2, 3, 1).reshape(-1), 0)
    return flat.view(grad.permute(0, 2, 3, 1).shape).permute(0, 3, 1, 2)


def bias_grad(grad: torch.Tensor) -> torch.Tensor:
    """grad [N, C, H, W] summed over (N, H, W). For a few channels-last channels (the
    decoder's RGB output) rows of 64 pixels are summed first: the plain reduction, a few
    values wide, is slow."""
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
    """The bias gradient as a plain sum, not from oneDNN's backward."""

    @staticmethod
    def conv_grads(ctx: Any, grad: torch.Tensor, x: torch.Tensor, weight: torch.Tensor,
                   needs: tuple[bool, ...]) -> tuple[torch.Tensor | None, ...]:
        grad_x, grad_weight = _Conv.conv_grads(ctx, grad, x, weight, (*needs[:2], False))[:2]
        return grad_x, grad_weight, bias_grad(grad) if needs[2] else None


class _PatchGradConv(_Conv):
    """The weight gradient as one matmul over the patches (for convs with a few output
    positions, where oneDNN's backward-weights kernel is slow)."""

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


KERNELS = ("auto", "torch", "cpu_fast")


def fast_kernels_wanted(mode: str, device: torch.device) -> bool:
    """Whether `mode` means the fast kernels on `device`: `auto` uses them on CPU only
    (they are written for oneDNN; on CUDA the plain layers run cuDNN's kernels)."""
    if mode not in KERNELS:
        raise ValueError(f"kernels={mode!r} is not allowed; allowed: {', '.join(KERNELS)}")
    return mode == "cpu_fast" or (mode == "auto" and device.type == "cpu")


def _point_transposed_conv(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
                           relu: bool) -> torch.Tensor:
    """conv_transpose2d of a 1x1 input [N, C, 1, 1] as one addmm: [N, out, k, k] in
    channels-last memory (columns ordered (k, k, out))."""
    _, channels, height, width = weight.shape  # [in, out, k, k]
    columns = weight.permute(0, 2, 3, 1).reshape(weight.shape[0], -1)
    out = torch.addmm(bias.repeat(height * width), x.reshape(x.shape[0], -1), columns)
    out = out.relu_() if relu else out
    return out.view(-1, height, width, channels).permute(0, 3, 1, 2)


class FastConv(nn.Module):
    """A plain conv (nn.Conv2d or nn.ConvTranspose2d: square stride, no padding, dilation
    or groups), followed by ReLU if `relu`, through the kernels above. Holds the conv's own
    `weight` and `bias` Parameters."""

    def __init__(self, conv: nn.Conv2d | nn.ConvTranspose2d, relu: bool) -> None:
        super().__init__()
        if (any(conv.padding) or conv.dilation != (1, 1) or conv.groups != 1
                or conv.stride[0] != conv.stride[1] or conv.bias is None
                or any(getattr(conv, "output_padding", (0, 0)))):
            raise ValueError(f"FastConv supports plain strided convs with bias only: {conv}")
        self.weight, self.bias = conv.weight, conv.bias
        self.stride, self.relu = conv.stride[0], relu
        self.transposed = isinstance(conv, nn.ConvTranspose2d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        device = x.device.type
        dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else x.dtype
        with torch.autocast(device, enabled=False):
            x, weight, bias = x.to(dtype), self.weight.to(dtype), self.bias.to(dtype)
            if self.transposed and x.shape[-2:] == (1, 1):
                return _point_transposed_conv(x, weight, bias, self.relu)
            if self.transposed:
                function: type[_Conv] = _TransposedConv
            else:
                positions = ((x.shape[-2] - weight.shape[-2]) // self.stride + 1) * \
                            ((x.shape[-1] - weight.shape[-1]) // self.stride + 1)
                function = _PatchGradConv if positions <= 4 else _Conv
            return function.apply(x, weight, bias, self.stride, self.transposed, self.relu)

    def extra_repr(self) -> str:
        kind = "transposed" if self.transposed else "conv"
        return f"{kind}, weight {tuple(self.weight.shape)}, stride {self.stride}, relu {self.relu}"


def use_kernels(module: nn.Module, mode: str, device: torch.device) -> bool:
    """Swap the fast kernels into `module` in place if `mode` wants them on `device`.

    Each conv in an nn.Sequential becomes a FastConv; an nn.ReLU right after it becomes
    nn.Identity (the FastConv applies it). Returns whether anything was swapped.
    """
    if not fast_kernels_wanted(mode, device):
        return False
    swapped = False
    for sequential in [m for m in module.modules() if isinstance(m, nn.Sequential)]:
        for index, layer in enumerate(sequential):
            if isinstance(layer, (nn.Conv2d, nn.ConvTranspose2d)):
                relu = index + 1 < len(sequential) and isinstance(sequential[index + 1], nn.ReLU)
                sequential[index] = FastConv(layer, relu)
                if relu:
                    sequential[index + 1] = nn.Identity()
                swapped = True
    return swapped
