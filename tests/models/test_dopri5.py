import math

import pytest
import torch
from torch import nn

from models.dopri5 import dopri5
from models.ode import HamiltonianField, MLPField, ODECell


def rotation_generator() -> torch.Tensor:
    return torch.tensor([[0.0, 1.0, 0.0], [-1.0, -0.1, 0.0], [0.0, 0.0, -0.5]],
                        dtype=torch.float64)


@pytest.mark.parametrize("tau", [0.1, 1.0, 3.0])
def test_linear_system_meets_the_tolerance(tau):
    A = rotation_generator()
    y0 = torch.randn(6, 3, dtype=torch.float64)
    expected = y0 @ torch.linalg.matrix_exp(A * tau).T
    y = dopri5(lambda y: y @ A.T, y0, tau, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(y, expected, rtol=1e-7, atol=1e-7)


def test_an_interpolated_end_is_as_accurate_as_a_step_end():
    """tau = 3 is reached by a step that passes it: the quartic gives y(tau)."""
    y0 = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    A = torch.tensor([[0.0, 1.0], [-1.0, 0.0]], dtype=torch.float64)
    for tau in (0.3, 1.7, 3.0):
        y = dopri5(lambda y: y @ A.T, y0, tau, rtol=1e-10, atol=1e-10)
        expected = torch.tensor([[math.cos(tau), -math.sin(tau)]], dtype=torch.float64)
        torch.testing.assert_close(y, expected, rtol=1e-8, atol=1e-8)


def solve_both(field: nn.Module, x: torch.Tensor, h: torch.Tensor, tol: float):
    out = {}
    for backend in ("native", "torchdiffeq"):
        cell = ODECell(field, h.shape[-1], tau=0.1, method="dopri5", rtol=tol, atol=tol,
                       backend=backend)
        field.zero_grad()
        xb, hb = x.clone().requires_grad_(), h.clone().requires_grad_()
        y = cell(xb, hb)
        y.sin().sum().backward()
        grads = [p.grad.clone() for p in field.parameters() if p.grad is not None]
        out[backend] = (y.detach(), xb.grad, hb.grad, grads, cell.stats()["ode_nfe"])
    return out["native"], out["torchdiffeq"]


@pytest.mark.parametrize("field", ["mlp", "hamiltonian"])
@pytest.mark.parametrize("tol, scale", [(1e-7, 1.0), (1e-7, 5.0), (1e-3, 3.0)])
def test_native_dopri5_takes_odeints_steps_with_its_solution_and_gradients(field, tol, scale):
    torch.manual_seed(0)
    fields = {"mlp": lambda: MLPField(8, 3, 32, 2, "tanh", init="orthogonal"),
              "hamiltonian": lambda: HamiltonianField(4, 3, 32, 2, "tanh", init="orthogonal")}
    x, h = torch.rand(64, 3) * 2 - 1, torch.randn(64, 8) * scale
    native, reference = solve_both(fields[field](), x, h, tol)
    assert native[4] == reference[4] >= 8  # the same function evaluations: the same steps
    y, y_ref = native[0], reference[0]
    assert (y - y_ref).norm() <= 1e-5 * y_ref.norm()
    assert len(native[3]) == len(reference[3]) > 0
    for ours, theirs in zip([native[1], native[2], *native[3]],
                            [reference[1], reference[2], *reference[3]]):
        # torchdiffeq also differentiates its first step size: a term of the local error
        assert (ours - theirs).norm() <= 1e-3 * theirs.norm() + 1e-7


def test_rejected_steps_count_and_still_meet_the_tolerance():
    """A stiff-ish decay from a large state forces rejections; the result stays accurate."""
    rate = torch.tensor([-1.0, -50.0], dtype=torch.float64)
    calls = []

    def func(y):
        calls.append(1)
        return y * rate

    y0 = torch.tensor([[1.0, 1.0]], dtype=torch.float64)
    y = dopri5(func, y0, 1.0, rtol=1e-8, atol=1e-10)
    torch.testing.assert_close(y, y0 * torch.exp(rate), rtol=1e-6, atol=1e-9)
    assert (len(calls) - 2) % 6 == 0  # 2 to choose the first step, 6 per (tried) step


def test_non_finite_state_raises():
    with pytest.raises(FloatingPointError, match="non-finite"):
        dopri5(lambda y: y * float("nan"), torch.ones(2, 2), 0.1, 1e-7, 1e-7)


def test_non_positive_tau_is_refused():
    with pytest.raises(ValueError, match="tau must be > 0"):
        dopri5(lambda y: y, torch.ones(2, 2), 0.0, 1e-7, 1e-7)


def test_backends_pick_their_paths():
    field = MLPField(4, 2, 8, 1, "tanh")
    assert ODECell(field, 4, method="dopri5", backend="native").native_dopri5
    reference = ODECell(field, 4, method="dopri5", backend="torchdiffeq")
    assert not reference.native_dopri5 and reference.stepper is None
    assert ODECell(field, 4, method="rk4", backend="torchdiffeq").stepper is None
    assert ODECell(field, 4, method="rk4").stepper is not None
    assert not ODECell(field, 4, method="dopri5", adjoint=True).native_dopri5
    with pytest.raises(ValueError, match="unknown ode_backend 'scipy'; allowed: native, torchdiffeq"):
        ODECell(field, 4, backend="scipy")


def test_torchode_meets_the_native_solution_and_shares_its_state_dict():
    torch.manual_seed(0)
    field = MLPField(4, 2, 16, 2, "tanh", init="orthogonal")
    x, h = torch.randn(32, 2), torch.randn(32, 4)
    native = ODECell(field, 4, tau=0.5, method="dopri5", rtol=1e-6, atol=1e-6)
    ode = ODECell(field, 4, tau=0.5, method="dopri5", rtol=1e-6, atol=1e-6, backend="torchode")
    assert native.state_dict().keys() == ode.state_dict().keys()  # checkpoints load either way
    field.zero_grad()
    hb = h.clone().requires_grad_()
    y = ode(x, hb)
    y.sin().sum().backward()
    grads = [p.grad.clone() for p in field.parameters()]
    field.zero_grad()
    hn = h.clone().requires_grad_()
    expected = native(x, hn)
    expected.sin().sum().backward()
    torch.testing.assert_close(y, expected, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(hb.grad, hn.grad, rtol=1e-3, atol=1e-3)
    for got, want in zip(grads, (p.grad for p in field.parameters())):
        assert torch.isfinite(got).all()
        torch.testing.assert_close(got, want, rtol=1e-3, atol=1e-3)
