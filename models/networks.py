"""Dreamer's networks: the conv encoder and decoder, dense heads and the action head.

Images enter as float tensors [..., 3, 64, 64] in [-0.5, 0.5]; leading dims are flattened
for the convolutions and restored after.
"""
from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F


ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh, "softplus": nn.Softplus}


def glorot_(module: nn.Module) -> nn.Module:
    """TF/Keras initialisation (Glorot-uniform weights, zero biases), as in danijar/dreamer.

    PyTorch's default init is smaller and, stacked over the conv nets, slows early learning.
    """
    for layer in module.modules():
        if isinstance(layer, (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(layer.weight)
            nn.init.zeros_(layer.bias)
    return module


def mlp(inp: int, units: int, layers: int, out: int, act: str = "elu") -> nn.Sequential:
    """`layers` hidden layers of `units` with activation `act`, then a linear output."""
    modules: list[nn.Module] = []
    for _ in range(layers):
        modules += [nn.Linear(inp, units), ACTIVATIONS[act]()]
        inp = units
    modules.append(nn.Linear(inp, out))
    return glorot_(nn.Sequential(*modules))


class ConvEncoder(nn.Module):
    """[..., 3, 64, 64] image -> [..., 32 * depth] embedding: 4 convs (kernel 4, stride 2,
    ReLU) to a [8 * depth, 2, 2] map, flattened."""

    def __init__(self, depth: int = 32) -> None:
        super().__init__()
        self.net = glorot_(nn.Sequential(
            nn.Conv2d(3, depth, 4, stride=2), nn.ReLU(),
            nn.Conv2d(depth, 2 * depth, 4, stride=2), nn.ReLU(),
            nn.Conv2d(2 * depth, 4 * depth, 4, stride=2), nn.ReLU(),
            nn.Conv2d(4 * depth, 8 * depth, 4, stride=2), nn.ReLU()))
        self.embed_size = 32 * depth

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        batch = image.shape[:-3]
        x = self.net(image.reshape(-1, *image.shape[-3:]))
        return x.reshape(*batch, self.embed_size)


class ConvDecoder(nn.Module):
    """[..., feat] -> [..., 3, 64, 64] image mean: a linear layer to a [32 * depth, 1, 1]
    map, then 4 transposed convs (kernels 5, 5, 6, 6, stride 2, ReLU between)."""

    def __init__(self, feat_size: int, depth: int = 32) -> None:
        super().__init__()
        self.depth = depth
        self.linear = nn.Linear(feat_size, 32 * depth)
        self.net = nn.Sequential(
            nn.ConvTranspose2d(32 * depth, 4 * depth, 5, stride=2), nn.ReLU(),
            nn.ConvTranspose2d(4 * depth, 2 * depth, 5, stride=2), nn.ReLU(),
            nn.ConvTranspose2d(2 * depth, depth, 6, stride=2), nn.ReLU(),
            nn.ConvTranspose2d(depth, 3, 6, stride=2))
        glorot_(self)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        batch = feat.shape[:-1]
        x = self.linear(feat.reshape(-1, feat.shape[-1])).reshape(-1, 32 * self.depth, 1, 1)
        return self.net(x).reshape(*batch, 3, 64, 64)


class DenseHead(nn.Module):
    """[..., inp] -> [...] mean of a unit-variance Normal (reward and value heads)."""

    def __init__(self, inp: int, units: int, layers: int) -> None:
        super().__init__()
        self.net = mlp(inp, units, layers, 1)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.net(feat).squeeze(-1)


class TanhNormal:
    """A Normal(mean, std) squashed by tanh; all tensors [..., action_dim], fp32."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean, self.std = mean, std

    def _sample(self, shape: tuple[int, ...] = ()) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised actions [*shape, ..., A] in (-1, 1) and their tanh-corrected
        log-densities [*shape, ...] (summed over action dims)."""
        noise = torch.randn(shape + self.mean.shape, dtype=self.mean.dtype,
                            device=self.mean.device)
        raw = self.mean + self.std * noise
        log_prob = (-0.5 * noise.square() - self.std.log() - 0.5 * math.log(2 * math.pi)
                    - 2.0 * (math.log(2.0) - raw - F.softplus(-2.0 * raw)))
        return torch.tanh(raw), log_prob.sum(-1)

    def rsample(self) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action in (-1, 1) and its log-density [...] (summed over dims)."""
        return self._sample()

    def mode(self) -> torch.Tensor:
        """tanh(mean): the squashed mean (not the mode of the squashed density)."""
        return torch.tanh(self.mean)

    def sample_mode(self, samples: int = 100) -> torch.Tensor:
        """Dreamer's evaluation action (danijar/dreamer `SampleDist.mode`): of `samples`
        draws, the one with the highest tanh-corrected density, per batch element [..., A].

        The squashed density piles up near +-1 when the std is large, so this is close to
        bang-bang unless the std is small; with a small std it is close to tanh(mean).
        """
        actions, log_prob = self._sample((samples,))
        best = log_prob.argmax(0)  # [...]
        index = best[None, ..., None].expand(1, *actions.shape[1:])
        return actions.gather(0, index)[0]

    def entropy(self) -> torch.Tensor:
        """A one-sample estimate of the entropy [...] (no closed form for the tanh-normal)."""
        return -self.rsample()[1]


class ActionHead(nn.Module):
    """[..., feat] -> TanhNormal over actions (Dreamer's tanh_normal head).

    mean = mean_scale * tanh(raw_mean / mean_scale); std = softplus(raw + s0) + min_std with
    s0 chosen so that the initial std is `init_std`.
    """

    def __init__(self, inp: int, action_dim: int, units: int, layers: int,
                 init_std: float = 5.0, min_std: float = 1e-4, mean_scale: float = 5.0) -> None:
        super().__init__()
        self.net = mlp(inp, units, layers, 2 * action_dim)
        self.raw_init_std = math.log(math.expm1(init_std))
        self.min_std, self.mean_scale = min_std, mean_scale

    def forward(self, feat: torch.Tensor) -> TanhNormal:
        mean, std = self.net(feat).float().chunk(2, -1)
        mean = self.mean_scale * torch.tanh(mean / self.mean_scale)
        std = F.softplus(std + self.raw_init_std) + self.min_std
        return TanhNormal(mean, std)
