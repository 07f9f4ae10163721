"""Replay of whole episodes: one compressed `.npz` per episode on disk, a bounded set in RAM.

An episode is a dict of arrays with a common length L + 1 (L agent steps):
image uint8 [L + 1, 3, 64, 64], action float32 [L + 1, A] (action[t] led to image[t];
action[0] = 0), reward float32 [L + 1] (reward[0] = 0), and repeat int32 [L + 1]: the action
repeat (physics steps) of the step that led to image[t] (repeat[0]: the episode's repeat).
Episodes saved before the repeat was recorded load with the run's `action_repeat`.

Time is data: a step at repeat r covers r / action_repeat training intervals, so a sampled
batch carries dt [B, T] = repeat / action_repeat (float32), but only when some step is not at
the training repeat; a batch entirely at the training repeat has no dt, and the world model
runs its training path exactly as before time became data (`intervals`).
"""
from __future__ import annotations

import collections
import io
import pathlib
import uuid
import warnings
import zipfile

import numpy as np

from dreamer.common.checkpoint import atomic_write

REPEAT = "repeat"  # the episode key of the per-step action repeat

def episode_length(episode: dict[str, np.ndarray]) -> int:
    """Agent steps in an episode (its arrays hold one more entry: the first observation)."""
    return len(episode["reward"]) - 1


def episode_frames(episode: dict[str, np.ndarray], action_repeat: int) -> int:
    """Physics steps (env steps) of an episode: the sum of its steps' repeats, or L x
    `action_repeat` for an episode without a recorded repeat."""
    if REPEAT in episode:
        return int(episode[REPEAT][1:].sum())
    return episode_length(episode) * action_repeat


def with_repeat(episode: dict[str, np.ndarray], repeat: int) -> dict[str, np.ndarray]:
    """`episode` with a recorded repeat: its own if it has one, else `repeat` at every step
    (an episode saved before repeats were recorded was collected at the run's repeat)."""
    if REPEAT in episode:
        return episode
    return {**episode, REPEAT: np.full(len(episode["reward"]), repeat, np.int32)}


def intervals(repeat: np.ndarray, action_repeat: int) -> np.ndarray | None:
    """dt = repeat / action_repeat (float32, same shape): each step's interval in units of
    the training interval; None when every step is at the training repeat (the model's
    training path, computed exactly as before time became data)."""
    repeat = np.asarray(repeat)
    if np.all(repeat == action_repeat):
        return None
    return (repeat / action_repeat).astype(np.float32)


def with_intervals(batch: dict[str, np.ndarray], action_repeat: int) -> dict[str, np.ndarray]:
    """A sampled batch for the world model: `repeat` [B, T] replaced by dt [B, T]
    (`intervals`), or dropped when every step is at the training repeat."""
    batch = dict(batch)
    repeat = batch.pop(REPEAT, None)
    dt = None if repeat is None else intervals(repeat, action_repeat)
    if dt is not None:
        batch["dt"] = dt
    return batch


def save_episode(directory: pathlib.Path, index: int, episode: dict[str, np.ndarray]) -> pathlib.Path:
    """Write `episode` as `<index>-<length>-<id>.npz`, atomically (temp file + rename)."""
    path = directory / f"{index:06d}-{episode_length(episode):04d}-{uuid.uuid4().hex[:8]}.npz"
    with io.BytesIO() as buffer:
        np.savez_compressed(buffer, **episode)
        atomic_write(path, buffer.getvalue(), phase="replay_write")
    return path


def file_length(path: pathlib.Path) -> int:
    """Agent steps of the episode file `path`, read from its name (see `save_episode`)."""
    return int(path.name.split("-")[1])


def load_episode(path: pathlib.Path) -> dict[str, np.ndarray] | None:
    """An episode from disk, or None (with a warning) if the file is truncated or corrupt."""
    try:
        with np.load(path) as data:
            episode = {key: data[key] for key in data.files}
        lengths = {len(v) for v in episode.values()}
        if len(lengths) != 1 or "reward" not in episode:
            raise ValueError(f"inconsistent arrays {sorted(episode)}")
        return episode
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        warnings.warn(f"skipping unreadable replay episode {path}: {error}")
        return None


class Replay:
    """Episodes of one run: all on disk under `directory`, the newest in RAM.

    RAM holds at most `ram_steps` agent steps (oldest episodes dropped, files kept).
    `total_steps` counts the agent steps of every stored episode, in RAM or not, and
    `total_frames` their physics steps (each step's repeat). With `action_repeat` (the
    run's training repeat), episodes get a recorded repeat (`with_repeat`: old ones load as
    `action_repeat`) and batches carry dt instead (`with_intervals`); without it, episodes
    stay as given and batches keep any raw `repeat`.
    """

    def __init__(self, directory: pathlib.Path, ram_steps: int,
                 action_repeat: int | None = None) -> None:
        self.directory = pathlib.Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.ram_steps = ram_steps
        self.action_repeat = action_repeat
        self.episodes: collections.deque[dict[str, np.ndarray]] = collections.deque()
        self.ram_used = 0
        self.total_episodes = 0
        self.total_steps = 0
        self.total_frames = 0
        for partial in self.directory.glob("*.npz.tmp"):  # a write cut off by a crash
            partial.unlink()
        for path in sorted(self.directory.glob("*.npz")):
            episode = load_episode(path)
            if episode is not None:
                self._remember(episode)

    def _remember(self, episode: dict[str, np.ndarray]) -> None:
        if self.action_repeat is not None:
            episode = with_repeat(episode, self.action_repeat)
        self.episodes.append(episode)
        self.ram_used += episode_length(episode)
        self.total_episodes += 1
        self.total_steps += episode_length(episode)
        self.total_frames += episode_frames(episode, self.action_repeat or 1)
        while self.ram_used > self.ram_steps and len(self.episodes) > 1:
            self.ram_used -= episode_length(self.episodes.popleft())

    def add(self, episode: dict[str, np.ndarray]) -> pathlib.Path:
        """Store a finished episode on disk (atomically) and in RAM."""
        if self.action_repeat is not None:
            episode = with_repeat(episode, self.action_repeat)
        path = save_episode(self.directory, self.total_episodes, episode)
        self._remember(episode)
        return path

    def sample(self, batch: int, length: int, rng: np.random.Generator,
               window: int | None = None) -> dict[str, np.ndarray]:
        """`batch` chunks of `length` steps from the newest `window` episodes in RAM (all if
        None); see `sample_chunks` (with the replay's `action_repeat`)."""
        return sample_chunks(list(self.episodes)[-(window or 0):], batch, length, rng,
                             self.action_repeat)


def sample_chunks(episodes: list[dict[str, np.ndarray]], batch: int, length: int,
                  rng: np.random.Generator, action_repeat: int | None = None
                  ) -> dict[str, np.ndarray]:
    """`batch` chunks of `length` consecutive entries: dict of [batch, length, ...].

    Episodes are drawn uniformly among those at least `length` long, then a start uniformly
    within the episode; only the chunks are copied. With `action_repeat`, a recorded
    `repeat` becomes dt (`with_intervals`); the draws are the same either way.
    """
    episodes = [e for e in episodes if len(e["reward"]) >= length]
    if not episodes:
        raise ValueError(f"no episode in replay holds {length} steps")
    chunks = []
    for pick in rng.integers(0, len(episodes), batch):
        episode = episodes[pick] if action_repeat is None else with_repeat(episodes[pick],
                                                                             action_repeat)
        start = rng.integers(0, len(episode["reward"]) - length + 1)
        chunks.append({k: v[start:start + length] for k, v in episode.items()})
    if len({frozenset(c) for c in chunks}) > 1:
        raise ValueError("episodes with and without a recorded repeat in one batch; pass "
                         "the run's action_repeat")
    stacked = {key: np.stack([c[key] for c in chunks]) for key in chunks[0]}
    return stacked if action_repeat is None else with_intervals(stacked, action_repeat)
