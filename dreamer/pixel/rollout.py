"""Episodes in an env with a Dreamer agent: one episode as arrays, the agent as a policy,
and evaluation episodes on an env of their own."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch

from envs import make_env

Policy = Callable[[np.ndarray, Any], tuple[np.ndarray, Any]]


def run_episode(env: Any, policy: Policy, render: bool = True,
                after_step: Callable[[Any], None] | None = None) -> dict[str, np.ndarray]:
    """One episode as arrays of length L + 1 (see `dreamer.pixel.replay`); policy(image, state).
    `after_step(env)`, if given, is called after the reset and after each step. A wrapped
    pixel task's episode records its action repeat (`repeat` [L + 1]); a bare env's does not.
    """
    repeat = getattr(env, "action_repeat", None)
    obs = env.reset()
    images, actions, rewards = [obs["image"]], [np.zeros(env.action_dim, np.float32)], [0.0]
    state, done = None, False
    if after_step:
        after_step(env)
    while not done:
        action, state = policy(obs["image"], state)
        obs, reward, done, _ = env.step(action)
        images.append(obs["image"])
        actions.append(action)
        rewards.append(reward)
        if after_step:
            after_step(env)
    episode = {"image": np.stack(images), "action": np.stack(actions).astype(np.float32),
               "reward": np.asarray(rewards, np.float32)}
    if repeat is not None:
        episode["repeat"] = np.full(len(rewards), repeat, np.int32)
    return episode


def actor_policy(agent: Any, explore: bool, dt: float | None = None) -> Policy:
    """`run_episode`'s policy from a Dreamer agent: one uint8 frame in, one action out
    (exploring, or the evaluation rule); the filter steps over `dt` training intervals per
    agent step (None: 1, the training repeat; see `Dreamer.act`)."""
    def policy(image: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        image = torch.from_numpy(image)[None].to(agent.device)
        action, state = agent.act(image, state, explore, dt)
        return action[0].float().cpu().numpy(), state
    return policy


def return_to_go(reward: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = sum_k gamma^k reward[t + k] over the rest of the episode: reward [L] -> [L]."""
    returns, last = np.zeros(len(reward), np.float64), 0.0
    for t in reversed(range(len(reward))):
        last = reward[t] + gamma * last
        returns[t] = last
    return returns


def own_episodes(agent: Any, config: Any, count: int, seed: int
                 ) -> list[dict[str, np.ndarray]]:
    """`count` episodes of the actor under the evaluation rule (`eval_action`), in a new env
    of the run's task made with `seed`; the rule's draws (if any) seeded with it too."""
    env, policy = make_env(config, seed), actor_policy(agent, explore=False)
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return [run_episode(env, policy) for _ in range(count)]
