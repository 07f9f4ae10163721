"""Environment wrappers: action repeat, actions in [-1, 1], time limit.

Each wraps an env with `reset() -> obs` and `step(action, render=True) -> (obs, reward,
done, info)`, and passes other attributes through (so `env.action_repeat` is the repeat of
a wrapped pixel task). `set_action_repeat` changes the repeat of a wrapped env between
episodes, keeping its physics and its task's random stream.
"""
from __future__ import annotations

from typing import Any

import numpy as np


class Wrapper:
    def __init__(self, env: Any) -> None:
        self.env = env

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self) -> dict[str, np.ndarray]:
        return self.env.reset()

    def step(self, action: np.ndarray, render: bool = True):
        return self.env.step(action, render)


class ActionRepeat(Wrapper):
    """Repeat each action `amount` times, sum the rewards, render only the last frame.

    The inner env must not end episodes itself (DMC tasks do not; `TimeLimit` goes outside).
    """

    def __init__(self, env: Any, amount: int) -> None:
        super().__init__(env)
        self.amount = amount

    @property
    def action_repeat(self) -> int:
        """Physics steps per agent step: what an episode of this env records."""
        return self.amount

    def step(self, action: np.ndarray, render: bool = True):
        total = 0.0
        for repeat in range(self.amount):
            obs, reward, done, info = self.env.step(action, render and repeat == self.amount - 1)
            total += reward
        return obs, total, done, info


class NormalizeActions(Wrapper):
    """Agent actions in [-1, 1]^d, mapped affinely to the task's bounds."""

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self._low, self._high = env.action_low, env.action_high
        self.action_low = -np.ones_like(self._low)
        self.action_high = np.ones_like(self._high)

    def step(self, action: np.ndarray, render: bool = True):
        action = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        return self.env.step(self._low + (action + 1.0) / 2.0 * (self._high - self._low), render)


class TimeLimit(Wrapper):
    """End the episode (`done`) after `duration` agent steps."""

    def __init__(self, env: Any, duration: int) -> None:
        super().__init__(env)
        self.duration = duration
        self._step = 0

    def reset(self) -> dict[str, np.ndarray]:
        self._step = 0
        return self.env.reset()

    def step(self, action: np.ndarray, render: bool = True):
        obs, reward, done, info = self.env.step(action, render)
        self._step += 1
        return obs, reward, done or self._step >= self.duration, info


def set_action_repeat(env: Any, amount: int, time_limit: int) -> None:
    """Make a wrapped env (`envs.make_env`) repeat each action `amount` times and end its
    episodes after `time_limit // amount` agent steps (the same physical duration), from
    its next reset on. Raises ValueError if the chain has no ActionRepeat or TimeLimit."""
    found: dict[type, Wrapper] = {}
    layer = env
    while isinstance(layer, Wrapper):
        found.setdefault(type(layer), layer)
        layer = layer.env
    if ActionRepeat not in found or TimeLimit not in found:
        raise ValueError(f"{type(env).__name__} has no ActionRepeat and TimeLimit wrappers")
    if amount < 1:
        raise ValueError(f"action repeat {amount!r} must be >= 1")
    found[ActionRepeat].amount = amount
    found[TimeLimit].duration = time_limit // amount
