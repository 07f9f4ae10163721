"""Dormand-Prince 5(4) to one end time, with torchdiffeq's step control, in a few tensor ops.

`dopri5(func, y0, tau, rtol, atol)` returns y(tau) for dy/dt = func(y) (autonomous), as
torchdiffeq's `odeint(..., method="dopri5")` computes it:
- the same tableau (Dormand and Prince 1980, with Shampine's dense-output midpoint);
- the same first step (Hairer, Norsett and Wanner, Sec. II.4: two evaluations);
- the same error norm: the RMS over all elements of err / (atol + rtol max(|y0|, |y1|)),
  so one step size serves the whole batch;
- the same controller: accept when the ratio <= 1; next dt = dt * min(10, max(0.9 /
  ratio^(1/5), 0.2)), never shrinking after an accepted step;
- the same end: the last step may pass tau, and y(tau) is the step's quartic
  interpolant.
What differs: the step sizes are plain numbers, so no gradient flows through them
(torchdiffeq lets one through its first step size, a term of the order of the local error);
the stage sums are `torch.add(..., alpha=)` chains instead of a scratch tensor, a product
and a sum per stage; and there is no per-call input checking, time tensor or solution
buffer. At the NODA sizes (batch 256, a latent of 8) those bookkeeping ops cost more than
the field's evaluations, forwards and backwards. Tests hold it to `odeint`: the same
function evaluations, solutions and gradients within the tolerance.
"""
from __future__ import annotations

import math
from typing import Callable

import torch

# stage rows a_ij (the time nodes are not needed: the field is autonomous)
A = ((1 / 5,),
     (3 / 40, 9 / 40),
     (44 / 45, -56 / 15, 32 / 9),
     (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
     (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656))
B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)  # 5th-order weights
ERROR = (35 / 384 - 1951 / 21600, 0.0, 500 / 1113 - 22642 / 50085, 125 / 192 - 451 / 720,
         -2187 / 6784 + 12231 / 42400, 11 / 84 - 649 / 6300, -1 / 60)  # 5th minus 4th order
MID = tuple(c / 2 for c in (6025192743 / 30085553152, 0.0, 51252292925 / 65400821598,
                            -2691868925 / 45128329728, 187940372067 / 1594534317056,
                            -1776094331 / 19743644256, 11237099 / 235043384))  # y(t + dt / 2)
ORDER, SAFETY, IFACTOR, DFACTOR = 5, 0.9, 10.0, 0.2
MAX_STEPS = 100_000


def _combine(y: torch.Tensor, dt: float, weights: tuple[float, ...],
             ks: list[torch.Tensor]) -> torch.Tensor:
    """y + dt * sum_i weights[i] * ks[i] (zero weights skipped)."""
    for w, k in zip(weights, ks):
        if w != 0.0:
            y = torch.add(y, k, alpha=dt * w)
    return y


def _rms(x: torch.Tensor) -> float:
    return float(x.square().mean().sqrt())


@torch.no_grad()
def _first_step(func: Callable[[torch.Tensor], torch.Tensor], y0: torch.Tensor,
                f0: torch.Tensor, rtol: float, atol: float) -> float:
    """Hairer et al.'s starting step for a method of order 5 (one evaluation of func)."""
    scale = atol + y0.abs() * rtol
    d0, d1 = _rms(y0 / scale), _rms(f0 / scale)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    f1 = func(y0 + h0 * f0)
    d2 = _rms((f1 - f0) / scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / ORDER)
    return min(100 * h0, h1)


def _next_step(dt: float, ratio: float) -> float:
    if ratio == 0.0:
        return dt * IFACTOR
    floor = 1.0 if ratio < 1.0 else DFACTOR
    return dt * min(IFACTOR, max(SAFETY / ratio ** (1.0 / ORDER), floor))


def _interpolate(y0: torch.Tensor, y1: torch.Tensor, ks: list[torch.Tensor], dt: float,
                 x: float) -> torch.Tensor:
    """The step's quartic through y0, y(dt / 2), y1 with slopes f0, f1 at x in [0, 1]:
    torchdiffeq's `_interp_fit` + `_interp_evaluate`, its coefficients collected per term."""
    x2, x3, x4 = x * x, x ** 3, x ** 4
    w_mid = 16 * x2 - 32 * x3 + 16 * x4
    w_y1 = -5 * x2 + 14 * x3 - 8 * x4
    w_f0 = x - 4 * x2 + 5 * x3 - 2 * x4
    w_f1 = x2 - 3 * x3 + 2 * x4
    # y0's weight is 1 - w_mid - w_y1: y0 + w_y1 (y1 - y0) + w_mid (y_mid - y0) + dt (...)
    weights = [w_mid * m for m in MID]
    weights[0] += w_f0
    weights[-1] += w_f1
    y = torch.add(y0, y1 - y0, alpha=w_y1)
    return _combine(y, dt, tuple(weights), ks)


def dopri5(func: Callable[[torch.Tensor], torch.Tensor], y0: torch.Tensor, tau: float,
           rtol: float, atol: float) -> torch.Tensor:
    """y(tau) [same shape as y0] for dy/dt = func(y), y(0) = y0, integrated from 0 to tau > 0.

    Differentiable by autograd through every accepted and rejected stage, as `odeint`
    without the adjoint. Raises FloatingPointError when the state or error turns non-finite.
    """
    if not tau > 0:
        raise ValueError(f"dopri5 integrates forwards: tau must be > 0, got {tau}")
    f0 = func(y0)
    dt = _first_step(func, y0, f0, rtol, atol)
    t, y, f = 0.0, y0, f0
    last: tuple[torch.Tensor, torch.Tensor, list[torch.Tensor], float, float] | None = None
    for _ in range(MAX_STEPS):
        if t >= tau:
            break
        if t + dt <= t:
            raise FloatingPointError(f"dopri5: step size underflow ({dt!r}) at t={t}")
        ks = [f]
        for row in A:
            ks.append(func(_combine(y, dt, row, ks)))
        y1 = _combine(y, dt, B, ks)
        f1 = func(y1)
        ks.append(f1)
        with torch.no_grad():
            error = _combine(ks[0] * (dt * ERROR[0]), dt, (0.0,) + ERROR[1:], ks)
            ratio = _rms(error / (atol + rtol * torch.maximum(y.abs(), y1.abs())))
        if not math.isfinite(ratio):
            raise FloatingPointError(f"dopri5: non-finite state or error at t={t} (dt={dt})")
        if ratio <= 1.0:
            last = (y, y1, ks, t, dt)
            t, y, f = t + dt, y1, f1
        dt = _next_step(dt, ratio)
    else:
        raise FloatingPointError(f"dopri5: more than {MAX_STEPS} steps to reach t={tau}")
    if last is None or t == tau:
        return y
    y_start, y_end, ks, t_start, step = last
    return _interpolate(y_start, y_end, ks, step, (tau - t_start) / step)
