"""The neural-ODE deterministic path (NODA): h' = h(tau) with dh/dt = f(h, x), h(0) = h.

x (the cell input: embedded previous stochastic state and action) is held constant over
[0, tau], as the action is a generalised force over one control interval. The ODE is
solved by torchdiffeq: `odeint`, `odeint_adjoint`, or for the one-step fixed-grid
methods torchdiffeq's step of the method (see `ODECell`); `Dynamics` explains how x gets
gradients on each path.
"""
from __future__ import annotations

import time
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F
from torchdiffeq import odeint, odeint_adjoint

from models.cells import DeterministicCell
from models.networks import mlp

FIXED_STEP_METHODS = ("euler", "midpoint", "heun2", "heun3", "rk4", "explicit_adams",
                      "implicit_adams", "fixed_adams")
ADAPTIVE_METHODS = ("dopri5", "dopri8", "bosh3", "fehlberg2", "adaptive_heun")
try:  # torchdiffeq's one-step fixed-grid solvers (the Adams methods keep a history)
    from torchdiffeq._impl.fixed_grid import RK4, Euler, Heun2, Heun3, Midpoint
    ONE_STEP_SOLVERS: dict[str, type] = {"euler": Euler, "midpoint": Midpoint, "heun2": Heun2,
                                         "heun3": Heun3, "rk4": RK4}
except ImportError:  # a torchdiffeq other than the pinned one: odeint for every method
    ONE_STEP_SOLVERS = {}


def small_last_layer(net: nn.Sequential, scale: float = 0.01) -> nn.Sequential:
    """Shrink the output layer so that the field starts near zero (h' ~ h): stable start."""
    last = net[-1]
    with torch.no_grad():
        last.weight.mul_(scale)
        last.bias.zero_()
    return net


class ConditionedMLP(nn.Module):
    """MLP([s, x]) for an x held constant over an interval: the first layer's x-part is
    computed once, `context = condition(x)`, then `forward(s, context)` per evaluation.

    Initialised as one MLP over [s, x] (Glorot), with a small last layer.
    """

    def __init__(self, state_size: int, input_size: int, hidden: int, layers: int, out: int,
                 act: str) -> None:
        super().__init__()
        net = small_last_layer(mlp(state_size + input_size, hidden, layers, out, act))
        first = net[0]
        self.state_in = nn.Linear(state_size, hidden, bias=False)
        self.input_in = nn.Linear(input_size, hidden)
        with torch.no_grad():
            self.state_in.weight.copy_(first.weight[:, :state_size])
            self.input_in.weight.copy_(first.weight[:, state_size:])
            self.input_in.bias.copy_(first.bias)
        self.rest = net[1:]

    def condition(self, x: torch.Tensor) -> torch.Tensor:
        return self.input_in(x)

    def forward(self, state: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return self.rest(torch.addmm(context, state, self.state_in.weight.t()))


class MLPField(ConditionedMLP):
    """dh/dt = MLP([h, x]): h [B, size], context = condition(x [B, input_size]) -> [B, size]."""

    def __init__(self, size: int, input_size: int, hidden: int, layers: int, act: str) -> None:
        super().__init__(size, input_size, hidden, layers, size, act)


class HamiltonianField(nn.Module):
    """Hamilton's equations with a learned energy and a learned generalised force.

    h = (q, p), K dims each. dq/dt = dH/dp, dp/dt = -dH/dq + Q(q, x) [- d * dH/dp], with
    H = MLP(q, p) a scalar, Q = MLP(q, x), and the optional damping d = softplus(c) >= 0.
    With Q = 0 and no damping the flow conserves H.
    """

    def __init__(self, dof: int, input_size: int, hidden: int, layers: int, act: str,
                 damping: bool = False) -> None:
        super().__init__()
        self.energy = mlp(2 * dof, hidden, layers, 1, act)
        self.force = ConditionedMLP(dof, input_size, hidden, layers, dof, act)
        self.damping = nn.Parameter(torch.full((dof,), -3.0)) if damping else None

    def condition(self, x: torch.Tensor) -> torch.Tensor:
        return self.force.condition(x)

    def forward(self, h: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        create_graph = torch.is_grad_enabled() and h.requires_grad  # else: acting, or the
        with torch.enable_grad():  # adjoint's forward pass, where no graph is kept
            u = h if create_graph else h.detach().requires_grad_(True)
            grad = torch.autograd.grad(self.energy(u).sum(), u,
                                       create_graph=create_graph)[0]
        dh_dq, dh_dp = grad.chunk(2, -1)
        dp = -dh_dq + self.force(h[..., :h.shape[-1] // 2], context).to(h.dtype)
        if self.damping is not None:
            dp = dp - F.softplus(self.damping) * dh_dp
        return torch.cat([dh_dp, dp], -1)


class Dynamics(nn.Module):
    """dh/dt = field(h, x) for torchdiffeq with x held constant; counts evaluations.

    With `context` bound (direct backprop) the ODE state is h and autograd reaches x
    through the context, computed once per interval. With `x = None` (adjoint) the state
    is y = (h, x) with dx/dt = 0: the adjoint only returns gradients for the state and the
    parameters, so x must be part of the state.
    """

    def __init__(self, field: nn.Module, size: int) -> None:
        super().__init__()
        self.field, self.size = field, size
        self.context: torch.Tensor | None = None  # field.condition(x) on the direct path
        self.nfe = 0

    def forward(self, t: torch.Tensor, y: torch.Tensor, perturb: Any = None) -> torch.Tensor:
        """dy/dt at y; t and torchdiffeq's `perturb` (for fields discontinuous in t) are
        unused: the field is autonomous."""
        self.nfe += 1
        if self.context is not None:
            return self.field(y, self.context).to(y.dtype)
        h, x = y[..., :self.size], y[..., self.size:]
        dh = self.field(h, self.field.condition(x)).to(y.dtype)
        return torch.cat([dh, torch.zeros_like(x)], -1)


class ODECell(DeterministicCell):
    """h' = ODESolve(field, h, [0, tau]) with x held constant; same interface as GRUCell.

    `method` is any torchdiffeq method; fixed-step ones take `steps` steps of tau / steps,
    adaptive ones use `rtol`/`atol`. `adjoint` integrates gradients backwards in time
    (O(1) memory in the number of steps, usually slower).

    Without the adjoint, the one-step fixed-grid methods (rk4, euler, midpoint, heun2/3) run
    torchdiffeq's step of the method over the grid, the loop `odeint` runs for them, without
    its per-call work (input normalisation, time checks, the solution buffer and its
    backward): ~0.25 ms of forward and backward per call at 16 rows, and the RSSM calls the
    cell once per step (47 times per cpu-preset update). The result is odeint's to the bit
    (test).
    """

    def __init__(self, field: nn.Module, size: int, tau: float = 1.0, method: str = "rk4",
                 steps: int = 1, rtol: float = 1e-3, atol: float = 1e-4,
                 adjoint: bool = False) -> None:
        super().__init__()
        if method not in FIXED_STEP_METHODS + ADAPTIVE_METHODS:
            raise ValueError(f"unknown ODE method {method!r}; allowed: "
                             f"{', '.join(FIXED_STEP_METHODS + ADAPTIVE_METHODS)}")
        self.size = size
        self.dynamics = Dynamics(field, size)
        self.register_buffer("times", torch.tensor([0.0, tau]), persistent=False)
        self.register_buffer("fractions", torch.linspace(0.0, 1.0, steps + 1), persistent=False)
        self.solver: dict[str, Any] = {"method": method, "rtol": rtol, "atol": atol}
        if method in FIXED_STEP_METHODS:  # `steps` equal steps of tau / steps
            self.solver["options"] = {"grid_constructor": self._grid}
        self.adjoint = adjoint
        self.stepper = (ONE_STEP_SOLVERS[method](func=None, y0=torch.empty(0), atol=atol)
                        if method in ONE_STEP_SOLVERS and not adjoint else None)
        self._calls, self._seconds = 0, 0.0

    @classmethod
    def from_config(cls, config: Any, input_size: int) -> "ODECell":
        """Build from the `ode_*` keys; `ode_dof` = K > 0 sets the state size to 2K."""
        size = 2 * config.ode_dof if config.ode_dof else config.deter
        fields = {
            "mlp": lambda: MLPField(size, input_size, config.ode_hidden, config.ode_layers,
                                    config.ode_act),
            "hamiltonian": lambda: HamiltonianField(size // 2, input_size, config.ode_hidden,
                                                    config.ode_layers, config.ode_act,
                                                    config.ode_damping),
        }
        return cls(fields[config.ode_field](), size, config.ode_tau, config.ode_method,
                   config.ode_steps, config.ode_rtol, config.ode_atol, config.ode_adjoint)

    def _grid(self, func: Any, y0: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The fixed-step time grid from t[0] to t[-1] (torchdiffeq's `grid_constructor`:
        the same grid as `step_size`, without its per-call arange, ceil and host sync)."""
        return t[0] + (t[-1] - t[0]) * self.fractions

    def _fixed_grid(self, h: torch.Tensor) -> torch.Tensor:
        """h(tau) by `steps` steps of the method (torchdiffeq's `_step_func`, as in odeint)."""
        grid = self._grid(self.dynamics, h, self.times)
        for t0, t1 in zip(grid[:-1], grid[1:]):
            h = h + self.stepper._step_func(self.dynamics, t0, t1 - t0, t1, h)[0]
        return h

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        start = time.perf_counter()
        if self.adjoint:
            y0 = torch.cat([h, x.to(h.dtype)], -1)  # x may be bf16 under autocast
            h = odeint_adjoint(self.dynamics, y0, self.times, **self.solver)[-1][..., :self.size]
        else:
            self.dynamics.context = self.dynamics.field.condition(x)
            h = (self._fixed_grid(h) if self.stepper is not None
                 else odeint(self.dynamics, h, self.times, **self.solver)[-1])
            self.dynamics.context = None
        self._calls += 1
        self._seconds += time.perf_counter() - start
        return h

    def stats(self) -> dict[str, float]:
        """Mean function evaluations (with the adjoint, backward ones too) and milliseconds of
        forward integration per RSSM step since the last call."""
        calls = max(self._calls, 1)
        out = {"ode_nfe": self.dynamics.nfe / calls, "ode_ms": 1000 * self._seconds / calls}
        self.dynamics.nfe, self._calls, self._seconds = 0, 0, 0.0
        return out
