"""The world model: encoder, RSSM, image decoder and reward head, and its loss.

Time is data: a batch may carry dt [B, T], each step's interval in units of the training
interval (`dreamer.pixel.replay.intervals`; absent: every step at the training repeat, the
training path as before). The RSSM filters and imagines over those intervals, and the
reward head predicts the reward per training interval (a rate): a step of dt intervals
earns dt times the head, so the target is the step's reward / dt, and predictions are
given back per step (head x dt).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from dreamer.pixel.replay import REPEAT, intervals
from models import RSSM, ConvDecoder, ConvEncoder, DenseHead, State, make_cell
from models.rssm import gaussian_kl


def preprocess(image: torch.Tensor) -> torch.Tensor:
    """uint8 [..., 3, 64, 64] -> fp32 [..., 3, 64, 64] in [-0.5, 0.5], channels-last in memory.

    The conv nets run channels-last; with the images stored that way too, the encoder's
    input cast, the decoder's output, the image loss and its gradient need no layout change.
    Two passes: the cast with the layout change, then pixels = -0.5 + pixels / 255 in place
    (`out=` the same tensor: one pass, where `mul_` then `sub_` would be two).
    """
    pixels = image.movedim(-3, -1).to(torch.float32, memory_format=torch.contiguous_format)
    offset = torch.full((), -0.5, device=image.device)  # made on the device: no host copy
    return torch.add(offset, pixels, alpha=1 / 255, out=pixels).movedim(-1, -3)


def _flat(x: torch.Tensor) -> torch.Tensor:
    """A dense tensor of any memory layout (e.g. channels-last) as a 1-d view."""
    return x.permute(sorted(range(x.dim()), key=lambda d: -x.stride(d))).reshape(-1)


class SquaredError(torch.autograd.Function):
    """sum((pred - target)^2) in fp32, for pred in any float dtype (bf16 under autocast) and
    an fp32 target; the gradient comes back in pred's dtype and layout.

    Against mse_loss(pred.float(), target): no cast pass (the subtraction reads bf16 pred
    itself) and no zero-filled gradient buffer; the gradient is computed from the saved
    difference in one pass.
    """

    @staticmethod
    def forward(ctx: Any, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        diff = torch.sub(pred, target).float()  # fp32 from bf16 pred by type promotion
        ctx.save_for_backward(diff)
        ctx.pred_dtype = pred.dtype
        flat = _flat(diff)
        return torch.dot(flat, flat)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        diff, = ctx.saved_tensors  # not modified: a second backward (retain_graph) works
        if diff.dtype == ctx.pred_dtype:
            return diff.mul(2.0 * grad), None
        return diff.to(ctx.pred_dtype).mul_(2.0 * grad), None


class WorldModel(nn.Module):
    """Dreamer's world model; `loss` is the negative ELBO with free nats."""

    def __init__(self, config: Any, action_dim: int) -> None:
        super().__init__()
        self.encoder = ConvEncoder(config.cnn_depth)
        cell = make_cell(config, config.hidden)
        self.rssm = RSSM(cell, action_dim, self.encoder.embed_size, config.stoch,
                         config.hidden, config.min_std)
        self.decoder = ConvDecoder(self.rssm.feat_size, config.cnn_depth)
        self.reward = DenseHead(self.rssm.feat_size, config.units, config.reward_layers)
        self.free_nats, self.kl_scale = config.free_nats, config.kl_scale
        self.action_repeat = config.action_repeat  # the training repeat: dt = repeat / this

    def loss(self, batch: dict[str, torch.Tensor]
             ) -> tuple[torch.Tensor, State, dict[str, torch.Tensor]]:
        """batch: image uint8 [B, T, 3, 64, 64], action [B, T, A], reward [B, T], and
        optionally dt [B, T] (the steps' intervals; absent: all 1, the training path).

        Returns the loss (a scalar), the posterior states [B, T, ...] and detached metrics.
        Log-likelihoods are of unit-variance Normals, up to their constant; the reward's is
        of the reward per training interval (reward / dt).
        """
        image = preprocess(batch["image"])
        embed = self.encoder(image)
        dt = batch.get("dt")
        with self.rssm.cell.regularising():  # an ODE cell's ode_reg_* penalties, if on
            post, prior = self.rssm.observe(embed, batch["action"], dt=dt)
        feat = self.rssm.feat(post)
        frames = image.shape[0] * image.shape[1]
        image_nll = 0.5 * SquaredError.apply(self.decoder(feat), image) / frames
        target = batch["reward"] if dt is None else batch["reward"] / dt
        reward_nll = 0.5 * (self.reward(feat).float() - target).square().mean()
        kl = gaussian_kl(post, prior).mean()
        loss = self.kl_scale * torch.clamp(kl, min=self.free_nats) + image_nll + reward_nll
        loss = loss + self.rssm.cell.penalty()
        # kl_clamped: 1 where the free-nats floor holds, so neither prior nor posterior gets
        # a KL gradient on this update (its mean over updates is the share of such updates).
        metrics = {"model_loss": loss, "image_loss": image_nll, "reward_loss": reward_nll,
                   "kl": kl, "kl_clamped": (kl < self.free_nats).float(),
                   "prior_ent": entropy(prior), "post_ent": entropy(post)}
        return loss, post, {k: v.detach() for k, v in metrics.items()}

    def observe_episode(self, episode: dict[str, np.ndarray]) -> State:
        """The posterior states [1, L + 1, ...] of one whole episode (image uint8
        [L + 1, 3, 64, 64], action [L + 1, A], and its recorded `repeat` if any: the filter
        steps over its intervals), filtered from its first frame on the model's device;
        under the caller's grad mode and autocast."""
        device = next(self.parameters()).device
        image = torch.as_tensor(episode["image"], device=device)[None]
        action = torch.as_tensor(episode["action"], dtype=torch.float32, device=device)[None]
        dt = self.episode_intervals(episode)
        post, _ = self.rssm.observe(self.encoder(preprocess(image)), action,
                                    dt=None if dt is None else dt[None])
        return post

    def episode_intervals(self, episode: dict[str, np.ndarray]) -> torch.Tensor | None:
        """dt [L + 1] of an episode on the model's device, from its recorded repeat; None
        for an episode at the training repeat or without a recorded repeat."""
        if REPEAT not in episode:
            return None
        dt = intervals(episode[REPEAT], self.action_repeat)
        return None if dt is None else torch.as_tensor(dt, device=next(self.parameters()).device)

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], context: int = 5
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Filter the first `context` frames, then predict the rest open-loop from the
        batch's actions (over the batch's intervals dt [B, T] if it has them). Returns
        images [B, T, 3, 64, 64] in [-0.5, 0.5] (reconstructions, then predictions) and
        rewards per step [B, T] (head x dt), fp32."""
        dt = batch.get("dt")
        embed = self.encoder(preprocess(batch["image"][:, :context]))
        post, _ = self.rssm.observe(embed, batch["action"][:, :context],
                                    dt=None if dt is None else dt[:, :context])
        prior = self.rssm.imagine(batch["action"][:, context:], post.map(lambda x: x[:, -1]),
                                  dt=None if dt is None else dt[:, context:])
        feat = torch.cat([self.rssm.feat(post), self.rssm.feat(prior)], 1)
        reward = self.reward(feat).float()
        return self.decoder(feat).float(), reward if dt is None else reward * dt

    @torch.no_grad()
    def open_loop(self, batch: dict[str, torch.Tensor], context: int = 5) -> torch.Tensor:
        """Truth / model / error video: uint8 [T, 3, 3 * 64, B * 64] for B sequences."""
        image = preprocess(batch["image"])
        model, _ = self.predict(batch, context)
        error = (model - image) / 2.0
        video = torch.cat([image, model, error], 3)  # rows: truth, model, error
        video = ((video + 0.5).clamp(0, 1) * 255).to(torch.uint8)
        return video.permute(1, 2, 3, 0, 4).reshape(*video.shape[1:4], -1)


def entropy(state: State) -> torch.Tensor:
    """Mean differential entropy of the diagonal Gaussian over the stochastic state."""
    return (0.5 * (1.0 + torch.log(2 * torch.pi * state.std.square()))).sum(-1).mean()
