"""The neural-ODE deterministic path (NODA): h' = u(tau) with du/dt = f(u, x).

x (the cell input: embedded previous stochastic state and action) is held constant over
[0, tau], as the action is a generalised force over one control interval. What evolves
(`ode_initial`): `state`, u(0) = h (the previous deterministic state); or `input`,
u(0) = h + Linear(x), the reading of the paper's appendix ("the input compact state ...
evolves by going through the ODE network") and of the authors' `ODENet.py`, which lifts
the input linearly into the ODE state. h is added there because the RSSM's deterministic
path is its memory: with u(0) = Linear(x) alone, h_t would depend on the last stochastic
sample and action only, and the RSSM would no longer be recurrent. The ODE is
solved by torchdiffeq (`odeint`, `odeint_adjoint`) or, with `ode_backend: native`, by the
project's own loops where it has them: `models.dopri5` for dopri5, torchdiffeq's step of
the method for the one-step fixed-grid methods (see `ODECell`); `Dynamics` explains how x
gets gradients on each path.
"""
from __future__ import annotations

import contextlib
import time
from typing import Any, Iterator

import torch
from torch import nn
from torch.nn import functional as F
from torchdiffeq import odeint, odeint_adjoint

from models.cells import DeterministicCell
from models.dopri5 import dopri5
from models.networks import glorot_, mlp

SMOOTH_ACTIVATIONS = ("tanh", "softplus")
FIXED_STEP_METHODS = ("euler", "midpoint", "heun2", "heun3", "rk4", "explicit_adams",
                      "implicit_adams", "fixed_adams")
ADAPTIVE_METHODS = ("dopri5", "dopri8", "bosh3", "fehlberg2", "adaptive_heun")
METHODS = FIXED_STEP_METHODS + ADAPTIVE_METHODS  # the one list config validation reads
INITIAL_STATES = ("state", "input")
BACKENDS = ("native", "torchdiffeq", "torchode")  # `ode_backend`; see ODECell
TORCHODE_METHODS = ("dopri5",)  # torchode's adaptive Dopri5 (per-sample step sizes)
try:  # torchdiffeq's one-step fixed-grid solvers (the Adams methods keep a history)
    from torchdiffeq._impl.fixed_grid import RK4, Euler, Heun2, Heun3, Midpoint
    ONE_STEP_SOLVERS: dict[str, type] = {"euler": Euler, "midpoint": Midpoint, "heun2": Heun2,
                                         "heun3": Heun3, "rk4": RK4}
except ImportError:  # a torchdiffeq other than the pinned one: odeint for every method
    ONE_STEP_SOLVERS = {}


FIELD_INITS = ("glorot_small", "orthogonal")


def init_field(net: nn.Sequential, init: str, scale: float = 0.01) -> nn.Sequential:
    """Initialise a field MLP built by `mlp` (Glorot weights, zero biases).

    glorot_small: the output layer shrunk by `scale`, so that the field starts near zero
    (h' ~ h over the interval): a stable start at tau = 1.
    orthogonal: as the NODA authors' field (NODA_tianshou `NODA.py`): orthogonal weights,
    zero biases, and an output layer without bias.
    """
    if init not in FIELD_INITS:
        raise ValueError(f"unknown field init {init!r}; allowed: {', '.join(FIELD_INITS)}")
    if init == "glorot_small":
        with torch.no_grad():
            net[-1].weight.mul_(scale)
            net[-1].bias.zero_()
        return net
    net[-1] = nn.Linear(net[-1].in_features, net[-1].out_features, bias=False)
    for layer in net:
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)
    return net


class ConditionedMLP(nn.Module):
    """MLP([s, x]) for an x held constant over an interval: the first layer's x-part is
    computed once, `context = condition(x)`, then `forward(s, context)` per evaluation.

    Initialised as one MLP over [s, x] by `init_field` (`init`: glorot_small | orthogonal).
    """

    def __init__(self, state_size: int, input_size: int, hidden: int, layers: int, out: int,
                 act: str, init: str = "glorot_small") -> None:
        super().__init__()
        net = init_field(mlp(state_size + input_size, hidden, layers, out, act), init)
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

    def __init__(self, size: int, input_size: int, hidden: int, layers: int, act: str,
                 init: str = "glorot_small") -> None:
        super().__init__(size, input_size, hidden, layers, size, act, init)


class HamiltonianField(nn.Module):
    """Hamilton's equations with a learned energy and a learned generalised force.

    h = (q, p), K dims each. dq/dt = dH/dp, dp/dt = -dH/dq + Q(q, x) [- d * dH/dp], with
    H = MLP(q, p) a scalar, Q = MLP(q, x), and the optional damping d = softplus(c) >= 0.
    With Q = 0 and no damping the flow conserves H.

    `act` must have a non-zero second derivative (tanh, softplus): the field is dH/du, so
    with ELU or ReLU it would be piecewise constant in u. Both networks are initialised
    by `init_field`, so with glorot_small the field starts near zero like the MLP field.
    """

    def __init__(self, dof: int, input_size: int, hidden: int, layers: int, act: str,
                 damping: bool = False, init: str = "glorot_small") -> None:
        super().__init__()
        if act not in SMOOTH_ACTIVATIONS:
            raise ValueError(f"ode_act={act!r} has no curvature (dH/du would be piecewise "
                             f"constant); allowed for the Hamiltonian field: "
                             f"{', '.join(SMOOTH_ACTIVATIONS)}")
        self.energy = init_field(mlp(2 * dof, hidden, layers, 1, act), init)
        self.force = ConditionedMLP(dof, input_size, hidden, layers, dof, act, init)
        self.damping = nn.Parameter(torch.full((dof,), -3.0)) if damping else None

    def condition(self, x: torch.Tensor) -> torch.Tensor:
        return self.force.condition(x)

    def forward(self, h: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        # With grad enabled the graph of dH/du is kept even if h needs no grad (the zero
        # initial state of a sequence): the energy net's parameters need it. Without grad
        # (acting, the adjoint's forward pass) dH/du is computed and no graph is kept.
        create_graph = torch.is_grad_enabled()
        with torch.enable_grad():
            u = h if create_graph and h.requires_grad else h.detach().requires_grad_(True)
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
        self.scale: torch.Tensor | None = None  # [B, 1] per-sample interval (None: 1)
        self.probe: torch.Tensor | None = None  # regularised solve: Hutchinson's noise [B, size]
        self.regularised = False  # the state is (h, kinetic, jacobian): see `regularised_rate`
        self.nfe = 0

    def forward(self, t: torch.Tensor, y: torch.Tensor, perturb: Any = None) -> torch.Tensor:
        """dy/dt at y; t and torchdiffeq's `perturb` (for fields discontinuous in t) are
        unused: the field is autonomous. With `scale` set, the field is multiplied by it per
        sample: integrating dh/ds = dt f(h) over s in [0, tau] is integrating dh/dt = f(h)
        over [0, dt tau], so one solve serves a batch of different intervals."""
        self.nfe += 1
        if self.regularised:
            return self.regularised_rate(y)
        if self.context is not None:
            dh = self.field(y, self.context).to(y.dtype)
            return dh if self.scale is None else dh * self.scale
        h, x = y[..., :self.size], y[..., self.size:]
        dh = self.field(h, self.field.condition(x)).to(y.dtype)
        dh = dh if self.scale is None else dh * self.scale
        return torch.cat([dh, torch.zeros_like(x)], -1)


    def regularised_rate(self, y: torch.Tensor) -> torch.Tensor:
        """RNODE's augmented dynamics (Finlay et al. 2020): y = (h [B, size], kinetic [B, 1],
        jacobian [B, 1]); d kinetic/dt = |f|^2, d jacobian/dt = |e^T df/dh|^2 with Hutchinson's
        Gaussian probe e (`probe`, fixed over the solve): E|e^T J|^2 = |J|_F^2. Both are
        integrated with the state, by the same solver, so their integrals are the penalties.
        The Jacobian term needs a vector-Jacobian product per evaluation (a backward pass)."""
        h = y[..., :self.size]
        if self.probe is None:
            dh = self.field(h, self.context).to(y.dtype)
            dh = dh if self.scale is None else dh * self.scale
            jacobian = torch.zeros_like(dh[..., :1])
        else:
            with torch.enable_grad():
                u = h if h.requires_grad else h.detach().requires_grad_(True)
                dh = self.field(u, self.context).to(y.dtype)
                dh = dh if self.scale is None else dh * self.scale
                vjp = torch.autograd.grad(dh, u, self.probe, create_graph=True)[0]
            jacobian = vjp.square().sum(-1, keepdim=True)
        return torch.cat([dh, dh.square().sum(-1, keepdim=True), jacobian], -1)


# ODE vector fields by name (`ode_field`): builders from the config, the state size and the
# size of the input x held constant over the interval.
FIELDS: dict[str, Any] = {
    "mlp": lambda config, size, input_size: MLPField(
        size, input_size, config.ode_hidden, config.ode_layers, config.ode_act, config.ode_init),
    "hamiltonian": lambda config, size, input_size: HamiltonianField(
        size // 2, input_size, config.ode_hidden, config.ode_layers, config.ode_act,
        config.ode_damping, config.ode_init),
}


def _at_least_fp32(x: torch.Tensor) -> torch.Tensor:
    return x.float() if x.dtype in (torch.bfloat16, torch.float16) else x


class ODECell(DeterministicCell):
    """h' = ODESolve(field, h, [0, tau dt]) with x held constant; same interface as GRUCell.

    dt [B] (units of the training interval, None: 1) scales the interval per sample, by
    scaling the autonomous field (`Dynamics.scale`), so every solver and backend serves a
    batch that mixes intervals.

    `method` is any torchdiffeq method; fixed-step ones take `steps` steps of tau / steps,
    adaptive ones use `rtol`/`atol`. `adjoint` integrates gradients backwards in time
    (O(1) memory in the number of steps, usually slower).

    `backend` "torchdiffeq" calls odeint for every method: the reference. "native" (the
    default), without the adjoint: the one-step fixed-grid methods (rk4, euler, midpoint,
    heun2/3) run torchdiffeq's step of the method over the grid, the loop `odeint` runs for
    them, without its per-call work (input normalisation, time checks, the solution buffer
    and its backward), which at the RSSM's small batches is a large share of each call; the
    result is odeint's to the bit (test). dopri5 runs `models.dopri5.dopri5`: odeint's
    steps and function evaluations, its solution within the tolerance (tests), in a
    fraction of its ops. Other methods use odeint on either backend.
    """

    def __init__(self, field: nn.Module, size: int, tau: float = 1.0, method: str = "rk4",
                 steps: int = 1, rtol: float = 1e-3, atol: float = 1e-4,
                 adjoint: bool = False, initial: str = "state", input_size: int = 0,
                 backend: str = "native", reg_kinetic: float = 0.0,
                 reg_jacobian: float = 0.0) -> None:
        super().__init__()
        if backend not in BACKENDS:
            raise ValueError(f"unknown ode_backend {backend!r}; allowed: {', '.join(BACKENDS)}")
        if method not in METHODS:
            raise ValueError(f"unknown ODE method {method!r}; allowed: {', '.join(METHODS)}")
        if initial not in INITIAL_STATES:
            raise ValueError(f"unknown ode_initial {initial!r}; allowed: "
                             f"{', '.join(INITIAL_STATES)}")
        self.size = size
        self.dynamics = Dynamics(field, size)
        # initial "input": u(0) = h + Linear(x), the cell's input lifted into the state
        self.lift = glorot_(nn.Linear(input_size, size)) if initial == "input" else None
        self.register_buffer("times", torch.tensor([0.0, tau]), persistent=False)
        self.register_buffer("fractions", torch.linspace(0.0, 1.0, steps + 1), persistent=False)
        self.solver: dict[str, Any] = {"method": method, "rtol": rtol, "atol": atol}
        if method in FIXED_STEP_METHODS:  # `steps` equal steps of tau / steps
            self.solver["options"] = {"grid_constructor": self._grid}
        self.adaptive = method in ADAPTIVE_METHODS
        self.adjoint = adjoint
        native = backend == "native" and not adjoint
        self.stepper = (ONE_STEP_SOLVERS[method](func=None, y0=torch.empty(0), atol=atol)
                        if method in ONE_STEP_SOLVERS and native else None)
        self.native_dopri5 = native and method == "dopri5"
        self.torchode = None
        if backend == "torchode" and not adjoint:
            if method not in TORCHODE_METHODS:
                raise ValueError(f"ode_backend torchode runs {', '.join(TORCHODE_METHODS)}, "
                                 f"not {method!r}")
            # kept out of the module tree: its tolerances are no parameters or buffers, so a
            # state_dict is the same for every backend (a checkpoint loads with any of them)
            object.__setattr__(self, "torchode", _torchode_solver(rtol, atol))
        self.tau = float(tau)
        if (reg_kinetic or reg_jacobian) and (adjoint or self.torchode is not None):
            raise ValueError("ode_reg_kinetic / ode_reg_jacobian integrate the penalties with "
                             "the state: not with ode_adjoint or ode_backend torchode")
        self.reg_kinetic, self.reg_jacobian = float(reg_kinetic), float(reg_jacobian)
        self._penalty: torch.Tensor | float = 0.0  # the weighted penalties since `penalty()`
        self._regularising = False
        self._reg_values: list[torch.Tensor] = []  # (kinetic, jacobian) means per solve
        self._calls, self._seconds = 0, 0.0

    @classmethod
    def from_config(cls, config: Any, input_size: int) -> "ODECell":
        """Build from the `ode_*` keys; `ode_dof` = K > 0 sets the state size to 2K."""
        size = 2 * config.ode_dof if config.ode_dof else config.deter
        field = FIELDS[config.ode_field](config, size, input_size)
        return cls(field, size, config.ode_tau, config.ode_method,
                   config.ode_steps, config.ode_rtol, config.ode_atol, config.ode_adjoint,
                   config.ode_initial, input_size, config.ode_backend,
                   config.ode_reg_kinetic, config.ode_reg_jacobian)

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

    def _rate(self, h: torch.Tensor) -> torch.Tensor:
        return self.dynamics(self.times[0], h)

    def forward(self, x: torch.Tensor, h: torch.Tensor,
                dt: torch.Tensor | None = None) -> torch.Tensor:
        """h' = u(tau dt) per sample (dt [B] in units of the training interval; None: 1)."""
        start = time.perf_counter()
        self.dynamics.scale = None if dt is None else dt.to(torch.float32)[:, None]
        if self.adaptive:  # error control at rtol ~1e-7 is meaningless in bf16: fp32 here
            with torch.autocast(h.device.type, enabled=False):
                h = self._solve(_at_least_fp32(x), _at_least_fp32(h))
        else:
            h = self._solve(x, h)
        self.dynamics.scale = None
        if h.is_cuda:  # time the kernels, not their launches
            torch.cuda.synchronize(h.device)
        self._calls += 1
        self._seconds += time.perf_counter() - start
        return h

    def _solve(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        if self.lift is not None:
            h = h + self.lift(x).to(h.dtype)
        if self.adjoint:
            y0 = torch.cat([h, x.to(h.dtype)], -1)  # x may be bf16 under autocast
            return odeint_adjoint(self.dynamics, y0, self.times, **self.solver)[-1][..., :self.size]
        self.dynamics.context = self.dynamics.field.condition(x)
        regularise = (self._regularising and torch.is_grad_enabled()
                      and (self.reg_kinetic or self.reg_jacobian))
        if regularise:  # the training path: integrate the penalties with the state
            h = self._regularised_solve(h)
        elif self.torchode is not None:
            h = self._solve_torchode(h)
        elif self.native_dopri5:
            h = dopri5(self._rate, h, self.tau, self.solver["rtol"], self.solver["atol"])
        elif self.stepper is not None:
            h = self._fixed_grid(h)
        else:
            h = odeint(self.dynamics, h, self.times, **self.solver)[-1]
        self.dynamics.context = None
        return h

    def _integrate(self, y: torch.Tensor) -> torch.Tensor:
        """y(tau) by this cell's solver (direct path, context bound)."""
        if self.native_dopri5:
            return dopri5(self._rate, y, self.tau, self.solver["rtol"], self.solver["atol"])
        if self.stepper is not None:
            return self._fixed_grid(y)
        return odeint(self.dynamics, y, self.times, **self.solver)[-1]

    def _regularised_solve(self, h: torch.Tensor) -> torch.Tensor:
        """h(tau), with RNODE's kinetic and Jacobian integrals over the interval added to the
        penalty `penalty()` returns (mean over the batch, weighted by reg_kinetic and
        reg_jacobian)."""
        dynamics = self.dynamics
        dynamics.probe = torch.randn_like(h) if self.reg_jacobian else None
        dynamics.regularised = True
        try:
            y = self._integrate(torch.cat([h, h.new_zeros(h.shape[0], 2)], -1))
        finally:
            dynamics.regularised, dynamics.probe = False, None
        kinetic, jacobian = y[:, self.size].mean(), y[:, self.size + 1].mean()
        self._penalty = self._penalty + self.reg_kinetic * kinetic + self.reg_jacobian * jacobian
        self._reg_values.append(torch.stack([kinetic.detach(), jacobian.detach()]))
        return y[:, :self.size]

    @contextlib.contextmanager
    def regularising(self) -> Iterator[None]:
        """Inside, with ode_reg_* > 0: solves with grad integrate RNODE's penalties."""
        self._penalty, self._regularising = 0.0, True
        try:
            yield
        finally:
            self._regularising = False

    def penalty(self) -> torch.Tensor | float:
        """The weighted regularisation penalties of the solves inside `regularising()` (0.0
        when the regulariser is off); resets them. The model's loss adds it."""
        penalty, self._penalty = self._penalty, 0.0
        return penalty

    def _solve_torchode(self, h: torch.Tensor) -> torch.Tensor:
        """h(tau) by torchode's Dopri5: each sample its own step sizes, so no sample waits
        for the batch's hardest (the field is still evaluated on the whole batch until the
        last sample finishes)."""
        import torchode
        term = torchode.ODETerm(lambda t, y: self.dynamics(t, y))
        t_eval = self.times.to(h.dtype).expand(h.shape[0], 2)
        solution = self.torchode.solve(torchode.InitialValueProblem(y0=h, t_eval=t_eval),
                                       term=term)
        return solution.ys[:, -1]

    def stats(self) -> dict[str, float]:
        """Mean function evaluations (with the adjoint, backward ones too) and milliseconds of
        forward integration per RSSM step since the last call."""
        calls = max(self._calls, 1)
        out = {"ode_nfe": self.dynamics.nfe / calls, "ode_ms": 1000 * self._seconds / calls}
        if self._reg_values:  # mean integral per solve: the penalties' size before weights
            kinetic, jacobian = torch.stack(self._reg_values).mean(0).tolist()
            out.update(ode_kinetic=kinetic, ode_jacobian=jacobian)
        self.dynamics.nfe, self._calls, self._seconds = 0, 0, 0.0
        self._reg_values = []
        return out


def _torchode_solver(rtol: float, atol: float) -> Any:
    """torchode's Dopri5 with an integral step-size controller, differentiated directly
    (backpropagation through the solver's steps, as the native path). The step sizes are
    constants to the gradient, as in the native dopri5: backpropagating through torchode's
    step-size control (its default) gave NaN gradients within ~1,300 NODA-SAC updates on
    Hopper, once the field had stiffened (NFE 20 -> 26)."""
    import torchode
    return torchode.AutoDiffAdjoint(torchode.Dopri5(),
                                    torchode.IntegralController(atol=atol, rtol=rtol),
                                    backprop_through_step_size_control=False)
