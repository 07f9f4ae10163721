"""Time as data: episodes record their action repeat, batches carry dt, the interval reaches
the cell, the training path at the training repeat is the one from before, bad keys are
refused before anything is written."""
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch

from dreamer import config as configuration
from dreamer.pixel.agent import Dreamer
from dreamer.pixel.behavior import imagination_interval
from dreamer.pixel.replay import (Replay, episode_frames, intervals, sample_chunks,
                                  save_episode, with_repeat)
from dreamer.pixel.trainer import Trainer
from dreamer.pixel.world_model import WorldModel

ROOT = pathlib.Path(__file__).resolve().parents[3]


def at_repeat(episode, repeat):
    return {**episode, "repeat": np.full(len(episode["reward"]), repeat, np.int32)}


def spy_on_cell(monkeypatch, cell):
    """Record the dt (None or a copy) of every call of `cell`."""
    seen, forward = [], cell.forward
    def spy(x, h, dt=None):
        seen.append(None if dt is None else dt.detach().clone())
        return forward(x, h, dt)
    monkeypatch.setattr(cell, "forward", spy)
    return seen


def test_old_episodes_load_as_the_training_repeat(tmp_path, episode_for):
    save_episode(tmp_path, 0, episode_for(10, seed=0))  # saved before repeats were recorded
    replay = Replay(tmp_path, ram_steps=1000, action_repeat=2)
    np.testing.assert_array_equal(replay.episodes[0]["repeat"], np.full(11, 2))
    assert replay.total_frames == 20 and replay.total_steps == 10
    batch = replay.sample(4, 5, np.random.default_rng(0))
    assert "dt" not in batch and "repeat" not in batch  # all at the training repeat: no dt
    assert Replay(tmp_path, ram_steps=1000).episodes[0].keys() == {"image", "action", "reward"}


def test_a_batch_of_repeats_1_and_4_carries_dt_half_and_two(tmp_path, episode_for):
    replay = Replay(tmp_path, ram_steps=1000, action_repeat=2)
    for index, repeat in enumerate((1, 4, 1, 4)):
        episode = at_repeat(episode_for(12, seed=index), repeat)
        episode["reward"][:] = repeat  # the reward tells each chunk's episode
        replay.add(episode)
    assert replay.total_frames == 2 * 12 * 1 + 2 * 12 * 4
    reloaded = Replay(tmp_path, ram_steps=1000, action_repeat=2)  # the repeat is on disk
    assert [int(e["repeat"][0]) for e in reloaded.episodes] == [1, 4, 1, 4]
    batch = reloaded.sample(32, 6, np.random.default_rng(0))
    assert batch["dt"].shape == (32, 6) and batch["dt"].dtype == np.float32
    assert set(np.unique(batch["dt"])) == {0.5, 2.0}
    np.testing.assert_array_equal(batch["dt"], batch["reward"] / 2)  # each row its episode's
    raw = sample_chunks(list(reloaded.episodes), 32, 6, np.random.default_rng(0))
    np.testing.assert_array_equal(raw["repeat"], batch["reward"])  # same draws without dt
    np.testing.assert_array_equal(raw["image"], batch["image"])


def test_intervals_and_frames():
    assert intervals(np.array([2, 2]), 2) is None
    np.testing.assert_array_equal(intervals(np.array([1, 4]), 2), [0.5, 2.0])
    episode = with_repeat({"reward": np.zeros(4)}, 3)
    assert episode_frames(episode, 2) == 9 and episode_frames({"reward": np.zeros(4)}, 2) == 6


@pytest.mark.parametrize("variant", ["gru", "gru_dt", "ode"])
def test_the_interval_reaches_the_cell_from_the_recorded_repeat(tmp_path, episode_for,
                                                                monkeypatch, variant):
    config = configuration.compose(["defaults", "debug"], variant)
    replay = Replay(tmp_path, ram_steps=1000, action_repeat=config.action_repeat)
    for index, repeat in enumerate((1, 4)):
        replay.add(at_repeat(episode_for(12, action_dim=1, seed=index), repeat))
    batch = {k: torch.from_numpy(v) for k, v in
             replay.sample(config.batch_size, config.batch_length, np.random.default_rng(1)).items()}
    torch.manual_seed(0)
    model = WorldModel(config, action_dim=1)
    seen = spy_on_cell(monkeypatch, model.rssm.cell)
    model.loss(batch)
    assert len(seen) == config.batch_length
    for t, dt in enumerate(seen):  # step t of every row: that row's episode's interval
        torch.testing.assert_close(dt, batch["dt"][:, t], rtol=0, atol=0)
    assert set(torch.cat(seen).tolist()) == {0.5, 2.0}


@pytest.mark.parametrize("variant", ["gru", "gru_dt", "ode"])
def test_dt_of_ones_is_the_training_path_bit_for_bit(batch_for, variant):
    config = configuration.compose(["defaults", "debug"], variant)
    batch = batch_for(config, action_dim=1)
    losses = []
    for extra in ({}, {"dt": torch.ones_like(batch["reward"])}):
        torch.manual_seed(0)
        model = WorldModel(config, action_dim=1)
        loss, post, _ = model.loss({**batch, **extra})
        losses.append((loss, post.deter))
    assert torch.equal(losses[0][0], losses[1][0]) and torch.equal(losses[0][1], losses[1][1])


def test_the_reward_head_learns_a_rate_and_predicts_per_step(batch_for):
    """With the plain GRU (blind to dt) the model is the same at any dt, so a batch at dt 2
    with rewards 2r costs what a batch at the training repeat with rewards r does, and
    `predict` gives back twice the head."""
    config = configuration.compose(["defaults", "debug"], "gru")
    batch = batch_for(config, action_dim=1)
    torch.manual_seed(0)
    model = WorldModel(config, action_dim=1)
    two = torch.full_like(batch["reward"], 2.0)
    torch.manual_seed(1)
    at_two = model.loss({**batch, "reward": 2 * batch["reward"], "dt": two})[2]["reward_loss"]
    torch.manual_seed(1)
    at_one = model.loss(batch)[2]["reward_loss"]
    torch.testing.assert_close(at_two, at_one)
    torch.manual_seed(2)
    _, per_step = model.predict({**batch, "dt": two})
    torch.manual_seed(2)
    _, head = model.predict(batch)
    torch.testing.assert_close(per_step, 2 * head)


def test_acting_and_imagining_at_another_interval(monkeypatch):
    config = configuration.compose(["defaults", "debug"], "ode", {"eval_repeat": 4})
    assert imagination_interval(config) == 2.0
    assert imagination_interval(configuration.compose(["defaults", "debug"], "ode")) is None
    torch.manual_seed(0)
    agent = Dreamer(config, 1, torch.device("cpu"))
    assert agent.behavior.gamma == pytest.approx(config.gamma ** 2)
    seen = spy_on_cell(monkeypatch, agent.world_model.rssm.cell)
    image = torch.zeros(3, 3, 64, 64, dtype=torch.uint8)
    agent.act(image, None, explore=False, dt=0.5)
    agent.act(image, None, explore=False)
    torch.testing.assert_close(seen[0], torch.full((3,), 0.5))
    assert seen[1] is None
    post = agent.world_model.rssm.initial(3)
    post = post.map(lambda x: x[:, None])
    seen.clear()
    agent.behavior.losses(post, agent.world_model.rssm, agent.world_model.reward)
    assert len(seen) == config.horizon and all(torch.equal(d, torch.full((3,), 2.0)) for d in seen)


def test_training_at_repeats_1_and_4_in_turn_counts_physics_steps(tmp_path):
    config = configuration.compose(["defaults", "debug"], "ode",
                                   {"steps": 800, "train_repeats": "1,4", "eval_repeat": 4})
    trainer = Trainer(config, tmp_path / "run")
    trainer.run()
    repeats = [int(e["repeat"][0]) for e in trainer.replay.episodes]
    assert repeats == [1, 4, 1, 4]
    assert [len(e["reward"]) - 1 for e in trainer.replay.episodes] == [200, 50, 200, 50]
    assert trainer.step == 800 == trainer.replay.total_frames
    assert trainer.eval_env.action_repeat == 4
    resumed = Trainer(configuration.Config({**config, "steps": 1000}), tmp_path / "run")
    assert resumed.step == 800 and resumed.env.action_repeat == 1


@pytest.mark.parametrize("overrides, message", [
    ({"train_repeats": "1,x"}, "train_repeats='1,x' is not allowed"),
    ({"train_repeats": "0,4"}, "train_repeats='0,4' is not allowed"),
    ({"eval_repeat": -1}, "eval_repeat=-1 must be >= 0"),
    ({"train_repeats": "1,40"}, "batch_length=10 exceeds the episode length"),
    ({"eval_repeat": 40}, "the longest repeat 40"),
])
def test_bad_repeat_keys_are_refused(overrides, message):
    with pytest.raises(configuration.ConfigError, match=message):
        configuration.compose(["defaults", "debug"], "ode", overrides)


@pytest.mark.parametrize("args, message", [
    (["--train_repeats", "1,x"], "train_repeats='1,x' is not allowed"),
    (["--eval_repeat", "40"], "the longest repeat 40"),
])
def test_bad_repeat_keys_exit_2_without_writing(tmp_path, args, message):
    logdir = tmp_path / "run"
    result = subprocess.run([sys.executable, str(ROOT / "train.py"), "--configs", "defaults",
                             "debug", "--logdir", str(logdir), *args], cwd=ROOT,
                            capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not logdir.exists()


def test_state_variants_refuse_repeat_keys():
    with pytest.raises(configuration.ConfigError, match="repeats no actions"):
        configuration.compose(["defaults", "debug"], "sac", {"task": "gym_hopper",
                                                              "train_repeats": "1,4"})
