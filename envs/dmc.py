"""DeepMind Control Suite tasks from pixels, rendered off-screen by MuJoCo (EGL by default)."""
from __future__ import annotations

import os
from typing import Any

import numpy as np

RENDER_HELP = ("MuJoCo could not render off-screen with MUJOCO_GL={gl!r}: {error}. "
               "Use MUJOCO_GL=egl (needs libEGL, e.g. Debian's libegl-mesa0 on a CPU or the "
               "NVIDIA driver on a GPU) or MUJOCO_GL=osmesa (software, needs libosmesa6).")


class RenderingError(RuntimeError):
    """Off-screen rendering is unavailable; the message says how to fix it."""


def _suite():
    """dm_control.suite, imported with MUJOCO_GL=egl unless the user chose a backend."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        from dm_control import suite
    except Exception as error:  # dm_control validates MUJOCO_GL at import time
        raise RenderingError(RENDER_HELP.format(gl=os.environ["MUJOCO_GL"],
                                                error=str(error).splitlines()[0].rstrip("."))) from None
    return suite


def task_names() -> list[str]:
    """All pixel DMC tasks, as `dmc_<domain>_<task>`."""
    return [f"dmc_{domain}_{task}" for domain, task in _suite().ALL_TASKS]


def split_task(name: str) -> tuple[str, str]:
    """`dmc_ball_in_cup_catch` -> ('ball_in_cup', 'catch'); KeyError if unknown."""
    for domain, task in _suite().ALL_TASKS:
        if name == f"dmc_{domain}_{task}":
            return domain, task
    raise KeyError(name)


class DMCEnv:
    """One DMC task with RGB observations.

    Observations: {'image': uint8 [3, size, size]}. Actions: float32 [action_dim] in the
    task's own bounds. `step` returns (obs, reward, done, info); `done` is never set here
    (DMC tasks run to their time limit, see `envs.wrappers.TimeLimit`).
    """

    def __init__(self, name: str, size: int = 64, seed: int = 0,
                 render_quality: str = "paper", camera: int | None = None) -> None:
        domain, task = split_task(name)
        self._env = _suite().load(domain, task, task_kwargs={"random": seed})
        self._size = size
        self._camera = camera if camera is not None else (2 if domain == "quadruped" else 0)
        self._renderer: Any = None  # one dm_control Camera for all frames (first render)
        if render_quality == "fast":  # must be set before the first render creates contexts
            quality = self._env.physics.model.vis.quality
            quality.shadowsize = 0
            quality.offsamples = 0
        spec = self._env.action_spec()
        self.action_low = spec.minimum.astype(np.float32)
        self.action_high = spec.maximum.astype(np.float32)
        self.action_dim = int(spec.shape[0])

    def _obs(self) -> dict[str, np.ndarray]:
        try:  # physics.render() builds a Camera per frame: a large share of a fast frame
            if self._renderer is None:
                from dm_control.mujoco import Camera
                self._renderer = Camera(self._env.physics, self._size, self._size,
                                        camera_id=self._camera)
            frame = self._renderer.render()
        except Exception as error:
            raise RenderingError(RENDER_HELP.format(
                gl=os.environ.get("MUJOCO_GL"), error=f"{type(error).__name__}: {error}")) from None
        return {"image": np.ascontiguousarray(frame.transpose(2, 0, 1))}

    def reset(self) -> dict[str, np.ndarray]:
        self._env.reset()
        return self._obs()

    def step(self, action: np.ndarray, render: bool = True
             ) -> tuple[dict[str, np.ndarray] | None, float, bool, dict[str, Any]]:
        """One physics step; with `render=False` the observation is None (saves a frame)."""
        time_step = self._env.step(action)
        return (self._obs() if render else None), float(time_step.reward or 0.0), False, {}

    @property
    def physics(self) -> Any:
        """The dm_control physics (MuJoCo model and data)."""
        return self._env.physics

    def random_state(self) -> np.random.RandomState:
        """The task's random generator (initial states), for checkpointing."""
        return self._env.task.random
