"""Models of the simulation study's pendulum experiments (Section 5.2 (a), (b)).

`HNN` (Greydanus et al. 2019): a learned scalar H = MLP(q, p) (tanh, orthogonal weights,
output without bias, as greydanus/hamiltonian-nn's MLP) whose symplectic gradient
(dH/dp, -dH/dq) is the vector field. `LatentModel`: an optional autoencoder (the NODA
authors' / HNN's residual MLP autoencoder, ReLU) around a latent transition:

    kind "noda":   z' = ODESolve(MLP field, z, [0, tau])              (NODA)
    kind "noda_h": z' = ODESolve(Hamiltonian field + force, z, tau)   (models.ode.HamiltonianField)
    kind "ae":     z' = MLP(z), the field's very network, called once (AE)
    kind "hnn":    z' = ODESolve(HNN, z, tau), or z + tau * HNN(z) (`euler=True`: PixelHNN)

The pendulum has no action: the fields get an empty [B, 0] input.
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from models.networks import mlp
from models.noda import ResidualMLP
from models.ode import HamiltonianField, MLPField, ODECell, init_field

KINDS = ("noda", "noda_h", "ae", "hnn")


class HNN(nn.Module):
    """H = MLP(x), x [B, 2K] = (q, p); forward(x) -> (dH/dp, -dH/dq) [B, 2K]."""

    def __init__(self, dim: int, hidden: int, layers: int = 2, act: str = "tanh") -> None:
        super().__init__()
        self.energy = init_field(mlp(dim, hidden, layers, 1, act), "orthogonal")

    def hamiltonian(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, 2K] -> H [B]."""
        return self.energy(x).squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        create_graph = torch.is_grad_enabled()  # no graph kept at evaluation (no_grad)
        with torch.enable_grad():
            u = x if x.requires_grad else x.detach().requires_grad_(True)
            grad = torch.autograd.grad(self.hamiltonian(u).sum(), u,
                                       create_graph=create_graph)[0]
        dq, dp = grad.chunk(2, -1)
        return torch.cat([dp, -dq], -1)


class HNNField(nn.Module):
    """An HNN as an `ODECell` field: condition(x) is unused, forward(h, context) = HNN(h)."""

    def __init__(self, hnn: HNN) -> None:
        super().__init__()
        self.hnn = hnn

    def condition(self, x: torch.Tensor) -> None:
        return None

    def forward(self, h: torch.Tensor, context: None) -> torch.Tensor:
        return self.hnn(h)


class PlainTransition(nn.Module):
    """AE: z' = net(z, net.condition(empty)) with an `MLPField` network."""

    def __init__(self, net: MLPField) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.net(z, self.net.condition(x))


class LatentModel(nn.Module):
    """x [B, obs] -> z = f(x) [B, 2K] -> z' -> x' = g(z') [B, obs]; `ae_hidden = 0`: no
    autoencoder (f = g = identity, obs = 2K). `field_hidden`: the field's (or H's) width."""

    def __init__(self, kind: str, obs_dim: int, latent: int, ae_hidden: int, ae_layers: int,
                 field_hidden: int, tau: float, method: str = "dopri5", tol: float = 1e-7,
                 euler: bool = False) -> None:
        super().__init__()
        if kind not in KINDS:
            raise ValueError(f"unknown model {kind!r}; allowed: {', '.join(KINDS)}")
        self.kind, self.latent, self.tau, self.euler = kind, latent, tau, euler
        if ae_hidden:
            self.encoder: nn.Module = ResidualMLP(obs_dim, ae_hidden, ae_layers, latent)
            self.decoder: nn.Module = ResidualMLP(latent, ae_hidden, ae_layers, obs_dim)
        else:
            self.encoder, self.decoder = nn.Identity(), nn.Identity()
        make: dict[str, Callable[[], nn.Module]] = {
            "noda": lambda: MLPField(latent, 0, field_hidden, 2, "tanh", init="orthogonal"),
            "ae": lambda: MLPField(latent, 0, field_hidden, 2, "tanh", init="orthogonal"),
            "noda_h": lambda: HamiltonianField(latent // 2, 0, field_hidden, 2, "tanh",
                                               init="orthogonal"),
            "hnn": lambda: HNNField(HNN(latent, field_hidden)),
        }
        field = make[kind]()
        self.field = field
        self.transition: nn.Module = (PlainTransition(field) if kind == "ae" else
                                      ODECell(field, latent, tau, method, 1, tol, tol))

    def vector_field(self, z: torch.Tensor) -> torch.Tensor:
        """dz/dt [B, 2K] at z [B, 2K] (AE: its MLP's output, not a field)."""
        empty = z.new_zeros(z.shape[0], 0)
        return self.field(z, self.field.condition(empty))

    def next_latent(self, z: torch.Tensor) -> torch.Tensor:
        if self.kind == "hnn" and self.euler:
            return z + self.tau * self.vector_field(z)
        return self.transition(z.new_zeros(z.shape[0], 0), z)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The predicted next observation x' [B, obs] from x [B, obs]."""
        return self.decoder(self.next_latent(self.encoder(x)))


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def match_width(build: Callable[[int], nn.Module], target: int, low: int = 2,
                high: int = 1024) -> int:
    """The largest width w in [low, high] with parameter_count(build(w)) <= target (counts
    grow with w): the parity rule of the paper (NODA's count = AE's <= HNN's)."""
    best = low
    while low <= high:
        mid = (low + high) // 2
        if parameter_count(build(mid)) <= target:
            best, low = mid, mid + 1
        else:
            high = mid - 1
    return best
