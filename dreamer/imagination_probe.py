"""Does the world model see what the replay's best moments are worth, and does the actor
choose them? Two Markdown tables from a pixel run's checkpoint and replay (issue #18).

    python -m dreamer.imagination_probe runs/x/dmc_cartpole_swingup/gru/s1 [--episodes 10] [--own 10]

The newest `--episodes` episodes of the replay are filtered with the posterior, each whole
episode from its first frame (training filters chunks of `batch_length`). Then:

1. Reward calibration: the reward head on the posterior states against the reward each step
   really earned, per bin of the real reward. A head that under-predicts the high bins has
   not learned what the rare good moments pay.
2. Imagination against the replay: from every posterior state s_t, the prior is rolled
   `horizon` steps twice, under the replay's own next actions a_{t+1..t+H} (open loop) and
   under the actor (its tanh mean: a deterministic version of the policy it trains). For
   each start: the real H-step reward sum, the imagined reward sums of both rollouts and
   their lambda-returns R_0 at the start (bootstrapped as the actor's objective is; the
   actor's loss averages all H - 1 of them, with the actor's samples and, under BIRD's
   objective, trajectory weights, which the probe leaves out).
   Rows: the windows whose real reward sum is in the top `--top` share, and all the others.
   If, on the best windows, the replay's actions are worth more in imagination than the
   actor's, the model knows a better action sequence and the actor has not found it (a
   local optimum of the policy); if the model values the replay's actions below what they
   really earned, the model is the limit.
3. With `--own N`: N episodes of the actor itself, under the run's evaluation rule in a new
   env (seed `OWN_SEED` + the run's seed), probed as in 2. Their open-loop imagined reward
   (the same actions) against what they really earned: a model that rates the actor's own
   behaviour far above its real reward is being exploited by the actor.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Sequence

import numpy as np
import torch

from dreamer import checkpoint
from dreamer import config as configuration
from dreamer.agent import Dreamer
from dreamer.replay import load_episode
from dreamer.report import print_each
from dreamer.trainer import actor_policy, run_episode
from envs import make_env
from models.rssm import RSSM, State, stack_states

REWARD_BINS = (0.0, 0.25, 0.5, 1.0)  # lower edges of the real-reward bins per agent step
OWN_SEED = 20_000  # + the run's seed: the env of `--own`, apart from training's and evaluation's


def window_sums(reward: np.ndarray, horizon: int) -> np.ndarray:
    """reward [L + 1] (reward[0] = 0) -> [L + 1 - horizon]: entry t is the real reward of
    the `horizon` steps after step t, reward[t + 1] + ... + reward[t + horizon]."""
    cumulative = np.concatenate([[0.0], np.cumsum(reward[1:], dtype=np.float64)])
    return cumulative[horizon:] - cumulative[:-horizon]


def calibration_rows(real: np.ndarray, predicted: np.ndarray,
                     edges: Sequence[float] = REWARD_BINS) -> list[tuple[str, int, float, float]]:
    """real, predicted: rewards per step [N]. Per bin of the real reward (lower edges `edges`,
    the last open above): its label, the number of steps, the mean real and the mean
    predicted reward (NaN where empty)."""
    rows = []
    for i, low in enumerate(edges):
        high = edges[i + 1] if i + 1 < len(edges) else np.inf
        inside = (real >= low) & (real < high)
        label = f"[{low:g}, {high:g})" if np.isfinite(high) else f">= {low:g}"
        count = int(inside.sum())
        rows.append((label, count, float(real[inside].mean()) if count else float("nan"),
                     float(predicted[inside].mean()) if count else float("nan")))
    return rows


def load_config(run: pathlib.Path) -> configuration.Config:
    """The run's config.yaml, for fp32 on CPU (keys added to the code after the run was made
    take their `defaults` values)."""
    config = configuration.Config(configuration.load_blocks()["defaults"])
    config.update(configuration.load(run / "config.yaml"))
    config.update(device="cpu", precision="32", compile=False)
    return config


def load_agent(run: pathlib.Path, action_dim: int, at: int | None = None) -> Dreamer:
    """The run's networks (fp32, on CPU), built from its config.yaml: from `checkpoint.pt`,
    or with `at` from the checkpoint kept at that env step."""
    config = load_config(run)
    path = checkpoint.run_checkpoint(run, at)
    saved = checkpoint.load(path)
    if saved is None:
        raise FileNotFoundError(f"{path} does not exist")
    agent = Dreamer(config, action_dim, torch.device("cpu"))
    agent.load_state_dict(agent.behavior.complete_state(saved["agent"]["networks"], "behavior."))
    return agent.eval()


def newest_episodes(run: pathlib.Path, count: int) -> list[dict[str, np.ndarray]]:
    """The newest `count` readable episodes of the run's replay, oldest first."""
    paths = sorted((run / "replay").glob("*.npz"))
    episodes = [e for e in (load_episode(p) for p in paths[-count:]) if e is not None]
    if not episodes:
        raise FileNotFoundError(f"no readable episodes in {run / 'replay'}")
    return episodes


def _rollout_values(agent: Dreamer, states: State) -> tuple[torch.Tensor, torch.Tensor]:
    """Imagined states [H, N, ...] -> the imagined reward sum [N] and the lambda-return at
    the start [N], from `ActorCritic.lambda_returns` (bootstrapped as the actor's loss is)."""
    feat = RSSM.feat(states)
    reward = agent.world_model.reward(feat).float()
    _, returns = agent.behavior.lambda_returns(feat, reward)
    return reward.sum(0), returns[0]


def actor_rollout(agent: Dreamer, start: State, horizon: int) -> tuple[State, torch.Tensor]:
    """The prior rolled `horizon` steps from `start` [N, ...] under the actor's tanh mean (a
    deterministic version of the policy it trains): the states [H, N, ...] and the actions
    [H, N, A]. Each call draws its own prior samples, as imagination in training does."""
    states, actions, state = [], [], start
    for _ in range(horizon):
        action = agent.behavior.actor(RSSM.feat(state)).mode()
        state = agent.world_model.rssm.img_step(state, action)
        states.append(state)
        actions.append(action)
    return stack_states(states, dim=0), torch.stack(actions, 0)


@torch.no_grad()
def probe_episode(agent: Dreamer, episode: dict[str, np.ndarray], horizon: int
                  ) -> dict[str, np.ndarray]:
    """One episode (arrays of L + 1 entries, L >= horizon): the real and predicted reward per
    step [L] and, per start t in [0, L - horizon], the real window sum and the imagined
    reward sums and lambda-returns of the replay's actions and of the actor's. Each rollout
    draws its own prior samples, as imagination in training does."""
    if len(episode["reward"]) <= horizon:
        raise ValueError(f"an episode of {len(episode['reward']) - 1} steps is shorter than "
                         f"the horizon {horizon}")
    model = agent.world_model
    action = torch.as_tensor(episode["action"], dtype=torch.float32)[None]
    post = model.observe_episode(episode)
    predicted = model.reward(RSSM.feat(post)[0]).float()
    starts = len(episode["reward"]) - horizon  # s_0 .. s_{L - H}
    state = post.map(lambda x: x[0, :starts])
    # window t: the replay's actions a_{t+1} .. a_{t+H}, [starts, H, A]
    windows = action[0, 1:].unfold(0, horizon, 1).transpose(1, 2)
    replay = model.rssm.imagine(windows, state).map(lambda x: x.transpose(0, 1))
    replay_sum, replay_return = _rollout_values(agent, replay)
    actor_sum, actor_return = _rollout_values(agent, actor_rollout(agent, state, horizon)[0])
    return {"real": episode["reward"][1:].astype(np.float64),
            "predicted": predicted[1:].double().numpy(),
            "window": window_sums(episode["reward"], horizon),
            "replay_sum": replay_sum.double().numpy(), "actor_sum": actor_sum.double().numpy(),
            "replay_return": replay_return.double().numpy(),
            "actor_return": actor_return.double().numpy()}


def own_episodes(agent: Dreamer, config: configuration.Config, count: int, seed: int
                 ) -> list[dict[str, np.ndarray]]:
    """`count` episodes of the actor under the evaluation rule (`eval_action`), in a new env
    of the run's task made with `seed`; the rule's draws (if any) seeded with it too."""
    env, policy = make_env(config, seed), actor_policy(agent, explore=False)
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return [run_episode(env, policy) for _ in range(count)]


def own_row(episodes: list[dict[str, np.ndarray]], parts: dict[str, np.ndarray]) -> tuple[str, ...]:
    """The own-episodes table's row: episodes, return mean ± std, and per start the mean real
    window sum beside the imagined ones (`probe_episode`'s parts, concatenated)."""
    returns = [float(e["reward"].sum()) for e in episodes]
    return (str(len(episodes)), f"{np.mean(returns):.1f} ± {np.std(returns):.1f}",
            f"{parts['window'].mean():.2f}", f"{parts['replay_sum'].mean():.2f}",
            f"{parts['actor_sum'].mean():.2f}",
            f"{parts['replay_sum'].mean() / max(parts['window'].mean(), 1e-9):.2f}")


OWN_HEADER = ["| episodes | return | real reward sum | imagined: the same actions | "
              "imagined: actor's | imagined / real |", "|---" * 6 + "|"]


def probe_all(agent: Dreamer, episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """`probe_episode` on each episode, its arrays concatenated."""
    probes = [probe_episode(agent, e, agent.behavior.horizon) for e in episodes]
    return {k: np.concatenate([p[k] for p in probes]) for k in probes[0]}


def window_rows(parts: dict[str, np.ndarray], top: float) -> list[tuple[str, ...]]:
    """The imagination table's rows: the top `top` share of windows by real reward sum, and
    the rest. parts: the concatenated per-window arrays of `probe_episode`."""
    window = parts["window"]
    cut = np.quantile(window, 1.0 - top)
    rows = []
    for label, inside in ((f"best (real sum >= {cut:.2f}, the top {top:.0%})", window >= cut),
                          ("the rest", window < cut)):
        if not inside.any():
            continue
        mean = {k: float(parts[k][inside].mean()) for k in parts if k not in ("real", "predicted")}
        better = float((parts["replay_return"][inside] > parts["actor_return"][inside]).mean())
        rows.append((label, str(int(inside.sum())), f"{mean['window']:.2f}",
                     f"{mean['replay_sum']:.2f}", f"{mean['actor_sum']:.2f}",
                     f"{mean['replay_return']:.2f}", f"{mean['actor_return']:.2f}",
                     f"{better:.2f}"))
    return rows


def summary(run: pathlib.Path, episodes: int = 10, top: float = 0.1, own: int = 0) -> str:
    """The tables for `run` (a run folder with config.yaml, checkpoint.pt and replay/); the
    third, of `own` episodes of the actor, where own > 0."""
    torch.manual_seed(0)  # the rollouts' prior draws: the same table for the same run
    chosen = newest_episodes(run, episodes)
    agent = load_agent(run, chosen[0]["action"].shape[-1])
    horizon = agent.behavior.horizon
    parts = probe_all(agent, chosen)
    lines = [f"{run}: newest {len(chosen)} episodes, horizon {horizon}", "",
             "| real reward per step | steps | real mean | predicted mean |", "|---|---|---|---|"]
    for label, count, real, predicted in calibration_rows(parts["real"], parts["predicted"]):
        lines.append(f"| {label} | {count} | {real:.3f} | {predicted:.3f} |")
    lines += ["", "| windows | starts | real reward sum | imagined: replay's actions | "
              "imagined: actor's | lambda-return: replay's actions | lambda-return: actor's | "
              "share where the replay's is higher |", "|---" * 8 + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in window_rows(parts, top)]
    if own:
        config = load_config(run)
        seed = OWN_SEED + config.seed
        mine = own_episodes(agent, config, own, seed)
        lines += ["", f"The actor's own episodes ({config.eval_action}, env seed {seed}), per "
                  f"start, {horizon}-step windows:", "", *OWN_HEADER,
                  "| " + " | ".join(own_row(mine, probe_all(agent, mine))) + " |"]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path,
                        help="run folders (with config.yaml, checkpoint.pt and replay/)")
    parser.add_argument("--episodes", type=int, default=10, help="newest episodes to probe")
    parser.add_argument("--top", type=float, default=0.1,
                        help="share of windows, by real reward sum, in the first row (0-1)")
    parser.add_argument("--own", type=int, default=0,
                        help="episodes of the actor to run and probe (0: none; renders)")
    args = parser.parse_args(argv)
    if args.own < 0:
        parser.error(f"--own {args.own}: must be 0 or more")
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be at least 1")
    if not 0 < args.top < 1:
        parser.error(f"--top {args.top}: must be between 0 and 1")
    return print_each(args.runs, lambda run: summary(run, args.episodes, args.top, args.own))


if __name__ == "__main__":
    sys.exit(main())
