"""kill -9 at random moments, then rerun the same command: the run completes, intact."""
import json
import pathlib
import random
import subprocess
import sys
import time

import numpy as np
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _episodes(logdir: pathlib.Path) -> int:
    return len(list((logdir / "replay").glob("*.npz")))


def _kill_after_episode(command: list[str], logdir: pathlib.Path, delay: float) -> bool:
    """Start the run; SIGKILL it `delay` s after it saved one more replay episode.

    Kill points are tied to the run's progress, not to wall time, so the kills land
    mid-run (in the updates, evaluation, checkpoint or next collection that follow an
    episode) on fast and slow machines alike, and every round moves the run forward.
    Returns whether it was killed (False: the run finished first).
    """
    start = _episodes(logdir)
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    while process.poll() is None and _episodes(logdir) == start:
        time.sleep(0.02)
    time.sleep(delay)
    killed = process.poll() is None
    if killed:
        process.kill()
    process.wait()
    return killed


def test_sigkill_at_random_points_then_resume(tmp_path):
    logdir = tmp_path / "run"
    command = [sys.executable, str(ROOT / "train.py"), "--configs", "defaults", "debug",
               "--steps", "1000", "--logdir", str(logdir)]
    rng = random.Random(0)
    kills = sum(_kill_after_episode(command, logdir, rng.uniform(0.0, 1.5)) for _ in range(5))
    assert kills >= 3
    final = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert final.returncode == 0, final.stderr

    saved = torch.load(logdir / "checkpoint.pt", weights_only=True)
    assert saved["step"] == 1000
    episodes = sorted((logdir / "replay").glob("*.npz"))
    assert len(episodes) == 5  # 200 env steps each: none lost, no extra
    assert not list((logdir / "replay").glob("*.tmp"))
    for path in episodes:
        with np.load(path) as data:
            assert data["image"].shape == (101, 3, 64, 64)
    expected_updates = 2 + (1000 - 200) // 100 * 2
    assert saved["counters"]["updates"] == expected_updates
    adam = saved["agent"]["optimizers"]["model"]["state"][0]["step"]
    assert int(adam) == expected_updates  # optimizer continued across kills, never reset

    lines = (logdir / "metrics.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in lines]  # no torn line: every line parses
    for name in ("model_loss", "eval_return", "train_return"):
        steps = [row["step"] for row in rows if name in row]
        assert steps == sorted(set(steps)), name  # no duplicates
    events = EventAccumulator(str(logdir), size_guidance={"scalars": 0})
    events.Reload()
    for tag in ("model_loss", "eval_return", "train_return"):
        steps = [event.step for event in events.Scalars(tag)]
        assert steps == sorted(set(steps)), tag
