import pytest
import torch
from torch import nn

from models import RSSM
from torchdiffeq import odeint

from models.ode import HamiltonianField, MLPField, ODECell


class LinearField(nn.Module):
    """dh/dt = A h (ignores x)."""

    def __init__(self, matrix: torch.Tensor) -> None:
        super().__init__()
        self.matrix = nn.Parameter(matrix)

    def condition(self, x):
        return x

    def forward(self, h, context):
        return h @ self.matrix.T


def rotation_generator() -> torch.Tensor:
    return torch.tensor([[0.0, 1.0, 0.0], [-1.0, -0.1, 0.0], [0.0, 0.0, -0.5]])


def test_zero_field_returns_h_unchanged():
    field = MLPField(8, 5, 16, 2, "elu")
    nn.init.zeros_(field.rest[-1].weight)
    cell = ODECell(field, 8, tau=1.0, method="rk4", steps=3)
    h = torch.randn(4, 8)
    torch.testing.assert_close(cell(torch.randn(4, 5), h), h, rtol=0, atol=0)


def test_linear_field_matches_matrix_exponential_rk4():
    A = rotation_generator()
    h = torch.randn(6, 3, dtype=torch.float64)
    expected = h @ torch.linalg.matrix_exp(A.double() * 0.5).T
    cell = ODECell(LinearField(A), 3, tau=0.5, method="rk4", steps=100).double()
    torch.testing.assert_close(cell(torch.zeros(6, 0, dtype=torch.float64), h), expected,
                               rtol=1e-9, atol=1e-9)


def test_linear_field_euler_converges_at_first_order():
    A = rotation_generator()
    h = torch.randn(6, 3, dtype=torch.float64)
    expected = h @ torch.linalg.matrix_exp(A.double()).T
    errors = []
    for steps in (50, 100, 200):
        cell = ODECell(LinearField(A), 3, tau=1.0, method="euler", steps=steps).double()
        errors.append((cell(torch.zeros(6, 0, dtype=torch.float64), h) - expected).abs().max())
    for coarse, fine in zip(errors[:-1], errors[1:]):
        assert 1.8 < coarse / fine < 2.2  # halving the step halves the error


def test_adaptive_solver_meets_its_tolerance():
    A = rotation_generator()
    h = torch.randn(6, 3, dtype=torch.float64)
    expected = h @ torch.linalg.matrix_exp(A.double()).T
    cell = ODECell(LinearField(A), 3, method="dopri5", rtol=1e-8, atol=1e-10).double()
    torch.testing.assert_close(cell(torch.zeros(6, 0, dtype=torch.float64), h), expected,
                               rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("method, steps, nfe", [("euler", 1, 1), ("rk4", 1, 4), ("rk4", 2, 8),
                                                ("midpoint", 3, 6)])
def test_function_evaluations_are_counted(method, steps, nfe):
    cell = ODECell(MLPField(4, 2, 8, 1, "tanh"), 4, method=method, steps=steps)
    cell(torch.randn(3, 2), torch.randn(3, 4))
    cell(torch.randn(3, 2), torch.randn(3, 4))
    stats = cell.stats()
    assert stats["ode_nfe"] == nfe and stats["ode_ms"] > 0
    assert cell.stats()["ode_nfe"] == 0  # reset


@pytest.mark.parametrize("field", ["mlp", "hamiltonian"])
@pytest.mark.parametrize("adjoint", [False, True])
def test_gradients_reach_the_actions_through_an_imagined_rollout(field, adjoint):
    torch.manual_seed(0)
    fields = {"mlp": lambda: MLPField(8, 6, 16, 2, "elu"),
              "hamiltonian": lambda: HamiltonianField(4, 6, 16, 2, "softplus", damping=True)}
    cell = ODECell(fields[field](), 8, method="rk4", steps=2, adjoint=adjoint)
    rssm = RSSM(cell, action_dim=2, embed_size=10, stoch=3, hidden=6)
    actions = torch.randn(5, 4, 2, requires_grad=True)
    imagined = rssm.imagine(actions, rssm.initial(5))
    (imagined.deter.square().sum() + imagined.mean.sum()).backward()
    assert torch.isfinite(actions.grad).all()
    assert (actions.grad[:, 0].abs().sum(-1) > 0).all()  # the first action reaches later states


def test_adjoint_gradients_match_direct_backprop():
    torch.manual_seed(0)
    field = MLPField(6, 4, 16, 2, "tanh")
    nn.init.normal_(field.rest[-1].weight, std=0.3)
    grads = []
    for adjoint in (False, True):
        cell = ODECell(field, 6, method="rk4", steps=4, adjoint=adjoint)
        x = torch.linspace(-1, 1, 12).reshape(3, 4).requires_grad_()
        h = torch.linspace(-0.5, 0.5, 18).reshape(3, 6).requires_grad_()
        cell(x, h).square().sum().backward()
        grads.append((x.grad, h.grad, field.state_in.weight.grad.clone()))
        field.zero_grad()
    for direct, adjoint in zip(*grads):
        torch.testing.assert_close(direct, adjoint, rtol=1e-4, atol=1e-5)


def test_hamiltonian_field_conserves_energy_without_force():
    torch.manual_seed(0)
    field = HamiltonianField(3, 5, 32, 2, "softplus", damping=False).double()
    nn.init.zeros_(field.force.rest[-1].weight)  # Q = 0
    nn.init.zeros_(field.force.rest[-1].bias)
    cell = ODECell(field, 6, tau=0.5, method="rk4", steps=50).double()
    h = torch.randn(8, 6, dtype=torch.float64)
    after = cell(torch.randn(8, 5, dtype=torch.float64), h)
    energy_before, energy_after = field.energy(h), field.energy(after)
    assert (after - h).abs().max() > 1e-3  # it moved ...
    torch.testing.assert_close(energy_after, energy_before, rtol=1e-7, atol=1e-7)  # ... on a level set


def test_hamiltonian_damping_dissipates_energy():
    torch.manual_seed(0)
    field = HamiltonianField(3, 5, 32, 2, "softplus", damping=True).double()
    nn.init.zeros_(field.force.rest[-1].weight)
    nn.init.zeros_(field.force.rest[-1].bias)
    with torch.no_grad():
        field.damping.fill_(1.0)
    cell = ODECell(field, 6, tau=0.5, method="rk4", steps=50).double()
    h = torch.randn(8, 6, dtype=torch.float64)
    after = cell(torch.randn(8, 5, dtype=torch.float64), h)
    assert (field.energy(after) <= field.energy(h) + 1e-9).all()


def test_hamiltonian_field_works_without_grad_mode():
    field = HamiltonianField(2, 3, 8, 1, "tanh")
    cell = ODECell(field, 4)
    with torch.no_grad():
        out = cell(torch.randn(2, 3), torch.randn(2, 4))
    assert out.shape == (2, 4) and not out.requires_grad


def odeint_solution(cell: ODECell, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """What the cell computed before its one-step path: torchdiffeq's odeint."""
    cell.dynamics.context = cell.dynamics.field.condition(x)
    out = odeint(cell.dynamics, h, cell.times, **cell.solver)[-1]
    cell.dynamics.context = None
    return out


@pytest.mark.parametrize("method", ["euler", "heun2", "heun3", "midpoint", "rk4"])
@pytest.mark.parametrize("field", ["mlp", "hamiltonian"])
def test_one_step_methods_equal_odeint_to_the_bit(method, field):
    torch.manual_seed(0)
    fields = {"mlp": lambda: MLPField(8, 6, 16, 2, "elu"),
              "hamiltonian": lambda: HamiltonianField(4, 6, 16, 2, "softplus", damping=True)}
    cell = ODECell(fields[field](), 8, tau=0.7, method=method, steps=3)
    assert cell.stepper is not None  # the pinned torchdiffeq has the step functions
    results = []
    for solve in (cell, lambda x, h: odeint_solution(cell, x, h)):
        x = torch.linspace(-1, 1, 30).reshape(5, 6).requires_grad_()
        h = torch.linspace(-2, 2, 40).reshape(5, 8).requires_grad_()
        out = solve(x, h)
        out.square().sum().backward()
        weight_grads = [torch.zeros_like(p) if p.grad is None else p.grad.clone()
                        for p in cell.parameters()]  # the energy's output bias has none
        results.append((out, x.grad, h.grad, *weight_grads))
        cell.zero_grad()
    for ours, reference in zip(*results):
        torch.testing.assert_close(ours, reference, rtol=0, atol=0)
    assert cell.stats()["ode_nfe"] > 0
