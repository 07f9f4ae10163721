"""Acting at other control intervals: a pixel run's checkpoint evaluated at other action repeats.

    python -m dreamer.diagnostics.intervals RUN [RUN ...] --repeats 1 2 4 [--episodes 30]
        [--at STEP] [--out results/time_aware/acting.md]

No retraining: the agent trained at its `action_repeat` acts every `repeat` physics steps,
its filter stepping over dt = repeat / action_repeat training intervals per frame (the ODE
integrates over tau x dt, `gru_dt` is told dt, the plain GRU steps as trained: it cannot
know). Acting in DreamerV1 filters and reads the actor; it imagines nothing. Each point plays
`--episodes` episodes under the run's evaluation rule on an env seeded INTERVAL_SEED + the
run's seed, the same starts at every repeat (the repeats' differences are paired). An
episode lasts `time_limit` physics steps at every repeat (time_limit // repeat agent steps),
so returns, sums of the per-physics-step rewards, compare across repeats.

Writes a markdown table (`--out`, atomically, and printed) and the same rows as CSV beside
it: per run and repeat, the mean return ± std over episodes, its standard error, and the
ratio to the run's return at its training repeat (when that repeat is among `--repeats`).
fp32 on CPU.
"""
from __future__ import annotations

import argparse
import csv
import io
import pathlib
import sys
from typing import Any, Sequence

import numpy as np
import torch

from dreamer.common import checkpoint
from dreamer.common.checkpoint import atomic_write
from dreamer.config import STATE_VARIANTS
from dreamer.experiments.run_dir import load_agent, load_config
from dreamer.pixel.rollout import actor_policy, run_episode
from envs import make_env
from envs.wrappers import set_action_repeat

INTERVAL_SEED = 60_000  # + the run's seed: apart from training's, evaluation's and the probes'


def play_at(agent: Any, config: Any, repeat: int, count: int, seed: int) -> np.ndarray:
    """Returns [count] of `count` evaluation-rule episodes acting every `repeat` physics
    steps, on a new env of the run's task made with `seed` (the rule's draws seeded too)."""
    env = make_env(config, seed)
    set_action_repeat(env, repeat, config.time_limit)
    dt = None if repeat == config.action_repeat else repeat / config.action_repeat
    policy = actor_policy(agent, explore=False, dt=dt)
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return np.array([float(run_episode(env, policy)["reward"].sum()) for _ in range(count)])


def run_rows(run: pathlib.Path, repeats: Sequence[int], episodes: int,
             at: int | None = None) -> list[dict[str, Any]]:
    """One row per repeat for one run: its return statistics at that repeat."""
    config = load_config(run)
    action_dim = make_env(config, 0).action_dim
    agent = load_agent(run, action_dim, at)
    seed = INTERVAL_SEED + int(config.seed)
    rows = []
    for repeat in repeats:
        returns = play_at(agent, config, repeat, episodes, seed)
        rows.append({"run": str(run), "task": config.task, "variant": config.variant,
                     "seed": int(config.seed), "cell": config.cell,
                     "train_repeat": int(config.action_repeat), "repeat": int(repeat),
                     "dt": repeat / config.action_repeat, "episodes": len(returns),
                     "return_mean": float(returns.mean()), "return_std": float(returns.std()),
                     "return_sem": float(returns.std(ddof=1) / np.sqrt(len(returns)))
                     if len(returns) > 1 else float("nan")})
        print(f"{run} repeat {repeat}: {returns.mean():.1f} ± {returns.std():.1f}",
              file=sys.stderr, flush=True)
    trained = [r["return_mean"] for r in rows if r["repeat"] == r["train_repeat"]]
    for row in rows:
        row["ratio_to_train_repeat"] = (row["return_mean"] / trained[0]
                                        if trained and trained[0] else float("nan"))
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table."""
    lines = ["| task | variant | seed | repeat | dt | episodes | return | sem | / train repeat |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['variant']} | {r['seed']} | {r['repeat']} | "
                     f"{r['dt']:.3g} | {r['episodes']} | {r['return_mean']:.1f} ± "
                     f"{r['return_std']:.1f} | {r['return_sem']:.1f} | "
                     f"{r['ratio_to_train_repeat']:.2f} |")
    return "\n".join(lines) + "\n"


def csv_text(rows: list[dict[str, Any]]) -> str:
    text = io.StringIO()
    writer = csv.DictWriter(text, list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="pixel run folders")
    parser.add_argument("--repeats", nargs="+", type=int, default=[1, 2, 4])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--at", type=int, default=None,
                        help="the checkpoint kept at this env step (default: checkpoint.pt)")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="markdown table (and a .csv beside it)")
    args = parser.parse_args(argv)
    if min(args.repeats) < 1:
        parser.error(f"--repeats {' '.join(map(str, args.repeats))}: each must be >= 1")
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be >= 1")
    for run in args.runs:  # every run checked before any plays
        if not (run / "config.yaml").is_file():
            parser.error(f"{run}: no config.yaml (not a run folder)")
        config = load_config(run)
        if config.variant in STATE_VARIANTS:
            parser.error(f"{run}: variant {config.variant!r} is a state-based run; this "
                         f"evaluates pixel runs only")
        if not checkpoint.run_checkpoint(run, args.at).is_file():
            parser.error(f"{run}: no checkpoint {checkpoint.run_checkpoint(run, args.at)}")
    rows = []
    for run in args.runs:
        try:
            rows += run_rows(run, args.repeats, args.episodes, args.at)
        except (RuntimeError, KeyError) as error:
            print(f"error: {run}: the checkpoint does not load into this code's networks: "
                  f"{str(error).splitlines()[0]}", file=sys.stderr)
            return 2
    text = table(rows)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(args.out, text.encode())
        atomic_write(args.out.with_suffix(".csv"), csv_text(rows).encode())
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
