"""The Dreamer agent: world model + actor-critic, their optimisers, one update, acting."""
from __future__ import annotations

import contextlib
from typing import Any

import torch
from torch import nn

from dreamer.pixel.behavior import ActorCritic
from dreamer.common.checkpoint import load_optimizer
from dreamer.common.torch_setup import make_adam, resolve_precision
from dreamer.pixel.objectives import make_objective
from dreamer.pixel.world_model import WorldModel, preprocess
from models import RSSM, State
from models.kernels import use_kernels


# How a policy acts in evaluation: `sample_mode` is DreamerV1's (the most likely of
# `eval_mode_samples` draws), `tanh_mean` the squashed mean.
EVAL_ACTIONS = {
    "sample_mode": lambda dist, config: dist.sample_mode(config.eval_mode_samples),
    "tanh_mean": lambda dist, config: dist.mode(),
}


NETWORKS = ("model", "actor", "value")  # each with its own optimiser


def actor_lr_at(config: Any, step: int) -> float:
    """The actor's learning rate at env step `step`: `actor_lr`, times `actor_lr_drop` from
    env step `actor_lr_drop_at` on (0: never, as in DreamerV1)."""
    late = 0 < config.actor_lr_drop_at <= step
    return config.actor_lr * (config.actor_lr_drop if late else 1.0)


class Dreamer(nn.Module):
    """DreamerV1 with a pluggable RSSM cell (`config.cell`) and objective (`config.objective`).

    `update(batch)` performs one training step of all three networks on a replay batch;
    `act(image, state, explore)` maps one observation per env to actions.
    """

    def __init__(self, config: Any, action_dim: int, device: torch.device) -> None:
        super().__init__()
        self.config, self.action_dim, self.device = config, action_dim, device
        self.precision = resolve_precision(config.precision, device)
        self.world_model = WorldModel(config, action_dim)
        self.objective = make_objective(config)
        self.behavior = ActorCritic(config, self.world_model.rssm.feat_size, action_dim,
                                    self.objective)
        self.to(device)
        if config.channels_last:
            for net in (self.world_model.encoder.net, self.world_model.decoder.net):
                net.to(memory_format=torch.channels_last)
        for net in (self.world_model.encoder, self.world_model.decoder):
            use_kernels(net, config.kernels, device)  # same parameters, same state_dict
        if config.compile:
            self.world_model.encoder.compile()
            self.world_model.decoder.compile()
        self.model_params = list(self.world_model.parameters())
        self.actor_params = list(self.behavior.actor.parameters())
        self.value_params = list(self.behavior.value.parameters())
        self.optimizers = {"model": make_adam(self.model_params, config.model_lr, config.adam_eps),
                           "actor": make_adam(self.actor_params, config.actor_lr, config.adam_eps),
                           "value": make_adam(self.value_params, config.value_lr, config.adam_eps)}
        self.nonfinite_updates = 0  # consecutive updates skipped for non-finite values

    def autocast(self) -> contextlib.AbstractContextManager:
        """bf16 autocast for the networks when `precision` is bf16 (or auto and bf16 is fast)."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16,
                              enabled=self.precision == "bf16")

    def update(self, batch: dict[str, torch.Tensor],
               networks: tuple[str, ...] = NETWORKS) -> dict[str, torch.Tensor]:
        """One Dreamer update. batch: image uint8 [B, T, 3, 64, 64], action [B, T, A],
        reward [B, T] on the agent's device.

        As in Dreamer, all three losses use the parameters from before this update. If any
        gradient norm is not finite, no parameter changes (`nonfinite_updates` counts).
        `networks`: those that step (a diagnostic may hold some fixed; training steps all).
        Returns detached scalar metrics (no host sync beyond one finiteness check).
        """
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        post, metrics = self.model_gradients(batch)
        metrics.update(self.behavior_gradients(post.detach()))
        metrics.update(self.step_optimizers(networks))
        self.behavior.after_update()
        for name, value in self.world_model.rssm.cell.stats().items():
            metrics[name] = torch.tensor(value)
        return metrics

    def model_gradients(self, batch: dict[str, torch.Tensor]
                        ) -> tuple[State, dict[str, torch.Tensor]]:
        """The world model's loss and its gradients (accumulated in .grad); returns the
        posterior states [B, T, ...] and detached metrics."""
        with self.autocast():
            model_loss, post, metrics = self.world_model.loss(batch)
        model_loss.backward()
        return post, metrics

    def behavior_gradients(self, post: State) -> dict[str, torch.Tensor]:
        """Actor and value losses from imagination at the detached posterior `post`; each
        network's .grad gets only its own loss's gradient (the actor's loss also reaches
        the value net, through the bootstrap, and the world model)."""
        with self.autocast():
            actor_loss, value_loss, metrics = self.behavior.losses(
                post, self.world_model.rssm, self.world_model.reward)
        actor_grads = torch.autograd.grad(actor_loss, self.actor_params, retain_graph=True)
        value_grads = torch.autograd.grad(value_loss, self.value_params)
        for params, grads in ((self.actor_params, actor_grads), (self.value_params, value_grads)):
            for param, grad in zip(params, grads):
                param.grad = grad
        return metrics

    def set_learning_rate(self, name: str, lr: float) -> None:
        """Set the learning rate of optimiser `name` (one of NETWORKS)."""
        for group in self.optimizers[name].param_groups:
            group["lr"] = lr

    def step_optimizers(self, names: tuple[str, ...]) -> dict[str, torch.Tensor]:
        """Clip each named network's gradient norm to `grad_clip`, then step their
        optimisers if every norm is finite (else none, counted). Returns the norms."""
        params = {"model": self.model_params, "actor": self.actor_params,
                  "value": self.value_params}
        norms = {name: nn.utils.clip_grad_norm_(params[name], self.config.grad_clip)
                 for name in names}
        if bool(torch.isfinite(torch.stack(list(norms.values()))).all()):
            for name in names:
                self.optimizers[name].step()
            self.nonfinite_updates = 0
        else:
            self.nonfinite_updates += 1
        return {f"{name}_grad_norm": norm.detach() for name, norm in norms.items()}

    @torch.no_grad()
    def act(self, image: torch.Tensor, state: tuple[State, torch.Tensor] | None,
            explore: bool, dt: float | None = None
            ) -> tuple[torch.Tensor, tuple[State, torch.Tensor]]:
        """image: uint8 [N, 3, 64, 64]; state: (latent, previous action) or None at reset;
        dt: the interval since the previous frame in training intervals (acting at repeat r:
        r / action_repeat; None: 1, the training repeat).

        Returns actions [N, A] in [-1, 1] (sampled plus Gaussian noise `expl_noise` when
        exploring, else the rule `eval_action` of EVAL_ACTIONS) and the next state.
        """
        rssm = self.world_model.rssm
        if state is None:
            state = (rssm.initial(image.shape[0], self.device),
                     torch.zeros(image.shape[0], self.action_dim, device=self.device))
        latent, action = state
        # fp32 even with precision bf16: at a few frames per call bf16 only adds per-op cost.
        embed = self.world_model.encoder(preprocess(image))
        steps = None if dt is None else torch.full((image.shape[0],), float(dt),
                                                   device=self.device)
        latent = rssm.obs_step(latent, action, embed, steps)
        dist = self.behavior.actor(RSSM.feat(latent))
        if explore:
            action = dist.rsample()[0]
            action = (action + self.config.expl_noise * torch.randn_like(action)).clamp(-1, 1)
        else:
            action = EVAL_ACTIONS[self.config.eval_action](dist, self.config)
        return action, (latent, action)

    def training_state(self) -> dict[str, Any]:
        """Networks and optimiser states, for a checkpoint."""
        return {"networks": self.state_dict(),
                "optimizers": {k: v.state_dict() for k, v in self.optimizers.items()},
                "nonfinite_updates": self.nonfinite_updates}

    def load_training_state(self, state: dict[str, Any]) -> None:
        """Networks and optimiser moments from a checkpoint; the learning rates stay this
        config's (`checkpoint.load_optimizer`), and a checkpoint without a slow value target
        starts one from its value net (`ActorCritic.complete_state`)."""
        self.load_state_dict(self.behavior.complete_state(state["networks"], "behavior."))
        for name, optimizer in self.optimizers.items():
            load_optimizer(optimizer, state["optimizers"][name])
        self.nonfinite_updates = state.get("nonfinite_updates", 0)
