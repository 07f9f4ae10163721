"""The world-model studies' data: random-policy episodes per task, repeat and split, cached
as .npz and reused; test windows; a CSV writer. Shared by `dreamer.studies.wmstudy` and
`dreamer.studies.wmtime`."""
from __future__ import annotations

import csv
import io
import pathlib
from typing import Any

import numpy as np

from dreamer.common.checkpoint import atomic_write
from dreamer.pixel.replay import load_episode, save_episode
from dreamer.pixel.rollout import run_episode
from envs import make_env

SPLIT_SEEDS = {"train": 100_000, "test": 200_000}  # disjoint env seeds per split


def load_dataset(config: Any, cache: pathlib.Path, split: str, count: int) -> list[dict]:
    """`count` random-policy episodes of the split, collected once and cached as .npz."""
    folder = cache / f"{config.task}_t{config.time_limit}_r{config.action_repeat}" / split
    folder.mkdir(parents=True, exist_ok=True)
    paths = sorted(folder.glob("*.npz"))
    for index in range(len(paths), count):
        seed = SPLIT_SEEDS[split] + index
        env = make_env(config, seed)
        rng = np.random.default_rng(seed)
        policy = lambda image, state: (rng.uniform(-1, 1, env.action_dim).astype(np.float32), None)
        save_episode(folder, index, run_episode(env, policy))
    episodes = [load_episode(p) for p in sorted(folder.glob("*.npz"))[:count]]
    return [e for e in episodes if e is not None]


def eval_windows(episodes: list[dict], length: int) -> dict[str, np.ndarray]:
    """Non-overlapping windows of `length` steps from every test episode: [W, length, ...]."""
    chunks = [{k: v[s:s + length] for k, v in e.items()}
              for e in episodes for s in range(0, len(e["reward"]) - length + 1, length)]
    return {k: np.stack([c[k] for c in chunks]) for k in chunks[0]}


def write_csv(rows: list[dict], path: pathlib.Path) -> None:
    keys = list(dict.fromkeys(k for row in rows for k in row))
    text = io.StringIO()
    writer = csv.DictWriter(text, keys)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, text.getvalue())
