"""The DMC wrapper on real tasks with real off-screen rendering (EGL unless MUJOCO_GL is set)."""
import os
import subprocess
import sys

import numpy as np
import pytest

from dreamer import config as configuration
from envs import DMCEnv, check_task, make_env, task_names


def test_task_names_and_unknown_task():
    names = task_names()
    assert "dmc_walker_walk" in names and "dmc_ball_in_cup_catch" in names
    with pytest.raises(ValueError, match="unknown task 'dmc_walker_wlak'.*dmc_walker_walk"):
        check_task("dmc_walker_wlak")


def test_wrapped_env_shapes_repeat_and_time_limit():
    config = configuration.compose(["defaults", "debug"], None, {"time_limit": 20, "action_repeat": 4,
                                                                  "batch_length": 4})
    env = make_env(config, seed=0)
    obs = env.reset()
    assert obs["image"].shape == (3, 64, 64) and obs["image"].dtype == np.uint8
    assert obs["image"].std() > 0  # a real rendered frame, not a blank buffer
    assert env.action_dim == 1 and np.all(env.action_low == -1) and np.all(env.action_high == 1)
    done, steps, total = False, 0, 0.0
    while not done:
        obs, reward, done, _ = env.step(np.ones(1, np.float32))
        steps += 1
        total += reward
        assert 0 <= reward <= 4  # DMC rewards are in [0, 1] per physics step, summed over 4
    assert steps == 20 // 4
    physics_steps = env.physics.data.time / env.physics.timestep()
    assert round(physics_steps) == 20


def test_fast_render_same_shape_differs_only_in_shading():
    paper = DMCEnv("dmc_walker_walk", 64, seed=0, render_quality="paper").reset()["image"]
    fast = DMCEnv("dmc_walker_walk", 64, seed=0, render_quality="fast").reset()["image"]
    assert paper.shape == fast.shape == (3, 64, 64)
    difference = np.abs(paper.astype(int) - fast.astype(int))
    assert difference.mean() > 0  # shadows and anti-aliasing are gone ...
    assert difference.mean() < 20  # ... but it is the same scene


def test_frames_follow_the_physics_and_equal_physics_render():
    env = DMCEnv("dmc_walker_walk", 64, seed=0, render_quality="fast")
    first = env.reset()["image"]
    action = np.ones(env.action_dim, np.float32)
    for _ in range(10):
        image = env.step(action)[0]["image"]
    assert np.abs(image.astype(int) - first.astype(int)).mean() > 0  # the walker moved
    expected = env.physics.render(64, 64, camera_id=0).transpose(2, 0, 1)
    np.testing.assert_array_equal(image, expected)
    assert not np.shares_memory(image, env.step(action)[0]["image"])  # frames are copies


def test_invalid_gl_backend_is_a_clear_error():
    code = "from envs import DMCEnv; DMCEnv('dmc_cartpole_balance').reset()"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env={**os.environ, "MUJOCO_GL": "invalid"},
                            cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
    assert result.returncode != 0
    assert "RenderingError" in result.stderr and "MUJOCO_GL" in result.stderr
    assert "osmesa" in result.stderr and "egl" in result.stderr


def test_set_action_repeat_keeps_the_physical_duration():
    from envs.wrappers import set_action_repeat
    config = configuration.compose(["defaults", "debug"], None, {"time_limit": 24})
    env = make_env(config, seed=0)
    assert env.action_repeat == config.action_repeat == 2
    for repeat in (1, 3, 8):
        set_action_repeat(env, repeat, config.time_limit)
        assert env.action_repeat == repeat
        env.reset()
        start, steps, done = env.physics.data.time, 0, False
        while not done:
            done = env.step(np.zeros(1, np.float32))[2]
            steps += 1
        assert steps == 24 // repeat
        assert round((env.physics.data.time - start) / env.physics.timestep()) == 24
    with pytest.raises(ValueError, match="no ActionRepeat"):
        set_action_repeat(DMCEnv("dmc_cartpole_balance", 64, seed=0), 2, 24)
