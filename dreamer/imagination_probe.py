"""Does the world model see what the replay's best moments are worth, and does the actor
choose them? Two Markdown tables from a pixel run's checkpoint and replay (issue #18).

    python -m dreamer.imagination_probe runs/x/dmc_cartpole_swingup/gru/s1 [--episodes 10]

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
from dreamer.world_model import preprocess
from models.rssm import RSSM, State, stack_states

REWARD_BINS = (0.0, 0.25, 0.5, 1.0)  # lower edges of the real-reward bins per agent step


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


def load_agent(run: pathlib.Path, action_dim: int) -> Dreamer:
    """The run's networks from `checkpoint.pt` (fp32, on CPU), built from its config.yaml
    (keys added to the code after the run was made take their `defaults` values)."""
    config = configuration.Config(configuration.load_blocks()["defaults"])
    config.update(configuration.load(run / "config.yaml"))
    config.update(device="cpu", precision="32", compile=False)
    saved = checkpoint.load(run / "checkpoint.pt")
    if saved is None:
        raise FileNotFoundError(f"no checkpoint.pt in {run}")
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
    image = torch.as_tensor(episode["image"])[None]
    action = torch.as_tensor(episode["action"], dtype=torch.float32)[None]
    post, _ = model.rssm.observe(model.encoder(preprocess(image)), action)
    predicted = model.reward(RSSM.feat(post)[0]).float()
    starts = len(episode["reward"]) - horizon  # s_0 .. s_{L - H}
    state = post.map(lambda x: x[0, :starts])
    # window t: the replay's actions a_{t+1} .. a_{t+H}, [starts, H, A]
    windows = action[0, 1:].unfold(0, horizon, 1).transpose(1, 2)
    replay = model.rssm.imagine(windows, state).map(lambda x: x.transpose(0, 1))
    actor, actor_state = [], state
    for _ in range(horizon):
        actor_state = model.rssm.img_step(actor_state,
                                          agent.behavior.actor(RSSM.feat(actor_state)).mode())
        actor.append(actor_state)
    replay_sum, replay_return = _rollout_values(agent, replay)
    actor_sum, actor_return = _rollout_values(agent, stack_states(actor, dim=0))
    return {"real": episode["reward"][1:].astype(np.float64),
            "predicted": predicted[1:].double().numpy(),
            "window": window_sums(episode["reward"], horizon),
            "replay_sum": replay_sum.double().numpy(), "actor_sum": actor_sum.double().numpy(),
            "replay_return": replay_return.double().numpy(),
            "actor_return": actor_return.double().numpy()}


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


def summary(run: pathlib.Path, episodes: int = 10, top: float = 0.1) -> str:
    """Both tables for `run` (a run folder with config.yaml, checkpoint.pt and replay/)."""
    torch.manual_seed(0)  # the rollouts' prior draws: the same table for the same run
    chosen = newest_episodes(run, episodes)
    agent = load_agent(run, chosen[0]["action"].shape[-1])
    horizon = agent.behavior.horizon
    probes = [probe_episode(agent, e, horizon) for e in chosen]
    parts = {k: np.concatenate([p[k] for p in probes]) for k in probes[0]}
    lines = [f"{run}: newest {len(chosen)} episodes, horizon {horizon}", "",
             "| real reward per step | steps | real mean | predicted mean |", "|---|---|---|---|"]
    for label, count, real, predicted in calibration_rows(parts["real"], parts["predicted"]):
        lines.append(f"| {label} | {count} | {real:.3f} | {predicted:.3f} |")
    lines += ["", "| windows | starts | real reward sum | imagined: replay's actions | "
              "imagined: actor's | lambda-return: replay's actions | lambda-return: actor's | "
              "share where the replay's is higher |", "|---" * 8 + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in window_rows(parts, top)]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path,
                        help="run folders (with config.yaml, checkpoint.pt and replay/)")
    parser.add_argument("--episodes", type=int, default=10, help="newest episodes to probe")
    parser.add_argument("--top", type=float, default=0.1,
                        help="share of windows, by real reward sum, in the first row (0-1)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be at least 1")
    if not 0 < args.top < 1:
        parser.error(f"--top {args.top}: must be between 0 and 1")
    return print_each(args.runs, lambda run: summary(run, args.episodes, args.top))


if __name__ == "__main__":
    sys.exit(main())
