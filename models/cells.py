"""The RSSM's deterministic path: a cell h' = cell(x, h) behind one small interface.

Every cell maps an input x [B, input_size] (the embedded previous stochastic state and
action) and the deterministic state h [B, size] to the next h [B, size], in fp32.
`models.registry.make_cell` picks the implementation by name (`config.cell`).
"""
from __future__ import annotations

import torch
from torch import nn


class DeterministicCell(nn.Module):
    """Interface: `size` (dims of h), `forward(x, h) -> h'`, `stats() -> dict` (costs)."""

    size: int

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def stats(self) -> dict[str, float]:
        """Cost counters since the last call (e.g. ODE function evaluations); resets them."""
        return {}


class GRUCell(DeterministicCell):
    """Dreamer's deterministic path: a standard GRU cell."""

    def __init__(self, input_size: int, size: int) -> None:
        super().__init__()
        self.size = size
        self.gru = nn.GRUCell(input_size, size)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        return self.gru(x, h).float()
