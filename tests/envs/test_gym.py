"""Gymnasium MuJoCo tasks from states (envs/gym.py)."""
import numpy as np
import pytest

from envs import check_task, task_names
from envs.gym import GYM_TASKS, GymEnv

SHAPES = {"gym_inverted_pendulum": (4, 1), "gym_half_cheetah": (17, 6), "gym_hopper": (11, 3),
          "gym_ant": (105, 8), "gym_pendulum": (3, 1)}


def test_task_names_list_both_families():
    names = task_names()
    assert set(GYM_TASKS) <= set(names) and "dmc_walker_walk" in names
    for name in GYM_TASKS:
        check_task(name)


@pytest.mark.parametrize("name", list(GYM_TASKS))
def test_shapes_dtypes_and_episode_limit(name):
    env = GymEnv(name, seed=0, max_steps=30)
    obs = env.reset()
    assert (env.obs_dim, env.action_dim) == SHAPES[name] and obs.shape == (env.obs_dim,)
    assert obs.dtype == np.float32
    steps, done = 0, False
    while not done:
        obs, reward, terminated, truncated = env.step(np.ones(env.action_dim, np.float32))
        assert obs.dtype == np.float32 and isinstance(reward, float)
        steps += 1
        done = terminated or truncated
    assert steps <= 30 and (terminated or steps == 30)


def test_actions_are_mapped_to_the_bounds():
    env = GymEnv("gym_pendulum", seed=0)  # torque bounds +-2
    env.reset()
    env.step(np.array([0.5], np.float32))
    assert env.env.last_u == pytest.approx(1.0)
    env.step(np.array([3.0], np.float32))  # clipped to the bound
    assert env.env.last_u == pytest.approx(2.0)
    assert GymEnv("gym_pendulum", seed=0, max_steps=1000).max_steps == 200  # its own limit


def test_seeded_resets_and_rng_state_round_trip():
    a, b = GymEnv("gym_hopper", seed=3), GymEnv("gym_hopper", seed=3)
    np.testing.assert_array_equal(a.reset(), b.reset())
    saved = a.rng_state()
    first = a.reset()
    c = GymEnv("gym_hopper", seed=3)
    c.load_rng_state(saved)
    np.testing.assert_array_equal(c.reset(), first)  # the checkpointed episode start
    assert not np.array_equal(GymEnv("gym_hopper", seed=4).reset(), b.reset())


@pytest.mark.parametrize("name", ["gym_hopper", "gym_inverted_pendulum", "gym_ant"])
def test_termination_rule_matches_the_env(name):
    env = GymEnv(name, seed=0, max_steps=1000)
    rng = np.random.default_rng(0)
    seen_terminal = 0
    for _ in range(3):
        env.reset()
        done = False
        while not done:
            obs, _, terminated, truncated = env.step(rng.uniform(-1, 1, env.action_dim))
            assert bool(env.terminal(obs)) == terminated
            seen_terminal += terminated
            done = terminated or truncated
    assert seen_terminal > 0 or name == "gym_ant"
    batch = np.stack([env.reset(), env.reset()])
    assert env.terminal(batch).shape == (2,)
