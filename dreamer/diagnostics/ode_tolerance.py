"""How loose may the NODA simulator's solver be? Its error and cost at other tolerances.

    python -m dreamer.diagnostics.ode_tolerance runs/x/gym_hopper/noda_sac/s0 [...] --out results/ode_tolerance

For each trained NODA-SAC run (its final `checkpoint.pt`: the simulator, trained at the
run's own solver, and the agent), fresh held-out transitions are played by the run's final
policy (deterministic, on an env of its own: seed 60,000 + the run's seed), and the
simulator's prediction error is measured with the same weights under each solver setting:
dopri5 at rtol = atol in {1e-7, 1e-5, 1e-3} and fixed-step rk4 with 1, 2 and 4 steps over
tau. Per setting: the one-step state error (mean squared, in the simulator's normalised
units, as T2's pred loss), the 10-step open-loop state error (the real actions, from real
start states, stopping at terminations), the reward error, the function evaluations per
solve (batch of 256) and the milliseconds per solve (forward, no grad). Ratios are against
the 1e-7 reference of the same run. Writes tolerance.md and tolerance.csv to `--out`.
"""
from __future__ import annotations

import argparse
import csv
import io
import pathlib
import sys
import time
from typing import Any, Sequence

import numpy as np
import torch

from dreamer import config as configuration
from dreamer import registry
from dreamer.common import checkpoint
from dreamer.common.checkpoint import atomic_write
from dreamer.experiments.run_dir import load_config, load_state_agent
from envs import make_env
from envs.gym import task_dof
from models.noda import make_simulator

HELDOUT_SEED = 60_000  # + the run's seed: apart from training, evaluation and the diagnostics
SETTINGS = (("dopri5 1e-7", "dopri5", 1, 1e-7), ("dopri5 1e-5", "dopri5", 1, 1e-5),
            ("dopri5 1e-3", "dopri5", 1, 1e-3), ("rk4 x1", "rk4", 1, 1e-3),
            ("rk4 x2", "rk4", 2, 1e-3), ("rk4 x4", "rk4", 4, 1e-3))
HORIZON = 10


def heldout_episodes(run: pathlib.Path, config: Any, steps: int) -> list[dict[str, np.ndarray]]:
    """Episodes of the run's final policy (deterministic) until `steps` transitions."""
    env = make_env(config, HELDOUT_SEED + config.seed)
    agent = load_state_agent(run, env.obs_dim, env.action_dim)
    episodes, total = [], 0
    with torch.no_grad():
        while total < steps:
            obs, done, rows = env.reset(), False, {"obs": [], "action": [], "reward": [],
                                                   "next_obs": [], "done": []}
            while not done:
                action = agent.act(obs, explore=False)
                next_obs, reward, terminated, truncated = env.step(action)
                for key, value in zip(rows, (obs, action, reward, next_obs, terminated)):
                    rows[key].append(value)
                obs, done = next_obs, terminated or truncated
            episodes.append({k: np.asarray(v, np.float32) for k, v in rows.items()})
            total += len(rows["reward"])
    return episodes


def simulator_for(config: Any, saved: dict[str, Any], obs_dim: int, action_dim: int,
                  method: str, steps: int, tol: float) -> Any:
    sim_config = configuration.Config({**config, "ode_hidden": config.sim_ode_hidden,
                                       "ode_dof": config.ode_dof or task_dof(config.task),
                                       "ode_method": method, "ode_steps": steps,
                                       "ode_rtol": tol, "ode_atol": tol,
                                       "ode_backend": "native"})
    simulator = make_simulator(sim_config, obs_dim, action_dim)
    simulator.load_state_dict(saved["simulator"])
    return simulator.eval()


def open_loop(simulator: Any, episodes: list[dict[str, np.ndarray]], horizon: int
              ) -> tuple[float, float, float]:
    """(one-step state error, `horizon`-step state error, one-step reward error): mean
    squared, states in the simulator's normalised units; open loop under the real actions
    from every start with `horizon` steps before the episode's end or termination."""
    starts, actions, targets, rewards = [], [], [], []
    for episode in episodes:
        ends = np.flatnonzero(episode["done"])
        last = (ends[0] if len(ends) else len(episode["reward"]) - 1) - horizon + 1
        for t in range(0, max(last, 0)):
            starts.append(episode["obs"][t])
            actions.append(episode["action"][t:t + horizon])
            targets.append(episode["next_obs"][t:t + horizon])
            rewards.append(episode["reward"][t])
    obs = torch.as_tensor(np.stack(starts))
    actions, targets = torch.as_tensor(np.stack(actions)), torch.as_tensor(np.stack(targets))
    errors = []
    with torch.no_grad():
        for k in range(horizon):
            obs, reward = simulator.step(obs, actions[:, k])
            diff = simulator.normalize(obs) - simulator.normalize(targets[:, k])
            errors.append(float(diff.square().mean()))
            if k == 0:
                reward_error = float((reward - torch.as_tensor(rewards)).square().mean())
    return errors[0], errors[-1], reward_error


def cost(simulator: Any, episodes: list[dict[str, np.ndarray]], batch: int = 256,
         repeats: int = 5) -> tuple[float, float]:
    """(function evaluations, milliseconds) per solve of a batch of held-out states."""
    obs = torch.as_tensor(np.concatenate([e["obs"] for e in episodes])[:batch])
    action = torch.as_tensor(np.concatenate([e["action"] for e in episodes])[:batch])
    cell = simulator.transition
    with torch.no_grad():
        u = simulator.encoder(simulator.normalize(obs))
        cell.stats()
        start = time.perf_counter()
        for _ in range(repeats):
            cell(action, u)
        seconds = (time.perf_counter() - start) / repeats
        return cell.stats()["ode_nfe"], 1000 * seconds


def study(run: pathlib.Path, steps: int) -> list[dict[str, Any]]:
    config = load_config(run)
    if not (registry.VARIANTS[config.variant].simulator and config.sim_transition == "ode"):
        raise ValueError(f"{run}: a {config.variant} run; the study needs a run whose "
                         f"simulator is an ODE (noda_sac, noda_sac_rk4)")
    saved = checkpoint.load(run / "checkpoint.pt")
    if saved is None or "simulator" not in saved:
        raise FileNotFoundError(f"{run}: no checkpoint.pt with a simulator")
    episodes = heldout_episodes(run, config, steps)
    env = make_env(config, 0)
    rows = []
    for name, method, n, tol in SETTINGS:
        simulator = simulator_for(config, saved, env.obs_dim, env.action_dim, method, n, tol)
        one, many, reward = open_loop(simulator, episodes, HORIZON)
        nfe, ms = cost(simulator, episodes)
        rows.append({"task": config.task, "seed": config.seed, "step": int(saved["step"]),
                     "setting": name, "one_step": one, f"{HORIZON}_step": many,
                     "reward": reward, "nfe": nfe, "ms": ms})
    reference = rows[0]
    for row in rows:
        for key in ("one_step", f"{HORIZON}_step", "reward"):
            row[f"{key}_ratio"] = row[key] / reference[key] if reference[key] else float("nan")
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["Solver settings on trained NODA-SAC simulators (the same weights, trained at the "
             "run's dopri5 1e-7): held-out errors (mean squared; states in normalised units) "
             "and cost per solve of 256 states; ratios to the run's 1e-7 reference.", "",
             f"| task | seed | env step | setting | one-step | {HORIZON}-step | reward | "
             f"one-step / ref | {HORIZON}-step / ref | NFE | ms |", "|---" * 11 + "|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['seed']} | {r['step']:,} | {r['setting']} | "
                     f"{r['one_step']:.4g} | {r[f'{HORIZON}_step']:.4g} | {r['reward']:.4g} | "
                     f"{r['one_step_ratio']:.3f} | {r[f'{HORIZON}_step_ratio']:.3f} | "
                     f"{r['nfe']:.0f} | {r['ms']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="noda_sac run folders")
    parser.add_argument("--out", type=pathlib.Path, required=True)
    parser.add_argument("--steps", type=int, default=3000, help="held-out transitions per run")
    args = parser.parse_args(argv)
    if args.steps < 100:
        parser.error(f"--steps {args.steps}: needs at least 100")
    for run in args.runs:
        if not (run / "config.yaml").is_file() or not (run / "checkpoint.pt").is_file():
            parser.error(f"{run}: not a run folder with config.yaml and checkpoint.pt")
    torch.set_num_threads(1)
    rows = [row for run in args.runs for row in study(run, args.steps)]
    args.out.mkdir(parents=True, exist_ok=True)
    text = markdown(rows)
    atomic_write(args.out / "tolerance.md", text)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(args.out / "tolerance.csv", buffer.getvalue())
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
