"""Behaviour learning in imagination: actor and value trained on latent rollouts.

Shapes: H = horizon, N = number of start states (B * T of the replay batch).

Imagination runs at the acting interval (`imagination_interval`): dt training intervals per
step, each earning dt x the reward head's rate, discounted by gamma^dt; at the training
repeat (dt None) everything is computed as before time became data.
"""
from __future__ import annotations

import copy
from typing import Any

import torch
from torch import nn

from models import RSSM, ActionHead, DenseHead, State, TanhNormal
from models.rssm import stack_states


def lambda_return(reward: torch.Tensor, value: torch.Tensor, discount: torch.Tensor,
                  bootstrap: torch.Tensor, lambda_: float) -> torch.Tensor:
    """TD(lambda) returns, time-major.

    reward, value, discount: [H, ...] (value[t] estimates the return from step t);
    bootstrap: [...] value after the last step. R_t = r_t + d_t ((1 - lambda) v_{t+1} +
    lambda R_{t+1}), R_H = bootstrap. Returns [H, ...].
    """
    next_value = torch.cat([value[1:], bootstrap[None]], 0)
    inputs = reward + discount * next_value * (1.0 - lambda_)
    returns, last = [], bootstrap
    for t in reversed(range(reward.shape[0])):
        last = inputs[t] + discount[t] * lambda_ * last
        returns.append(last)
    return torch.stack(returns[::-1], 0)


def mean_gain(mean: torch.Tensor, action: torch.Tensor, mean_scale: float) -> torch.Tensor:
    """d action / d (the actor's raw mean output), averaged over [N, A]: the factor by which
    the tanh-normal passes the returns' gradient back to the actor's mean, for
    mean = scale tanh(raw / scale) and action = tanh(mean + std noise):
    (1 - action^2) (1 - (mean / scale)^2). 1 unsaturated; near 0 when both tanhs saturate
    (a bang-bang actor whose gradient has vanished, which Adam's normalisation does not see)."""
    return ((1 - action.square()) * (1 - (mean / mean_scale).square())).mean()


def imagination_interval(config: Any) -> float | None:
    """The interval of one imagined step, in training intervals: the acting repeat
    (`eval_repeat`, 0: `action_repeat`) / `action_repeat`; None when they are equal."""
    acting = config.eval_repeat or config.action_repeat
    return None if acting == config.action_repeat else acting / config.action_repeat


def imagine_ahead(rssm: RSSM, actor: ActionHead, start: State, horizon: int,
                  dt: float | None = None
                  ) -> tuple[State, torch.Tensor, torch.Tensor, TanhNormal]:
    """Roll the prior forward `horizon` steps from `start` [N, ...] with actions from the
    actor (on stop-gradient features, reparameterised), each step over `dt` training
    intervals (None: 1).

    Returns the imagined states [H, N, ...], the actions [H, N, A], their log-densities
    [H, N], and the actor's distribution at the start states (mean and std before tanh,
    [N, A], detached): diagnostics that cost no extra actor pass.
    """
    states, actions, log_probs, state, start_dist = [], [], [], start, None
    steps = None if dt is None else torch.full(start.deter.shape[:1], float(dt),
                                               device=start.deter.device)
    for _ in range(horizon):
        dist = actor(RSSM.feat(state).detach())
        action, log_prob = dist.rsample()
        if start_dist is None:
            start_dist = TanhNormal(dist.mean.detach(), dist.std.detach())
        state = rssm.img_step(state, action, steps)
        states.append(state)
        actions.append(action)
        log_probs.append(log_prob)
    return (stack_states(states, dim=0), torch.stack(actions, 0), torch.stack(log_probs, 0),
            start_dist)


class ActorCritic(nn.Module):
    """Dreamer's actor (tanh-normal, backprop through the dynamics) and value head."""

    def __init__(self, config: Any, feat_size: int, action_dim: int, objective: Any) -> None:
        super().__init__()
        self.actor = ActionHead(feat_size, action_dim, config.units, config.actor_layers,
                                config.actor_init_std, config.actor_min_std,
                                config.actor_mean_scale)
        self.value = DenseHead(feat_size, config.units, config.value_layers)
        self.objective = objective
        self.horizon, self.gamma, self.lambda_ = config.horizon, config.gamma, config.lambda_
        self.dt = imagination_interval(config)  # None: imagination at the training interval
        if self.dt is not None:  # per imagined step: gamma per training interval, dt of them
            self.gamma = config.gamma ** self.dt
        # What the lambda-return bootstraps on: the value net itself (DreamerV1, 0) or a copy
        # refreshed every `value_target_every` updates (DreamerV2's slow critic, 100).
        self.target_every = config.value_target_every
        if self.target_every:
            self.target_value = copy.deepcopy(self.value).requires_grad_(False)
            self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    def complete_state(self, networks: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
        """A state_dict with this module's entries under `prefix`; one saved without a slow
        target (DreamerV1's) gets one that starts as its value net, at update 0."""
        if not self.target_every or f"{prefix}updates" in networks:
            return networks
        value = f"{prefix}value."
        target = {f"{prefix}target_value.{k[len(value):]}": v
                  for k, v in networks.items() if k.startswith(value)}
        return {**networks, **target, f"{prefix}updates": torch.zeros((), dtype=torch.long)}

    def after_update(self) -> None:
        """Count one update; refresh the slow value target every `value_target_every`."""
        if not self.target_every:
            return
        self.updates += 1
        if int(self.updates) % self.target_every == 0:
            self.target_value.load_state_dict(self.value.state_dict())

    def lambda_returns(self, feat: torch.Tensor, reward: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """Imagined features [H, N, F] and rewards [H, N] -> the value net's estimates [H, N]
        and the lambda-returns [H - 1, N] the actor maximises, bootstrapped on the value net
        (DreamerV1) or on its slow copy (`value_target_every`)."""
        value = self.value(feat).float()
        target = self.target_value(feat).float() if self.target_every else value
        discount = torch.full_like(reward[:-1], self.gamma)
        return value, lambda_return(reward[:-1], target[:-1], discount, target[-1], self.lambda_)

    def losses(self, post: State, rssm: RSSM, reward_head: nn.Module
               ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Actor and value losses from imagination started at every posterior state.

        post: detached posterior states [B, T, ...]. The value loss's graph reaches the
        actor too; take each loss's gradient only for its own network's parameters.
        """
        start = post.map(lambda x: x.reshape(-1, x.shape[-1]))
        imagined, actions, action_log_prob, start_dist = imagine_ahead(rssm, self.actor, start,
                                                                        self.horizon, self.dt)
        feat = RSSM.feat(imagined)
        reward = reward_head(feat).float()
        if self.dt is not None:  # the head's rate over the step's dt training intervals
            reward = reward * self.dt
        value, returns = self.lambda_returns(feat, reward)
        discount = torch.full_like(reward[:-1], self.gamma)
        weight = torch.cumprod(torch.cat([torch.ones_like(discount[:1]), discount[:-1]], 0),
                               0).detach()
        traj_weight = self.objective.weights(imagined)
        entropy_bonus = self.objective.entropy_bonus(self.actor, RSSM.feat(start))
        actor_loss = -(traj_weight * weight * returns).mean() - entropy_bonus
        value_loss = (traj_weight * weight * 0.5 * (value[:-1] - returns.detach()).square()).mean()
        metrics = {"actor_loss": actor_loss, "value_loss": value_loss,
                   "imag_return": returns.mean(), "imag_reward": reward.mean(),
                   "imag_value": value.mean(), "action_ent": -action_log_prob.mean(),
                   "actor_std": start_dist.std.mean(),  # what a collapse shows first
                   "actor_mean_gain": mean_gain(start_dist.mean, actions[0].detach().float(),
                                                self.actor.mean_scale),
                   "action_bound_frac": (actions.abs() > 0.99).float().mean()}
        return actor_loss, value_loss, {k: v.detach() for k, v in metrics.items()}
