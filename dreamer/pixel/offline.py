"""A world model trained on a fixed set of episodes (no acting, no behaviour): what the
world-model study and the reward-pricing diagnostic train."""
from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np
import torch

from dreamer.common.torch_setup import make_adam, resolve_precision
from dreamer.pixel.replay import sample_chunks
from dreamer.pixel.world_model import WorldModel
from models.kernels import use_kernels


def to_device(batch: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v).to(device) for k, v in batch.items()}


def train_world_model(config: Any, episodes: list[dict], updates: int, seed: int,
                      device: torch.device, action_dim: int, init: WorldModel | None = None,
                      parts: Sequence[str] = (), probe: Callable[[WorldModel, int], None] | None = None,
                      probe_every: int = 0, label: str = "") -> tuple[WorldModel, float]:
    """Train a fresh world model (optionally starting `parts` from `init`) for `updates`;
    with a `label`, print the loss and the elapsed time ten times along the way. Episodes
    may mix action repeats (their recorded `repeat`; none: `config.action_repeat`): batches
    then carry dt (`dreamer.pixel.replay.sample_chunks`)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = WorldModel(config, action_dim).to(device)
    for net in (model.encoder, model.decoder):
        use_kernels(net, config.kernels, device)  # as the agent does
    for part in parts:  # e.g. "rssm.cell", "encoder"
        model.get_submodule(part).load_state_dict(init.get_submodule(part).state_dict())
    optimizer = make_adam(list(model.parameters()), config.model_lr, config.adam_eps)
    bf16 = resolve_precision(config.precision, device) == "bf16"
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16)
    start = time.perf_counter()
    for update in range(updates):
        if probe and probe_every and update % probe_every == 0:
            probe(model, update)
        batch = to_device(sample_chunks(episodes, config.batch_size, config.batch_length, rng,
                                        config.action_repeat), device)
        with autocast:
            loss, _, _ = model.loss(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        if label and (update + 1) % max(1, updates // 10) == 0:
            print(f"{label}: update {update + 1}/{updates}, loss {float(loss.detach()):.4g}, "
                  f"{time.perf_counter() - start:.0f} s", flush=True)
    if probe:
        probe(model, updates)
    return model, time.perf_counter() - start
