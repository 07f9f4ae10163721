"""What each run of a sweep root cost: wall hours, core-hours, and the ODE's function
evaluations over the run.

    python -m dreamer.experiments.run_cost runs/x [runs/y ...] [--out cost.md]

Per run (every folder with `config.yaml` and `metrics.jsonl`, plain or gzipped): the env
steps reached, the wall hours spent training them (the sum over logged rows of the env
steps since the previous row / that row's `fps`, env steps per second; so evaluation time
inside a log interval counts, time before the first row does not), core-hours (wall hours
x the run's torch threads, `mf_threads` for state runs and `threads` for pixel runs), and
where the run logs `ode_nfe` (function evaluations per ODE solve, of the training batch):
its first, median, last and largest value over the run; and, for a state run with a
simulator, its `sim_schedule`.
"""
from __future__ import annotations

import argparse
import io
import pathlib
import sys
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dreamer import config as configuration
from dreamer import registry
from dreamer.common.checkpoint import atomic_write
from dreamer.common.logger import read_metrics


@dataclass
class RunCost:
    task: str
    variant: str
    seed: int
    steps: int  # env steps reached (the last logged row)
    hours: float  # wall hours over the logged rows
    threads: int
    nfe: tuple[float, float, float, float] | None  # first, median, last, max ode_nfe
    schedule: str = "-"  # sim_schedule of a state run with a simulator, else "-"

    @property
    def core_hours(self) -> float:
        return self.hours * self.threads


def run_cost(folder: pathlib.Path) -> RunCost:
    """The cost of the run in `folder` (see the module docstring)."""
    config = configuration.load(folder / "config.yaml")
    rows = sorted(read_metrics(folder / "metrics.jsonl"), key=lambda r: r["step"])
    state = registry.is_state_task(config["task"])
    threads = int(config.get("mf_threads" if state else "threads", 1) or 1)
    hours, previous = 0.0, 0
    for row in (r for r in rows if "fps" in r):
        if row["fps"] > 0:
            hours += (row["step"] - previous) / row["fps"] / 3600
        previous = row["step"]
    nfe = [r["ode_nfe"] for r in rows if "ode_nfe" in r]
    summary = (nfe[0], float(np.median(nfe)), nfe[-1], max(nfe)) if nfe else None
    variant = registry.VARIANTS.get(config["variant"])
    schedule = config.get("sim_schedule", "-") if variant is not None and variant.simulator else "-"
    return RunCost(config["task"], config["variant"], int(config["seed"]), previous, hours,
                   threads, summary, schedule)


def find_runs(roots: Sequence[pathlib.Path]) -> list[pathlib.Path]:
    folders = []
    for root in roots:
        if not root.is_dir():
            raise SystemExit(f"error: {root} is not a folder")
        folders += [p.parent for p in sorted(root.rglob("config.yaml"))
                    if any((p.parent / n).exists() for n in ("metrics.jsonl", "metrics.jsonl.gz"))]
    if not folders:
        raise SystemExit(f"error: no run (config.yaml + metrics.jsonl) under {', '.join(map(str, roots))}")
    return folders


def table(costs: Sequence[RunCost]) -> str:
    """A markdown table, one row per run."""
    out = io.StringIO()
    out.write("| task | variant | schedule | seed | env steps | wall h | threads | core-h | "
              "NFE first | NFE median | NFE last | NFE max |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for c in sorted(costs, key=lambda c: (c.task, c.variant, c.schedule, c.seed)):
        nfe = " | ".join(f"{v:.1f}" for v in c.nfe) if c.nfe else "- | - | - | -"
        out.write(f"| {c.task} | {c.variant} | {c.schedule} | {c.seed} | {c.steps:,} | {c.hours:.2f} | "
                  f"{c.threads} | {c.core_hours:.2f} | {nfe} |\n")
    return out.getvalue()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dreamer.experiments.run_cost",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("roots", nargs="+", type=pathlib.Path, help="sweep roots or run folders")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="also write the table here")
    args = parser.parse_args(argv)
    text = table([run_cost(folder) for folder in find_runs(args.roots)])
    if args.out is not None:
        atomic_write(args.out, text.encode())
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
