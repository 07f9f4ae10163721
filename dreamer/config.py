"""Configuration: named blocks from `configs.yaml`, composed left to right, then flags.

A config is one flat set of named values (`Config`, a dict with attribute access). Every
key must exist in the `defaults` block, whose value fixes the key's type. All checks run
before anything is written, and each failure is one `ConfigError` naming the bad value
and what is allowed.
"""
from __future__ import annotations

import difflib
import io
import pathlib
from typing import Any, Iterable, Sequence

from ruamel.yaml import YAML

from dreamer.checkpoint import atomic_write
from dreamer.objectives import OBJECTIVES
from models.kernels import KERNELS
from models.ode import (BACKENDS, FIELD_INITS, FIELDS, INITIAL_STATES, METHODS,
                        SMOOTH_ACTIVATIONS)
from models.registry import CELLS

CONFIG_PATH = pathlib.Path(__file__).resolve().parent.parent / "configs.yaml"
PIXEL_VARIANTS = ("gru", "ode", "ode_hamiltonian", "bird", "ode_bird", "dreamer_window")
STATE_VARIANTS = ("sac", "td3", "ae_sac", "noda_sac")  # gym_* tasks (dreamer/state_trainer.py)
VARIANTS = PIXEL_VARIANTS + STATE_VARIANTS
STATE_TASK_PREFIX = "gym_"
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
            "sim_buffer_size")
NON_NEGATIVE = ("seed", "prefill", "train_steps", "pretrain", "expl_noise", "video_every",
                "free_nats", "kl_scale", "min_std", "actor_min_std", "ode_dof",
                "bird_reweight_clip", "bird_ent_alpha", "actor_entropy", "value_target_every",
                "actor_lr_drop_at",
                "mf_start_steps",
                "mf_update_after",
                "td3_act_noise", "td3_target_noise", "td3_noise_clip", "sim_weight_decay",
                "sim_updates", "sim_rollout")
UNIT_INTERVAL = ("gamma", "lambda_", "mf_polyak", "sim_mu")


class ConfigError(ValueError):
    """A bad configuration value; the message names it and what is allowed."""


class Config(dict):
    """A flat mapping of named values with attribute access (`config.batch_size`)."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None


def closest(name: str, allowed: Iterable[str]) -> str:
    """A ' (did you mean X?)' hint for a misspelled name, or ''."""
    match = difflib.get_close_matches(name, list(allowed), n=1, cutoff=0.6)
    return f" (did you mean {match[0]!r}?)" if match else ""


def load_blocks(path: pathlib.Path = CONFIG_PATH) -> dict[str, dict[str, Any]]:
    """All named blocks of a configs file."""
    with open(path) as f:
        blocks = YAML(typ="safe").load(f)
    if not isinstance(blocks, dict) or "defaults" not in blocks:
        raise ConfigError(f"{path}: expected named blocks including 'defaults'")
    return blocks


def parse_value(key: str, text: str, like: Any) -> Any:
    """Parse a flag's text as the type of the default value `like`."""
    if isinstance(like, bool):
        lowered = text.lower()
        if lowered in ("true", "1", "yes"):
            return True
        if lowered in ("false", "0", "no"):
            return False
        raise ConfigError(f"--{key}: expected a boolean (true/false), got {text!r}")
    for kind in (int, float):
        if isinstance(like, kind):
            try:
                value = float(text) if kind is float else int(text)
            except ValueError:
                raise ConfigError(
                    f"--{key}: expected {kind.__name__}, got {text!r}") from None
            return value
    return text


def check_type(key: str, value: Any, like: Any, origin: str) -> Any:
    """Check a block's value against the default's type (an int is a valid float)."""
    if isinstance(like, bool) or isinstance(value, bool):
        ok = isinstance(value, bool) and isinstance(like, bool)
    elif isinstance(like, float):
        ok = isinstance(value, (int, float))
        value = float(value) if ok else value
    else:
        ok = isinstance(value, type(like))
    if not ok:
        raise ConfigError(f"{origin}: {key} must be {type(like).__name__}, "
                          f"got {value!r} ({type(value).__name__})")
    return value


def parse_overrides(args: Sequence[str], defaults: dict[str, Any]) -> dict[str, Any]:
    """`['--batch_size', '16', '--ode_method=euler']` -> typed values."""
    overrides: dict[str, Any] = {}
    items = list(args)
    while items:
        flag = items.pop(0)
        if not flag.startswith("--") or flag == "--":
            raise ConfigError(f"unexpected argument {flag!r}: expected --key value")
        key, eq, text = flag[2:].partition("=")
        key = key.replace("-", "_") if key.replace("-", "_") in defaults else key
        if key not in defaults:
            raise ConfigError(f"unknown config key --{key}{closest(key, defaults)}; "
                              f"see configs.yaml for all keys")
        if not eq:
            if not items or items[0].startswith("--"):
                raise ConfigError(f"--{key} needs a value")
            text = items.pop(0)
        overrides[key] = parse_value(key, text, defaults[key])
    return overrides


def compose(names: Sequence[str], variant: str | None = None,
            overrides: dict[str, Any] | None = None,
            blocks: dict[str, dict[str, Any]] | None = None) -> Config:
    """Merge `defaults`, the named blocks, the variant block and the overrides."""
    blocks = load_blocks() if blocks is None else blocks
    defaults = blocks["defaults"]
    merged = dict(defaults)
    if variant is not None and variant not in VARIANTS:
        raise ConfigError(f"unknown variant {variant!r}{closest(variant, VARIANTS)}; "
                          f"allowed: {', '.join(VARIANTS)}")
    chain = list(names) + ([variant] if variant else [])
    for name in chain:
        if name not in blocks:
            raise ConfigError(f"unknown config block {name!r}{closest(name, blocks)}; "
                              f"allowed: {', '.join(blocks)}")
        for key, value in (blocks[name] or {}).items():
            if key not in defaults:
                raise ConfigError(f"block {name!r}: unknown key {key!r}"
                                  f"{closest(key, defaults)}")
            merged[key] = check_type(key, value, defaults[key], f"block {name!r}")
    if variant:
        merged["variant"] = variant
    merged.update(overrides or {})
    config = Config(merged)
    validate(config)
    return config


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
    state_task = config.task.startswith(STATE_TASK_PREFIX)
    if state_task != (config.variant in STATE_VARIANTS):
        family = "state (gym_*)" if state_task else "pixel (dmc_*)"
        allowed = STATE_VARIANTS if state_task else PIXEL_VARIANTS
        raise ConfigError(f"variant {config.variant!r} does not run on the {family} task "
                          f"{config.task!r}; variants for it: {', '.join(allowed)}")
    if config.variant in STATE_VARIANTS:
        if config.action_repeat != 1:
            raise ConfigError(f"action_repeat={config.action_repeat} is not supported by "
                              f"state variant {config.variant!r} (the paper's MuJoCo runs "
                              f"repeat no actions); use 1")
        if config.ode_initial != "state":
            raise ConfigError(f"ode_initial={config.ode_initial!r} is for the pixel RSSM; the "
                              f"state simulator integrates u = f(s) itself; use state")
        if config.variant in ("ae_sac", "noda_sac") and config.ode_dof == 0:
            raise ConfigError(f"ode_dof=0: variant {config.variant!r} needs K > 0 "
                              f"(the simulator's latent is 2K)")
    if config.image_size != 64:
        raise ConfigError(f"image_size={config.image_size} is not supported; the conv "
                          f"encoder and decoder are built for 64")
    episode_steps = config.time_limit // config.action_repeat
    if config.batch_length > episode_steps + 1:
        raise ConfigError(
            f"batch_length={config.batch_length} exceeds the episode length "
            f"({episode_steps} agent steps + 1 = time_limit {config.time_limit} / "
            f"action_repeat {config.action_repeat} + 1)")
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


def save(config: Config, path: pathlib.Path) -> None:
    """Write the config as YAML, atomically."""
    text = io.StringIO()
    YAML(typ="safe").dump(dict(config), text)
    atomic_write(path, text.getvalue())


def load(path: pathlib.Path) -> dict[str, Any]:
    with open(path) as f:
        return YAML(typ="safe").load(f)
