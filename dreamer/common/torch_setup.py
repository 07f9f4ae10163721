"""Torch set-up shared by every trainer: device, precision, the optimiser, and the error a
run stops with when its updates stay non-finite."""
from __future__ import annotations

from typing import Any, Iterable

import torch

from dreamer.common.config import ConfigError
from models import kernels


class NonFiniteError(RuntimeError):
    """Too many consecutive updates had non-finite losses or gradients."""


def resolve_device(name: str) -> torch.device:
    """'auto' -> cuda if available, else cpu."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} but CUDA is not available; use --device cpu")
    return torch.device(name)


def fast_bf16(device: torch.device) -> bool:
    """Whether bf16 autocast runs on fast kernels on `device`: a CUDA GPU with bf16, or a
    CPU whose oneDNN has bf16 (AVX-512 or AMX; on AVX2 alone bf16 is slower than fp32)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return device.type == "cpu" and kernels.CPU_BF16


def resolve_precision(name: str, device: torch.device) -> str:
    """'auto' -> 'bf16' where `fast_bf16(device)`, else '32'; '32' and 'bf16' unchanged."""
    if name == "auto":
        return "bf16" if fast_bf16(device) else "32"
    return name


def slow_bf16_warning(precision: str, device: torch.device) -> str | None:
    """The line to print when `precision` is bf16 on a device without fast bf16 kernels
    (on an AVX2-only CPU a bf16 matmul is tens of times slower than fp32), else None."""
    if precision == "bf16" and not fast_bf16(device):
        return (f"warning: precision=bf16 on {device.type} without fast bf16 kernels "
                f"(on CPU: no AVX-512/AMX): slower than --precision 32 or auto")
    return None


def make_adam(params: Iterable[Any], lr: float, eps: float = 1e-8,
              weight_decay: float = 0.0) -> torch.optim.Adam:
    """Adam (L2 `weight_decay` as torch's) with the fused kernel (one kernel for all
    tensors, not a loop) where this torch build has it for the parameters' device."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, eps=eps, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, eps=eps, weight_decay=weight_decay)
