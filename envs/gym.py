"""Gymnasium MuJoCo tasks from states, for the model-free half of the paper (Table 1, top).

Task names are `gym_<task>` (`GYM_TASKS`). The paper used Gym's -v2/-v3 tasks on
mujoco-py; these are Gymnasium's maintained -v5 versions on the `mujoco` bindings
(Pendulum: -v1; the paper's extra figure used -v0). Differences that matter:

* Ant-v5 observes 105 numbers (27 positions and velocities + 78 clipped contact forces,
  `include_cfrc_ext_in_observation=True` by default); Ant-v2's 111 had contact forces that
  mujoco-py >= 2.0 left at zero, and Ant-v3 observed 27 unless asked for them. Ant-v5 also
  counts the contact cost in its reward and its healthy z range is (0.2, 1.0) as in v3.
* Hopper-v5 (11), HalfCheetah-v5 (17) and InvertedPendulum-v5 (4) observe what v2/v3 did;
  their dynamics model files are the same, and v5 fixes small bugs (e.g. Hopper's and
  InvertedPendulum's reward on the terminal step).

`GymEnv` gives float32 observations, takes actions in [-1, 1]^d (mapped affinely to the
task's bounds) and ends episodes at the task's own termination (`terminated`: the value
of the next state is not bootstrapped) or at `max_steps` (`truncated`: it is).
`terminal(obs)` is each task's termination rule on (batches of) observations, which the
NODA simulator's imagined transitions use (the model predicts no `done`).
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np


def _never(obs: np.ndarray) -> np.ndarray:
    return np.zeros(obs.shape[:-1], bool)


def _hopper(obs: np.ndarray) -> np.ndarray:
    """Hopper-v5's unhealthy rule on obs = (z, angle, ...): the state outside [-100, 100],
    z <= 0.7, or |angle| >= 0.2 (the positions exclude x)."""
    z, angle = obs[..., 0], obs[..., 1]
    healthy = (np.abs(obs[..., 1:]) < 100).all(-1) & (z > 0.7) & (np.abs(angle) < 0.2)
    return ~healthy


def _inverted_pendulum(obs: np.ndarray) -> np.ndarray:
    """InvertedPendulum-v5: the pole's angle beyond 0.2 rad (or a non-finite state)."""
    return ~(np.isfinite(obs).all(-1) & (np.abs(obs[..., 1]) <= 0.2))


def _ant(obs: np.ndarray) -> np.ndarray:
    """Ant-v5: the torso's z outside [0.2, 1.0] (or a non-finite state)."""
    z = obs[..., 0]
    return ~(np.isfinite(obs).all(-1) & (z >= 0.2) & (z <= 1.0))


# name -> (Gymnasium id, termination rule on observations)
GYM_TASKS: dict[str, tuple[str, Callable[[np.ndarray], np.ndarray]]] = {
    "gym_inverted_pendulum": ("InvertedPendulum-v5", _inverted_pendulum),
    "gym_half_cheetah": ("HalfCheetah-v5", _never),
    "gym_hopper": ("Hopper-v5", _hopper),
    "gym_ant": ("Ant-v5", _ant),
    "gym_pendulum": ("Pendulum-v1", _never),
}


def task_names() -> list[str]:
    return list(GYM_TASKS)


def is_gym_task(name: str) -> bool:
    return name in GYM_TASKS


class GymEnv:
    """One Gymnasium task: `reset() -> obs`, `step(action) -> (obs, reward, terminated,
    truncated)`; float32 observations; actions in [-1, 1]."""

    def __init__(self, name: str, seed: int, max_steps: int = 1000) -> None:
        import gymnasium

        env_id, self._terminal = GYM_TASKS[name]
        spec_limit = gymnasium.spec(env_id).max_episode_steps or max_steps
        self.max_steps = min(max_steps, spec_limit)  # Pendulum-v1 keeps its 200
        # no TimeLimit wrapper: this class counts steps (one step call less per env step)
        self.env = gymnasium.make(env_id, max_episode_steps=None).unwrapped
        self.name = name
        self.obs_dim = int(self.env.observation_space.shape[0])
        self.action_dim = int(self.env.action_space.shape[0])
        low = self.env.action_space.low.astype(np.float64)
        high = self.env.action_space.high.astype(np.float64)
        self._scale, self._offset = (high - low) / 2.0, (high + low) / 2.0
        self._seed = seed
        self._seeded = False
        self._t = 0

    def reset(self) -> np.ndarray:
        if not self._seeded:  # the first reset seeds the env's RNG; later ones draw from it
            obs, _ = self.env.reset(seed=self._seed)
            self._seeded = True
        else:
            obs, _ = self.env.reset()
        self._t = 0
        return obs.astype(np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        action = np.clip(action, -1.0, 1.0) * self._scale + self._offset
        obs, reward, terminated, _, _ = self.env.step(action)
        self._t += 1
        return obs.astype(np.float32), float(reward), bool(terminated), self._t >= self.max_steps

    def terminal(self, obs: np.ndarray) -> np.ndarray:
        """The task's termination rule on observations [..., obs_dim] -> bool [...]."""
        return self._terminal(obs)

    # RNG state, for checkpoints taken between episodes
    def rng_state(self) -> dict[str, Any]:
        state = self.env.np_random.bit_generator.state if self._seeded else None
        return {"seeded": self._seeded, "state": state}

    def load_rng_state(self, saved: dict[str, Any]) -> None:
        if saved["seeded"]:
            self.env.reset(seed=self._seed)  # creates the generator, then its state is set
            self.env.np_random.bit_generator.state = saved["state"]
        self._seeded = bool(saved["seeded"])

    def close(self) -> None:
        self.env.close()
