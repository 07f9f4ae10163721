"""Environments: `make_env(config)` builds a wrapped pixel DMC task (`dmc_*`) or a
Gymnasium MuJoCo task from states (`gym_*`, envs/gym.py)."""
from __future__ import annotations

from typing import Any

from envs import gym as gym_tasks
from envs.dmc import DMCEnv, RenderingError, split_task
from envs.dmc import task_names as dmc_task_names
from envs.wrappers import ActionRepeat, NormalizeActions, TimeLimit

__all__ = ["make_env", "check_task", "task_names", "RenderingError", "TaskError", "DMCEnv"]


class TaskError(ValueError):
    """An unknown task name; the message names close matches."""


def task_names() -> list[str]:
    """All tasks: the pixel DMC ones (`dmc_*`), then the state Gymnasium ones (`gym_*`)."""
    return dmc_task_names() + gym_tasks.task_names()


def check_task(name: str) -> None:
    """Raise TaskError naming close matches if `name` is not a known task."""
    if gym_tasks.is_gym_task(name):
        return
    try:
        split_task(name)
    except KeyError:
        import difflib
        names = task_names()
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise TaskError(f"unknown task {name!r}{hint} (`python train.py --help` lists "
                         f"all {len(names)} tasks)") from None


def make_env(config: Any, seed: int) -> Any:
    """The task of `config` with action repeat, actions in [-1, 1] and the time limit.

    Episodes last `time_limit // action_repeat` agent steps; observations are
    {'image': uint8 [3, image_size, image_size]}. A `gym_*` task is an `envs.gym.GymEnv`
    (state observations, episodes of at most `mf_max_ep_len` env steps).
    """
    if gym_tasks.is_gym_task(config.task):
        return gym_tasks.GymEnv(config.task, seed, config.mf_max_ep_len)
    env = DMCEnv(config.task, config.image_size, seed, config.render_quality)
    env = ActionRepeat(env, config.action_repeat)
    env = NormalizeActions(env)
    return TimeLimit(env, config.time_limit // config.action_repeat)
