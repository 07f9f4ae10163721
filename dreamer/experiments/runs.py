"""A sweep root's runs as evaluation curves: every folder below it with `config.yaml` and
`metrics.jsonl` (plain or gzipped), keyed by (task, variant, seed)."""
from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import numpy as np

from dreamer import config as configuration
from dreamer import registry
from dreamer.common.logger import read_metrics


@dataclass
class RunCurve:
    task: str
    variant: str
    seed: int
    eval_every: int
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    returns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stds: np.ndarray = field(default_factory=lambda: np.zeros(0))  # over episodes, ddof 0; NaN: not logged
    episodes: int = 1  # evaluation episodes per point

    def __post_init__(self) -> None:
        if len(self.stds) != len(self.steps):  # built without one std per evaluation
            self.stds = np.full(len(self.steps), np.nan)

    def at(self, step: int) -> float | None:
        """The last eval return at or before `step`, if within one eval interval of it."""
        index = np.searchsorted(self.steps, step, side="right") - 1
        if index < 0 or step - self.steps[index] >= self.eval_every:
            return None
        return float(self.returns[index])


def load_runs(root: pathlib.Path) -> list[RunCurve]:
    runs = []
    for path in sorted(root.rglob("config.yaml")):
        config = configuration.load(path)
        rows = [r for r in read_metrics(path.parent / "metrics.jsonl") if "eval_return" in r]
        rows.sort(key=lambda r: r["step"])
        state = registry.is_state_task(config["task"])  # sb3_* bench runs too
        every = config.get("mf_eval_every", config["eval_every"]) if state else config["eval_every"]
        episodes = config.get("mf_eval_episodes", 1) if state else config["eval_episodes"]
        runs.append(RunCurve(config["task"], config["variant"], config["seed"],
                             every, np.array([r["step"] for r in rows]),
                             np.array([r["eval_return"] for r in rows], dtype=float),
                             np.array([r.get("eval_return_std", np.nan) for r in rows], dtype=float),
                             int(episodes)))
    return runs
