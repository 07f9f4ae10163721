import torch

from dreamer.common import torch_setup
from models import kernels


def test_bf16_warns_only_where_the_cpu_lacks_fast_bf16(monkeypatch):
    cpu = torch.device("cpu")
    monkeypatch.setattr(kernels, "CPU_BF16", False)  # an AVX2-only CPU
    assert torch_setup.resolve_precision("auto", cpu) == "32"
    warning = torch_setup.slow_bf16_warning("bf16", cpu)
    assert warning is not None and "precision=bf16 on cpu" in warning
    assert torch_setup.slow_bf16_warning("32", cpu) is None
    monkeypatch.setattr(kernels, "CPU_BF16", True)  # AVX-512-BF16 or AMX
    assert torch_setup.resolve_precision("auto", cpu) == "bf16"
    assert torch_setup.slow_bf16_warning("bf16", cpu) is None
