"""The project's configuration: `configs.yaml`'s blocks composed for a variant, and checked.

`compose(["defaults", "cpu"], "ode", {"seed": 1})` merges the blocks left to right, then the
variant's block, then the flags (`dreamer.common.config` does the merging and typing), and
validates the result: the allowed values of each key (from the registries of the parts
they choose), ranges, and the constraints between keys. Every check runs before anything
is written; each failure is one `ConfigError` naming the bad value and what is allowed.
"""
from __future__ import annotations

import pathlib
from typing import Any, Sequence

from dreamer import registry
from dreamer.common.config import (Config, ConfigError, check_type, closest, load,
                                   parse_overrides, parse_value, save)
from dreamer.common.config import load_blocks as _load_blocks
from dreamer.common.config import merge
from dreamer.pixel.objectives import OBJECTIVES
from dreamer.state.schedule import SCHEDULES
from models.kernels import KERNELS
from models.ode import (BACKENDS, FIELD_INITS, FIELDS, INITIAL_STATES, METHODS,
                        SMOOTH_ACTIVATIONS)
from models.registry import CELLS

__all__ = ["Config", "ConfigError", "check_type", "closest", "compose", "load", "load_blocks",
           "parse_overrides", "parse_value", "save", "validate"]

CONFIG_PATH = pathlib.Path(__file__).resolve().parent.parent / "configs.yaml"
PIXEL_VARIANTS = registry.PIXEL_VARIANTS
STATE_VARIANTS = registry.STATE_VARIANTS
VARIANTS = registry.NAMES
CHOICES = {
    "variant": VARIANTS,
    "precision": ("32", "bf16", "auto"),
    "render_quality": ("paper", "fast"),
    "cell": tuple(CELLS),
    "ode_field": tuple(FIELDS),
    "ode_method": METHODS,
    "ode_act": ("elu", "tanh", "softplus"),
    "ode_init": FIELD_INITS,
    "ode_initial": INITIAL_STATES,
    "ode_backend": BACKENDS,
    "eval_action": ("sample_mode", "tanh_mean"),
    "kernels": KERNELS,
    "objective": tuple(OBJECTIVES),
    "sim_transition": ("ode", "mlp"),
    "sim_schedule": SCHEDULES,
    "td3_noise_units": ("env", "normalized"),
}
POSITIVE = ("steps", "action_repeat", "time_limit", "image_size", "train_every",
            "eval_every", "eval_episodes", "log_every", "checkpoint_every", "batch_size",
            "batch_length", "replay_ram_steps", "cnn_depth", "deter", "stoch", "hidden",
            "units", "reward_layers", "horizon", "value_layers", "actor_layers", "ode_steps",
            "ode_hidden", "ode_layers", "model_lr", "value_lr", "actor_lr", "adam_eps",
            "grad_clip", "ode_tau", "ode_rtol", "ode_atol", "max_nonfinite",
            "bird_buffer_episodes", "actor_init_std", "actor_mean_scale",
            "eval_mode_samples", "mf_hidden", "mf_layers", "mf_lr", "mf_batch_size",
            "model_batch_size", "mf_replay_size", "mf_update_every", "mf_max_ep_len",
            "mf_eval_every", "mf_eval_episodes", "mf_threads", "sac_alpha", "td3_policy_delay",
            "sim_hidden", "sim_layers", "sim_ode_hidden", "sim_lr", "sim_every",
            "sim_buffer_size", "mf_updates_per_step", "sim_updates_per_step")
NON_NEGATIVE = ("seed", "prefill", "train_steps", "pretrain", "expl_noise", "video_every",
                "free_nats", "kl_scale", "min_std", "actor_min_std", "ode_dof",
                "bird_reweight_clip", "bird_ent_alpha", "actor_entropy", "value_target_every",
                "actor_lr_drop_at", "ode_reg_kinetic", "ode_reg_jacobian",
                "mf_start_steps",
                "mf_update_after",
                "td3_act_noise", "td3_target_noise", "td3_noise_clip", "sim_weight_decay",
                "sim_updates", "sim_rollout", "sim_branches")
UNIT_INTERVAL = ("gamma", "lambda_", "mf_polyak", "sim_mu", "sim_imagined_ratio")


def load_blocks(path: pathlib.Path = CONFIG_PATH) -> dict[str, dict[str, Any]]:
    """All named blocks of `configs.yaml` (or of `path`)."""
    return _load_blocks(path)


def compose(names: Sequence[str], variant: str | None = None,
            overrides: dict[str, Any] | None = None,
            blocks: dict[str, dict[str, Any]] | None = None) -> Config:
    """Merge `defaults`, the named blocks, the variant block and the overrides; validate."""
    blocks = load_blocks() if blocks is None else blocks
    if variant is not None and variant not in VARIANTS:
        raise ConfigError(f"unknown variant {variant!r}{closest(variant, VARIANTS)}; "
                          f"allowed: {', '.join(VARIANTS)}")
    config = merge(blocks, list(names) + ([variant] if variant else []))
    if variant:
        config["variant"] = variant
    config.update(overrides or {})
    validate(config)
    return config


def training_repeats(config: Config) -> list[int]:
    """The action repeats episodes are collected at, in turn (`train_repeats`, "": just
    `action_repeat`); ConfigError for anything but positive integers separated by commas."""
    text = str(config.train_repeats).strip()
    if not text:
        return [config.action_repeat]
    try:
        repeats = [int(part) for part in text.split(",")]
    except ValueError:
        repeats = []
    if not repeats or min(repeats) < 1:
        raise ConfigError(f"train_repeats={config.train_repeats!r} is not allowed; allowed: "
                          f"\"\" (action_repeat only) or action repeats >= 1 separated by "
                          f"commas, e.g. \"1,4\"")
    return repeats


def check_repeats(config: Config) -> None:
    """`train_repeats`, `eval_repeat` and the episode length at the longest repeat."""
    repeats = training_repeats(config)
    if config.eval_repeat < 0:
        raise ConfigError(f"eval_repeat={config.eval_repeat!r} must be >= 0 (0: action_repeat)")
    if config.variant in STATE_VARIANTS and (config.train_repeats or config.eval_repeat):
        raise ConfigError(f"train_repeats={config.train_repeats!r}, eval_repeat="
                          f"{config.eval_repeat!r}: state variant {config.variant!r} repeats "
                          f"no actions; use \"\" and 0")
    longest = max(repeats + [config.action_repeat, config.eval_repeat])
    episode_steps = config.time_limit // longest
    if config.batch_length > episode_steps + 1:
        which = "action_repeat" if longest == config.action_repeat else "the longest repeat"
        raise ConfigError(
            f"batch_length={config.batch_length} exceeds the episode length "
            f"({episode_steps} agent steps + 1 = time_limit {config.time_limit} / "
            f"{which} {longest} + 1)")


def validate(config: Config) -> None:
    """Choices, ranges and cross-key constraints."""
    for key, allowed in CHOICES.items():
        if config[key] not in allowed:
            raise ConfigError(f"{key}={config[key]!r} is not allowed{closest(str(config[key]), allowed)}; "
                              f"allowed: {', '.join(allowed)}")
    for key in POSITIVE:
        if not config[key] > 0:
            raise ConfigError(f"{key}={config[key]!r} must be > 0")
    for key in NON_NEGATIVE:
        if not config[key] >= 0:
            raise ConfigError(f"{key}={config[key]!r} must be >= 0")
    for key in UNIT_INTERVAL:
        if not 0 <= config[key] <= 1:
            raise ConfigError(f"{key}={config[key]!r} must be in [0, 1]")
    if not 0 < config.actor_lr_drop <= 1:
        raise ConfigError(f"actor_lr_drop={config.actor_lr_drop!r} must be in (0, 1]")
    family = registry.family_of(config.task)
    if family is not None and family.name != registry.VARIANTS[config.variant].family:
        allowed = [v.name for v in registry.VARIANT_TABLE if v.family == family.name]
        raise ConfigError(f"variant {config.variant!r} does not run on the {family.name} "
                          f"({family.task_prefix}*) task {config.task!r}; variants for it: "
                          f"{', '.join(allowed)}")
    if config.variant in STATE_VARIANTS:
        if config.action_repeat != 1:
            raise ConfigError(f"action_repeat={config.action_repeat} is not supported by "
                              f"state variant {config.variant!r} (the paper's MuJoCo runs "
                              f"repeat no actions); use 1")
        if config.ode_initial != "state":
            raise ConfigError(f"ode_initial={config.ode_initial!r} is for the pixel RSSM; the "
                              f"state simulator integrates u = f(s) itself; use state")
    if config.sim_rollout_schedule:
        parts = config.sim_rollout_schedule.split(",")
        try:
            a, b, lo, hi = (float(p) for p in parts)
        except ValueError:
            a = b = lo = hi = -1.0
        if len(parts) != 4 or not (0 <= a <= b and 1 <= lo and 1 <= hi):
            raise ConfigError(f"sim_rollout_schedule={config.sim_rollout_schedule!r} must be "
                              f"'a,b,lo,hi' with 0 <= a <= b (env steps) and lengths lo, hi >= 1")
    if config.image_size != 64:
        raise ConfigError(f"image_size={config.image_size} is not supported; the conv "
                          f"encoder and decoder are built for 64")
    check_repeats(config)
    if config.ode_field == "hamiltonian" and config.ode_dof == 0 and config.deter % 2:
        raise ConfigError(f"deter={config.deter} must be even for ode_field=hamiltonian "
                          f"(h = (q, p)), or set ode_dof")
    if config.ode_field == "hamiltonian" and config.ode_act not in SMOOTH_ACTIVATIONS:
        raise ConfigError(f"ode_act={config.ode_act!r} is not allowed with ode_field="
                          f"hamiltonian (dH/du needs curvature); allowed: "
                          f"{', '.join(SMOOTH_ACTIVATIONS)}")
    device = config.device
    if not (device in ("auto", "cpu", "cuda") or
            (device.startswith("cuda:") and device[5:].isdigit())):
        raise ConfigError(f"device={device!r} is not allowed; allowed: auto, cpu, cuda, cuda:N")
