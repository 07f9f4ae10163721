"""Which trainer and agent a variant uses: the registry train.py and the state trainer read.

Pixel variants (dreamer/config.py PIXEL_VARIANTS) train with `dreamer.trainer.Trainer`
(Dreamer and its world-model variants); state variants with
`dreamer.state_trainer.StateTrainer` and the agent class below (ae_sac and noda_sac are
SAC plus the simulator the state trainer adds).
"""
from __future__ import annotations

from typing import Any

from dreamer import config as configuration

STATE_AGENTS = {"sac": "dreamer.sac:SAC", "td3": "dreamer.td3:TD3",
                "ae_sac": "dreamer.sac:SAC", "noda_sac": "dreamer.sac:SAC"}
assert set(STATE_AGENTS) == set(configuration.STATE_VARIANTS)


def _load(path: str) -> Any:
    import importlib
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def _trainer_path(variant: str) -> str:
    """'module:Class' of the trainer that runs `variant`."""
    return ("dreamer.state_trainer:StateTrainer" if variant in STATE_AGENTS
            else "dreamer.trainer:Trainer")


def trainer_module(variant: str) -> Any:
    """The module whose trainer class and `eval_rule` run `variant`."""
    import importlib
    return importlib.import_module(_trainer_path(variant).split(":")[0])


def make_trainer(config: Any, logdir: Any) -> Any:
    return _load(_trainer_path(config.variant))(config, logdir)


def make_agent(config: Any, obs_dim: int, action_dim: int, device: Any) -> Any:
    return _load(STATE_AGENTS[config.variant])(config, obs_dim, action_dim, device)
