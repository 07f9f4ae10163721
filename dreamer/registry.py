"""The variants, one row each: what `--variant NAME` trains, and with what.

Each row names a variant, its family (which tasks and which trainer), the one component it
changes, the agent class, and the label tables and figures print. What the variant sets
lives in the `configs.yaml` block of the same name (a test checks that every row has one).
Config validation, `train.py --help`, the sweep, the report and the trainers read this
table; adding a variant is a row here, a block there, and the component it names
(docs/extending.md).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Family:
    """Tasks of one kind and the trainer that runs them."""
    name: str
    task_prefix: str  # tasks of this family start with it (dmc_*, gym_*)
    trainer: str      # 'module:Class'


FAMILIES = {
    "pixel": Family("pixel", "dmc_", "dreamer.pixel.trainer:Trainer"),
    "state": Family("state", "gym_", "dreamer.state.trainer:StateTrainer"),
}


@dataclass(frozen=True)
class Variant:
    name: str          # --variant and its configs.yaml block
    family: str        # a key of FAMILIES
    label: str         # in tables and figures
    component: str     # what it changes, in a phrase
    agent: str         # 'module:Class' of the agent the trainer builds
    simulator: bool = False  # state family: SAC trained on imagined transitions as well


PIXEL_AGENT = "dreamer.pixel.agent:Dreamer"
VARIANT_TABLE = (
    Variant("gru", "pixel", "Dreamer", "RSSM cell: Dreamer's GRU (baseline)", PIXEL_AGENT),
    Variant("gru_dt", "pixel", "Dreamer (GRU + dt)",
            "RSSM cell: a GRU told each step's interval (dt as one more input)", PIXEL_AGENT),
    Variant("ode", "pixel", "NODA-Dreamer", "RSSM cell: neural ODE (NODA)", PIXEL_AGENT),
    Variant("ode_hamiltonian", "pixel", "NODA-Hamiltonian",
            "RSSM cell: ODE with a Hamiltonian field", PIXEL_AGENT),
    Variant("bird", "pixel", "BIRD", "objective: BIRD's (imagination/reality weights + "
            "entropy)", PIXEL_AGENT),
    Variant("ode_bird", "pixel", "NODA-BIRD", "RSSM cell: neural ODE; objective: BIRD's",
            PIXEL_AGENT),
    Variant("dreamer_window", "pixel", "Dreamer (BIRD's window)",
            "Dreamer on BIRD's replay window (BIRD with weights 1, alpha 0)", PIXEL_AGENT),
    Variant("td3", "state", "TD3", "agent: TD3 (Spinning Up's)", "dreamer.state.td3:TD3"),
    Variant("sac", "state", "SAC", "agent: SAC (Spinning Up's)", "dreamer.state.sac:SAC"),
    Variant("sac_b256", "state", "SAC (batch 256)",
            "control: SAC at the model-based variants' batch", "dreamer.state.sac:SAC"),
    Variant("sac_utd", "state", "SAC (batch 256, updates as branched)",
            "control: SAC at the branched schedule's updates per env step, no model",
            "dreamer.state.sac:SAC"),
    Variant("ae_sac", "state", "AE-SAC", "SAC + an autoencoder simulator, MLP transition",
            "dreamer.state.sac:SAC", simulator=True),
    Variant("noda_sac", "state", "NODA-SAC", "SAC + the NODA simulator (ODE transition)",
            "dreamer.state.sac:SAC", simulator=True),
    Variant("noda_sac_rk4", "state", "NODA-SAC (rk4 x2)",
            "NODA-SAC with two fixed rk4 steps over tau (8 NFE) for the authors' dopri5 1e-7",
            "dreamer.state.sac:SAC", simulator=True),
)
VARIANTS = {v.name: v for v in VARIANT_TABLE}
NAMES = tuple(VARIANTS)
PIXEL_VARIANTS = tuple(v.name for v in VARIANT_TABLE if v.family == "pixel")
STATE_VARIANTS = tuple(v.name for v in VARIANT_TABLE if v.family == "state")


def family_of(task: str) -> Family | None:
    """The family whose tasks start like `task`, or None."""
    return next((f for f in FAMILIES.values() if task.startswith(f.task_prefix)), None)


def is_state_task(task: str) -> bool:
    """Whether `task` belongs to the state family (gym_*), whatever trained it."""
    family = family_of(task)
    return family is not None and family.name == "state"


def label(name: str) -> str:
    """The table label of a variant (other run names, e.g. bench's sb3_sac, as they are)."""
    return VARIANTS[name].label if name in VARIANTS else name


def load(path: str) -> Any:
    """'module:Name' -> the object."""
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def trainer_module(variant: str) -> Any:
    """The module of the trainer that runs `variant` (its trainer class and `eval_rule`)."""
    return importlib.import_module(FAMILIES[VARIANTS[variant].family].trainer.split(":")[0])


def make_trainer(config: Any, logdir: Any) -> Any:
    return load(FAMILIES[VARIANTS[config.variant].family].trainer)(config, logdir)


def make_agent(config: Any, *args: Any, **kwargs: Any) -> Any:
    """The variant's agent, built from the config and the trainer's arguments."""
    return load(VARIANTS[config.variant].agent)(config, *args, **kwargs)
