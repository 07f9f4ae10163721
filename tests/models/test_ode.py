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
    assert stats["ode_nfe"] == nfe and "ode_ms" in stats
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
    nn.init.xavier_uniform_(field.energy[-1].weight)  # an energy of order 1, not the small start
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
    nn.init.xavier_uniform_(field.energy[-1].weight)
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


def test_hamiltonian_energy_net_gets_gradients_from_a_state_without_grad():
    """The zero initial state of observe() needs no grad; the energy net still must learn."""
    torch.manual_seed(0)
    field = HamiltonianField(3, 5, 16, 2, "tanh")
    cell = ODECell(field, 6, method="euler", steps=1)
    h = torch.zeros(4, 6)
    h[:, :3] = 0.5  # a point where dH/du depends on the energy's weights
    cell(torch.randn(4, 5), h).square().sum().backward()
    grads = [p.grad for p in field.energy.parameters()]
    assert all(g is not None for g in grads[:-1])  # the output bias cannot reach dH/du
    assert all(g.abs().sum() > 0 for g in grads[:-1])


def test_hamiltonian_field_rejects_an_activation_without_curvature():
    with pytest.raises(ValueError, match="elu"):
        HamiltonianField(2, 3, 8, 1, "elu")


@pytest.mark.parametrize("field", ["mlp", "hamiltonian"])
def test_fields_start_small_with_glorot_small(field):
    torch.manual_seed(0)
    fields = {"mlp": lambda: MLPField(100, 100, 100, 2, "elu"),
              "hamiltonian": lambda: HamiltonianField(50, 100, 100, 2, "tanh")}
    cell = ODECell(fields[field](), 100, tau=1.0, method="rk4")
    h = torch.randn(64, 100)
    change = (cell(torch.randn(64, 100), h) - h).norm() / h.norm()
    assert change < 0.03


def test_orthogonal_init_as_the_noda_authors():
    field = MLPField(8, 4, 12, 2, "tanh", init="orthogonal")
    last = field.rest[-1]
    assert last.bias is None
    weight = last.weight  # [8, 12]: orthonormal rows
    torch.testing.assert_close(weight @ weight.T, torch.eye(8), rtol=1e-5, atol=1e-5)
    first = torch.cat([field.state_in.weight, field.input_in.weight], 1)  # [12, 12]
    torch.testing.assert_close(first @ first.T, torch.eye(12), rtol=1e-5, atol=1e-5)
    assert torch.equal(field.input_in.bias, torch.zeros(12))


def test_input_initial_state_lifts_x_into_the_ode_state():
    torch.manual_seed(0)
    field = MLPField(6, 4, 8, 1, "tanh")
    nn.init.zeros_(field.rest[-1].weight)  # zero field: u(tau) = u(0)
    cell = ODECell(field, 6, method="rk4", initial="input", input_size=4)
    x, h = torch.randn(3, 4), torch.randn(3, 6)
    torch.testing.assert_close(cell(x, h), h + cell.lift(x))
    with pytest.raises(ValueError, match="ode_initial"):
        ODECell(field, 6, initial="output", input_size=4)


def test_adaptive_methods_integrate_in_fp32_under_bf16_autocast():
    torch.manual_seed(0)
    cell = ODECell(MLPField(6, 4, 8, 2, "tanh", init="orthogonal"), 6, tau=0.1,
                   method="dopri5", rtol=1e-7, atol=1e-7)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = cell(torch.randn(3, 4).bfloat16(), torch.randn(3, 6))
    assert out.dtype == torch.float32
    assert cell.stats()["ode_nfe"] < 100  # a smooth field over 0.1 needs few steps
