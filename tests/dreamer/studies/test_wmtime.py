"""The time-aware world-model study: its evaluation library on synthetic windows, and the
command end to end on a tiny setting."""
import json

import numpy as np
import pytest
import torch

from dreamer import config as configuration
from dreamer.pixel.world_model import WorldModel, preprocess
from dreamer.studies import time_eval, wmtime


def model_and_windows(variant="ode", windows=3, steps=12, seed=0):
    config = configuration.compose(["defaults", "debug"], variant)
    torch.manual_seed(seed)
    model = WorldModel(config, action_dim=1).eval()
    g = torch.Generator().manual_seed(seed)
    batch = {"image": torch.randint(0, 256, (windows, steps, 3, 64, 64), dtype=torch.uint8,
                                    generator=g),
             "action": torch.rand(windows, steps, 1, generator=g) * 2 - 1,
             "reward": torch.rand(windows, steps, generator=g)}
    return model, batch


@pytest.fixture
def no_noise(monkeypatch):
    """The RSSM's samples at their means: filters compare deterministically."""
    monkeypatch.setattr(torch, "randn_like", torch.zeros_like)


def test_drop_masks_keep_frame_zero_and_drop_the_fraction():
    kept = time_eval.drop_masks(50, 21, 0.3, seed=3)
    assert kept.shape == (50, 21) and kept[:, 0].all()
    assert (~kept).sum(1).tolist() == [6] * 50  # round(0.3 x 20)
    np.testing.assert_array_equal(kept, time_eval.drop_masks(50, 21, 0.3, seed=3))
    assert not np.array_equal(kept, time_eval.drop_masks(50, 21, 0.3, seed=4))
    assert time_eval.drop_masks(4, 21, 0.0, seed=3).all()


def test_window_length_and_picks():
    assert time_eval.window_length(5, 1) == 53 and time_eval.window_length(5, 8) == 11
    with pytest.raises(ValueError, match="not a multiple"):
        time_eval.window_length(5, 5)
    picked = time_eval.pick_windows({"reward": np.arange(10)}, 4)["reward"]
    assert picked.tolist() == [0, 3, 6, 9]


@pytest.mark.parametrize("bridge", time_eval.BRIDGES)
def test_with_nothing_dropped_the_filter_is_the_posterior(no_noise, bridge):
    model, batch = model_and_windows()
    kept = torch.ones(3, 12, dtype=torch.bool)
    states = time_eval.filter_with_gaps(model, batch["image"], batch["action"], kept, bridge)
    post, _ = model.rssm.observe(model.encoder(preprocess(batch["image"])), batch["action"])
    exact = bridge == "per_frame"  # one_step's mean action is a difference of cumsums
    tolerance = {"rtol": 0, "atol": 0} if exact else {"rtol": 1e-5, "atol": 1e-6}
    torch.testing.assert_close(states.deter, post.deter, **tolerance)
    torch.testing.assert_close(states.mean, post.mean, **tolerance)


def test_one_step_bridges_a_gap_with_one_step_of_its_length(no_noise):
    """Frames 1 and 2 dropped: frame 3's state is one posterior step of dt 3 from frame 0's,
    with the mean of actions 1..3, and frame 2's prediction one prior step of dt 2."""
    model, batch = model_and_windows(steps=5)
    kept = torch.ones(3, 5, dtype=torch.bool)
    kept[:, 1:3] = False
    states = time_eval.filter_with_gaps(model, batch["image"], batch["action"], kept, "one_step")
    rssm, embed = model.rssm, model.encoder(preprocess(batch["image"]))
    first = rssm.obs_step(rssm.initial(3), batch["action"][:, 0], embed[:, 0])
    three = torch.full((3,), 3.0)
    expected = rssm.obs_step(first, batch["action"][:, 1:4].mean(1), embed[:, 3], three)
    torch.testing.assert_close(states.deter[:, 3], expected.deter, rtol=1e-6, atol=1e-6)
    two = rssm.img_step(first, batch["action"][:, 1:3].mean(1), torch.full((3,), 2.0))
    torch.testing.assert_close(states.mean[:, 2], two.mean, rtol=1e-6, atol=1e-6)
    per_frame = time_eval.filter_with_gaps(model, batch["image"], batch["action"], kept,
                                           "per_frame")
    assert not torch.allclose(per_frame.deter[:, 3], states.deter[:, 3])  # another bridge


def test_the_plain_gru_predicts_the_same_images_with_or_without_dt(no_noise):
    model, batch = model_and_windows("gru", steps=17)  # 5 + 48 / 4
    as_trained = time_eval.interval_errors(model, batch, 4, None, 5)
    told = time_eval.interval_errors(model, batch, 4, 2.0, 5)
    for key in ("mse_h1", "mse_p24", "mse_mean", "reward_mse"):
        assert told[key] == pytest.approx(as_trained[key], rel=1e-6)
    ode, batch = model_and_windows("ode", steps=17)
    assert time_eval.interval_errors(ode, batch, 4, 2.0, 5)["mse_p24"] != pytest.approx(
        time_eval.interval_errors(ode, batch, 4, None, 5)["mse_p24"], rel=1e-9)


def test_copy_last_is_exact_where_frames_are_seen():
    _, batch = model_and_windows(steps=30)  # 6 + 48 / 2
    kept = torch.ones(3, 6, dtype=torch.bool)
    kept[:, 2] = False
    errors = time_eval.baseline_gap_errors(torch.zeros(3, 64, 64), 0.0, batch, kept, 6, 2)
    truth = preprocess(batch["image"])
    copy = errors["copy_last"]
    expected_gap = (truth[:, 2] - truth[:, 1]).square().mean()
    assert copy["gap_mse"] == pytest.approx(float(expected_gap), rel=1e-5)
    assert copy["filter_mse"] == pytest.approx(float(expected_gap) / 5, rel=1e-5)
    expected_h1 = (truth[:, 6] - truth[:, 5]).square().mean()
    assert copy["mse_h1"] == pytest.approx(float(expected_h1), rel=1e-5)


def test_training_means_are_per_physics_step():
    episodes = [{"image": np.zeros((3, 3, 64, 64), np.uint8), "reward": np.array([0, 2, 2.0]),
                 "repeat": np.full(3, 2)},
                {"image": np.full((3, 3, 64, 64), 255, np.uint8), "reward": np.array([0, 4, 4.0]),
                 "repeat": np.full(3, 4)}]
    image, rate = time_eval.training_means(episodes)
    assert rate == pytest.approx(1.0)
    torch.testing.assert_close(image, torch.zeros(3, 64, 64))  # the mean of 0 and 255, centred


STUDY = ["--task", "dmc_cartpole_swingup", "--configs", "defaults", "debug", "--updates", "2",
         "--episodes", "2", "--test-episodes", "1", "--windows", "3", "--seeds", "0",
         "--cells", "gru", "ode", "--device", "cpu", "--pretrain", "2"]


def test_study_end_to_end_resumes_and_reports(tmp_path, capsys):
    paths = ["--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out"),
             "--models", str(tmp_path / "models")]
    assert wmtime.main(STUDY + paths) == 0
    rows = tmp_path / "out" / "rows"
    saved = sorted(p.name for p in rows.glob("*.json"))
    assert saved == ["dmc_cartpole_swingup_1and4_gru_s0.json", "dmc_cartpole_swingup_1and4_ode_s0.json",
                     "dmc_cartpole_swingup_2_gru_s0.json", "dmc_cartpole_swingup_2_ode_s0.json",
                     "dmc_cartpole_swingup_baselines.json"]
    ode = json.loads((rows / "dmc_cartpole_swingup_2_ode_s0.json").read_text())["rows"]
    points = {(r["kind"], r["mode"], r.get("test_repeat"), r.get("drop")) for r in ode}
    assert ("interval", "dt", 1, None) in points and ("interval", "as_trained", 4, None) in points
    assert ("gap", "one_step", None, 0.5) in points and ("gap", "per_frame", None, 0.1) in points
    # at the training repeat, dt 1 is the training path and the draws are common: the two
    # modes are the same numbers, so paired differences carry no sampling noise
    same = [r for r in ode if r["kind"] == "interval" and r["test_repeat"] == 2]
    assert len(same) == 2 and same[0]["mse_p24"] == same[1]["mse_p24"]
    assert same[0]["mse_h1"] == same[1]["mse_h1"] and same[0]["kl"] == same[1]["kl"]
    mixed = json.loads((rows / "dmc_cartpole_swingup_1and4_ode_s0.json").read_text())["rows"]
    assert sorted(r["test_repeat"] for r in mixed) == [1, 2, 4, 8]
    assert {r["dt"] for r in mixed} == {0.5, 1.0, 2.0, 4.0}
    tables = (tmp_path / "out" / "tables.md").read_text()
    assert "repeat 2 (interpolation)" in tables and "repeat 8 (extrapolation)" in tables
    assert "ode (one_step)" in tables and "copy_last" in tables
    assert (tmp_path / "out" / "cartpole_swingup_train2_mse_p24.png").exists()
    assert (tmp_path / "models" / "dmc_cartpole_swingup_perception.pt").exists()
    before = {p.name: p.stat().st_mtime_ns for p in rows.glob("*_s0.json")}
    capsys.readouterr()
    assert wmtime.main(STUDY + paths) == 0  # everything saved: nothing trained again
    assert "update 1/2" not in capsys.readouterr().out
    assert before == {p.name: p.stat().st_mtime_ns for p in rows.glob("*_s0.json")}
    assert wmtime.main(STUDY + paths + ["--reevaluate"]) == 0  # models loaded, not trained
    assert "update 1/2" not in capsys.readouterr().out
    assert wmtime.main(["--report-only", "--out", str(tmp_path / "out")]) == 0


@pytest.mark.parametrize("args, message", [
    (["--updates", "0"], "--updates 0 must be >= 1"),
    (["--pretrain", "-1"], "--pretrain -1 must be >= 0"),
    (["--action_repeat", "4"], "action_repeat=4"),
    (["--batch_sise", "4"], "did you mean 'batch_size'"),
])
def test_bad_arguments_exit_2_before_anything_is_written(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    assert wmtime.main(STUDY + ["--out", str(out), "--cache", str(tmp_path / "c")] + args) == 2
    assert message in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "c").exists()


def test_the_warm_start_gives_every_model_the_same_perception(tmp_path, monkeypatch):
    """With --pretrain, a gru model trains first from scratch; every model then starts its
    encoder and decoder from that one (its own RSSM and heads), and trains --updates."""
    starts = []
    original = wmtime.train_world_model
    def spy(config, episodes, updates, seed, device, action_dim, init=None, parts=(), **kw):
        model, seconds = original(config, episodes, updates, seed, device, action_dim, init,
                                  parts, **kw)
        starts.append((config.cell, updates, seed, tuple(parts), init, model))
        return model, seconds
    monkeypatch.setattr(wmtime, "train_world_model", spy)
    assert wmtime.main(STUDY + ["--trains", "2", "--updates", "1", "--cache", str(tmp_path / "c"),
                                "--out", str(tmp_path / "out"),
                                "--models", str(tmp_path / "models")]) == 0
    perception = starts[0][5]
    assert starts[0][:5] == ("gru", 2, wmtime.PERCEPTION_SEED, (), None)
    assert [s[:4] for s in starts[1:]] == [("gru", 1, 0, wmtime.PERCEPTION),
                                          ("ode", 1, 0, wmtime.PERCEPTION)]
    assert all(s[4] is perception for s in starts[1:])


def test_report_only_without_rows_exits_2(tmp_path, capsys):
    assert wmtime.main(["--report-only", "--out", str(tmp_path)]) == 2
    assert "no saved rows" in capsys.readouterr().err
