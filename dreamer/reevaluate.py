"""Evaluate a run's kept checkpoints again, with more episodes (issue #18).

    python -m dreamer.reevaluate runs/x/dmc_cheetah_run/ode/s1 [--at 65000 95000]
        [--episodes 30] [--step 100000] [--out results/issue18/reeval/x.md]

Issue #18's rule compares the mean of a run's last three evaluations with its best one.
With 10 episodes per evaluation the best of twenty noisy evaluations lies above the level
its policy holds (the winner's curse; `dreamer.report.noise_floor`), so a run can fail the
rule by luck alone. Here the checkpoints kept at the run's best evaluation and at its last
three (up to `--step`; or those of `--at`) each play `--episodes` new episodes under the
evaluation rule, on an env seeded apart from training's and evaluation's (REEVAL_SEED + the
run's seed). The best is so estimated anew, free of the luck that picked it, and the ratio
of the new estimates says whether the run fell or only lost its lucky draw.

Needs the run made with `--keep_checkpoints true` (`checkpoints/<env step>.pt`). Writes a
markdown table to `--out` (atomically) and prints it: per checkpoint, the run's own
evaluation (mean ± std over its episodes) and the new one (mean ± std, standard error of the
mean), then the rule's ratio from each. The new ratio is given twice: against the checkpoint
the run's own evaluations called best, and against the highest new evaluation of the
checkpoints played (a last-three one can be it: the run's true best need not be where its
noisy evaluations put it). fp32 on CPU.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
from typing import Sequence

import numpy as np
import torch

from dreamer import checkpoint
from dreamer.checkpoint import atomic_write
from dreamer.imagination_probe import load_agent, load_config
from dreamer.trainer import actor_policy, run_episode
from envs import make_env

REEVAL_SEED = 40_000  # + the run's seed: an env apart from training's, evaluation's and the probes'


def logged_evaluations(run: pathlib.Path) -> dict[int, tuple[float, float]]:
    """The run's own evaluations from metrics.jsonl: env step -> (mean, std over episodes);
    std NaN where it was not logged."""
    evaluations = {}
    for line in (run / "metrics.jsonl").read_text().splitlines():
        row = json.loads(line)
        if "eval_return" in row:
            evaluations[int(row["step"])] = (float(row["eval_return"]),
                                             float(row.get("eval_return_std", float("nan"))))
    return evaluations


def rule_steps(evaluations: dict[int, tuple[float, float]], step: int) -> tuple[int, list[int]]:
    """The env steps of the best evaluation and of the last three, up to `step`."""
    steps = sorted(s for s in evaluations if s <= step)
    if len(steps) < 3:
        raise ValueError(f"the rule needs 3 evaluations up to step {step:,}; "
                         f"the run has {len(steps)}")
    best = max(steps, key=lambda s: evaluations[s][0])
    return best, steps[-3:]


def play(run: pathlib.Path, at: int, episodes: int) -> np.ndarray:
    """Returns [episodes] of the checkpoint kept at env step `at`, under the evaluation rule
    (the actor without exploration noise), on the re-evaluation env."""
    config = load_config(run)
    env = make_env(config, REEVAL_SEED + int(config.seed))
    agent = load_agent(run, env.action_dim, at)
    torch.manual_seed(REEVAL_SEED + int(config.seed) + at)
    policy = actor_policy(agent, explore=False)
    with torch.no_grad():
        return np.array([float(run_episode(env, policy, render=True)["reward"].sum())
                         for _ in range(episodes)])


def table(run: pathlib.Path, logged: dict[int, tuple[float, float]], best: int,
          last: list[int], new: dict[int, np.ndarray], logged_episodes: int) -> str:
    """Markdown: each checkpoint's logged and new evaluation, then the two ratios."""
    lines = [f"Re-evaluation of `{run}`: {len(next(iter(new.values())))} new episodes per "
             f"checkpoint (the run's own: {logged_episodes}).", "",
             "| env step | role | run's evaluation | new: mean ± std | new: std. error |",
             "|---|---|---|---|---|"]
    for at in sorted(new):
        role = ", ".join(r for r, ok in (("best", at == best), ("last three", at in last)) if ok)
        mean, std = logged[at]
        returns = new[at]
        error = returns.std() / np.sqrt(max(len(returns) - 1, 1))
        lines.append(f"| {at:,} | {role or '–'} | {mean:.1f} ± {std:.1f} | "
                     f"{returns.mean():.1f} ± {returns.std():.1f} | {error:.1f} |")
    if best in new and all(s in new for s in last):
        own = np.mean([logged[s][0] for s in last]) / logged[best][0]
        level = np.mean([new[s].mean() for s in last])
        highest = max(new, key=lambda s: new[s].mean())
        lines += ["", f"Ratio (last three / best): {own:.2f} from the run's evaluations; "
                      f"from the new ones {level / new[best].mean():.2f} against the run's best "
                      f"checkpoint and {level / new[highest].mean():.2f} against the highest "
                      f"of these ({highest:,})."]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=pathlib.Path, help="run folder (config.yaml, metrics.jsonl, checkpoints/)")
    parser.add_argument("--at", type=int, nargs="+", default=None,
                        help="env steps of kept checkpoints (default: the rule's best and last three)")
    parser.add_argument("--episodes", type=int, default=30, help="new episodes per checkpoint")
    parser.add_argument("--step", type=int, default=100_000, help="the rule's last env step")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="markdown file to write")
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error(f"--episodes {args.episodes}: needs 2 or more (a standard error)")
    if not (args.run / "metrics.jsonl").is_file():
        parser.error(f"{args.run}: no metrics.jsonl (not a run folder)")
    logged = logged_evaluations(args.run)
    try:
        best, last = rule_steps(logged, args.step)
    except ValueError as error:
        parser.error(str(error))
    steps = sorted(set(args.at or [best, *last]))
    missing = [s for s in steps if not checkpoint.run_checkpoint(args.run, s).is_file()]
    if missing:
        parser.error(f"no kept checkpoint at {', '.join(map(str, missing))} in "
                     f"{args.run / 'checkpoints'} (runs keep them with --keep_checkpoints true)")
    unlogged = [s for s in steps if s not in logged]
    if unlogged:
        parser.error(f"--at {', '.join(map(str, unlogged))}: not an evaluation step of the run")
    new = {}
    for at in steps:
        new[at] = play(args.run, at, args.episodes)
        print(f"{at:,}: {new[at].mean():.1f} ± {new[at].std():.1f}", file=sys.stderr, flush=True)
    text = table(args.run, logged, best, last, new, int(load_config(args.run).eval_episodes))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(args.out, text.encode())
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
