"""Pixel environments: `make_env(config)` builds a wrapped DMC task."""
from __future__ import annotations

from typing import Any

from envs.dmc import DMCEnv, RenderingError, split_task, task_names
from envs.wrappers import ActionRepeat, NormalizeActions, TimeLimit

__all__ = ["make_env", "check_task", "task_names", "RenderingError", "TaskError", "DMCEnv"]


class TaskError(ValueError):
    """An unknown task name; the message names close matches."""


def check_task(name: str) -> None:
    """Raise TaskError naming close matches if `name` is not a known task."""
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
    {'image': uint8 [3, image_size, image_size]}.
    """
    env = DMCEnv(config.task, config.image_size, seed, config.render_quality)
    env = ActionRepeat(env, config.action_repeat)
    env = NormalizeActions(env)
    return TimeLimit(env, config.time_limit // config.action_repeat)
