import json

import numpy as np
import pytest
from PIL import Image

from dreamer import config as configuration
from dreamer import report


def make_run(root, task, variant, seed, returns, eval_every=100, eval_episodes=1):
    logdir = root / task / variant / f"s{seed}"
    logdir.mkdir(parents=True)
    config = configuration.compose(["defaults", "debug"], variant,
                                   {"task": task, "seed": seed, "eval_every": eval_every,
                                    "eval_episodes": eval_episodes})
    configuration.save(config, logdir / "config.yaml")
    rows = [{"step": 100 * (i + 1), "eval_return": r} for i, r in enumerate(returns)]
    rows.insert(0, {"step": 50, "train_return": 1.0})
    (logdir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def synthetic_sweep(root):
    make_run(root, "dmc_walker_walk", "gru", 0, [1, 10])
    make_run(root, "dmc_walker_walk", "gru", 1, [3, 20])
    make_run(root, "dmc_walker_walk", "ode", 0, [2, 30])
    make_run(root, "dmc_walker_walk", "ode", 1, [4, 50])
    make_run(root, "dmc_walker_walk", "ode", 2, [5])  # shorter run: no eval at 200
    make_run(root, "dmc_hopper_stand", "gru", 0, [7, 8])  # only one seed, one variant


def test_table_numbers_match_hand_computation(tmp_path):
    synthetic_sweep(tmp_path / "runs")
    runs = report.load_runs(tmp_path / "runs")
    table, left_out = report.summarise(runs, 200)
    assert table["dmc_walker_walk"]["gru"] == (15.0, 5.0, 2)
    assert table["dmc_walker_walk"]["ode"] == (40.0, 10.0, 2)
    assert table["dmc_hopper_stand"]["gru"] == (8.0, 0.0, 1)
    assert left_out == ["dmc_walker_walk/ode/s2: no eval at step 200 (last eval: 100)"]
    early, _ = report.summarise(runs, 100)
    assert early["dmc_walker_walk"]["ode"] == (np.mean([2, 4, 5]), np.std([2, 4, 5]), 3)


def test_report_writes_markdown_csv_and_one_panel_per_task(tmp_path):
    synthetic_sweep(tmp_path / "runs")
    assert report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--step", "200"]) == 0
    markdown = (tmp_path / "out" / "table.md").read_text()
    assert "**40.0 ± 10.0 (n=2)**" in markdown and "15.0 ± 5.0 (n=2)" in markdown
    assert "| NODA-Dreamer |" in markdown and "–" in markdown  # ode has no hopper run
    csv_lines = (tmp_path / "out" / "table.csv").read_text().splitlines()
    assert csv_lines[0] == "task,variant,step,mean,std,seeds"
    assert "dmc_walker_walk,ode,200,40.0,10.0,2" in csv_lines
    with Image.open(tmp_path / "out" / "curves.png") as image:
        assert image.width == 450 * 2  # 4.5 inches x 100 dpi per task panel, 2 tasks


def test_a_variant_has_one_colour_in_every_panel(tmp_path, monkeypatch):
    from matplotlib.figure import Figure
    make_run(tmp_path / "runs", "dmc_walker_walk", "gru", 0, [1, 10])
    make_run(tmp_path / "runs", "dmc_walker_walk", "ode", 0, [2, 30])
    make_run(tmp_path / "runs", "dmc_hopper_stand", "ode", 0, [7, 8])  # no gru here
    saved = []
    monkeypatch.setattr(Figure, "savefig", lambda figure, *a, **k: saved.append(figure))
    report.plot_curves(report.load_runs(tmp_path / "runs"), tmp_path)
    colours = [{line.get_label().split(" (")[0]: line.get_color() for line in axis.get_lines()
                if not line.get_label().startswith("_")} for axis in saved[0].axes]
    assert set(colours[0]) == {"NODA-Dreamer"} and set(colours[1]) == {"Dreamer", "NODA-Dreamer"}
    assert colours[0]["NODA-Dreamer"] == colours[1]["NODA-Dreamer"] != colours[1]["Dreamer"]


def test_paper_reference_values_are_kept_as_data():
    values = report.paper_values()
    assert values[("dmc_walker_walk", "ode")] == (764.9, 146.9)
    assert values[("dmc_hopper_stand", "gru")] == (198.0, 254.3)
    assert len(values) == 12


def test_dreamerv1_published_scores_near_the_table_step(tmp_path):
    assert report.published_near("dmc_cartpole_swingup", 100_000) == (100_000, 139.0)
    assert report.published_near("dmc_cheetah_run", 90_000) == (100_000, 128.0)
    assert report.published_near("dmc_cheetah_run", 50_000) is None  # no score within 1.25x
    assert report.published_near("gym_hopper", 100_000) is None
    table = {"dmc_cartpole_swingup": {"gru": (185.0, 5.0, 2)}, "dmc_reacher_easy": {"gru": (1.0, 0.0, 1)}}
    text = report.write_tables(table, 100_000, tmp_path)
    assert "| DreamerV1, published (scores.json) | 139.0 (at 100k) | – |" in text
    assert "DreamerV1, published" not in report.write_tables(table, 50_000, tmp_path)


def test_holds_table_applies_the_last_three_against_best_rule(tmp_path):
    make_run(tmp_path, "dmc_cartpole_swingup", "gru", 0, [50, 200, 180, 170, 160])  # 170 / 200
    make_run(tmp_path, "dmc_cartpole_swingup", "gru", 1, [80, 200, 140, 50, 60])    # 83.3 / 200
    make_run(tmp_path, "dmc_cartpole_swingup", "ode", 0, [10, 20])                  # too short
    runs = report.load_runs(tmp_path)
    text = report.holds_table(runs, step=500)
    assert "| dmc_cartpole_swingup | gru | 0 | 5 | 200.0 (200) | 170.0 | 0.85 | – | – | yes |" in text
    assert "| dmc_cartpole_swingup | gru | 1 | 5 | 200.0 (200) | 83.3 | 0.42 | – | – | **no** |" in text
    assert "| dmc_cartpole_swingup | ode | 0 | 2 | 20.0 (200) | – | – | – | – | not yet (last eval 200) |" in text
    assert "1 of 2 runs with a verdict hold." in text
    # a run short of the step shows its ratio so far, and no verdict
    make_run(tmp_path, "dmc_walker_walk", "gru", 0, [50, 200, 180, 170])  # to 400 of 500
    text = report.holds_table(report.load_runs(tmp_path), step=500)
    assert "| dmc_walker_walk | gru | 0 | 4 | 200.0 (200) | 183.3 | 0.92 | – | – | not yet (last eval 400) |" in text
    assert "1 of 2 runs with a verdict hold." in text
    # only evaluations up to the step count: seed 1 at 300 has last three 80, 200, 140
    early = report.holds_table(runs, step=300)
    assert "| dmc_cartpole_swingup | gru | 1 | 3 | 200.0 (200) | 140.0 | 0.70 | – | – | **no** |" in early
    assert "| 83.3 | 0.42 | – | – | yes |" in report.holds_table(runs, step=500, hold=0.4)


def test_noise_floor_is_one_without_noise_and_falls_with_it():
    flat = np.zeros(20)
    assert report.noise_floor(100.0, flat, episodes=10) == pytest.approx(1.0)
    small = report.noise_floor(100.0, np.full(20, 10.0), episodes=10)
    large = report.noise_floor(100.0, np.full(20, 60.0), episodes=10)
    assert 0.9 < small < 1.0 and large < small
    # more episodes per evaluation: smaller standard errors, a floor nearer 1
    assert report.noise_floor(100.0, np.full(20, 60.0), episodes=100) > large
    # a flat curve at 120 with walker-like noise (std 55 over 10 episodes, 20 evaluations)
    # falls short of the 0.8 rule by noise alone
    assert report.noise_floor(120.0, np.full(20, 55.0), episodes=10) < 0.8
    assert report.noise_floor(120.0, np.full(20, 55.0), 10) == report.noise_floor(120.0, np.full(20, 55.0), 10)
    assert np.isnan(report.noise_floor(100.0, np.array([1.0, np.nan, 1.0]), 10))
    assert np.isnan(report.noise_floor(100.0, np.ones(2), 10))


def test_flat_pass_chance_is_one_without_noise_and_falls_with_it():
    assert report.flat_pass_chance(100.0, np.zeros(20), episodes=10) == 1.0
    small = report.flat_pass_chance(100.0, np.full(20, 10.0), episodes=10)
    large = report.flat_pass_chance(100.0, np.full(20, 60.0), episodes=10)
    assert small > 0.99 and 0.0 < large < 0.6
    # the chance and the floor come from the same draws: a floor under the rule's 0.8
    # means a flat curve fails more often than it passes
    assert report.noise_floor(100.0, np.full(20, 60.0), 10) < 0.8
    # a looser rule passes more of the same flat curves; more episodes, too
    assert report.flat_pass_chance(100.0, np.full(20, 60.0), 10, hold=0.6) > large
    assert report.flat_pass_chance(100.0, np.full(20, 60.0), episodes=100) > large
    assert np.isnan(report.flat_pass_chance(100.0, np.array([1.0, np.nan, 1.0]), 10))


def test_holds_table_shows_the_noise_floor_where_stds_are_logged(tmp_path):
    make_run(tmp_path, "dmc_walker_walk", "gru", 0, [100, 160, 120, 125, 118], eval_episodes=10)
    make_run(tmp_path, "dmc_walker_walk", "ode", 0, [100, 160, 120, 125, 118])  # 1 episode
    for variant in ("gru", "ode"):
        path = tmp_path / "dmc_walker_walk" / variant / "s0" / "metrics.jsonl"
        rows = [json.loads(line) for line in path.read_text().splitlines()]
        for row in rows:
            if "eval_return" in row:
                row["eval_return_std"] = 50.0
        path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    runs = report.load_runs(tmp_path)
    assert [r.episodes for r in runs] == [10, 1] and len(runs[0].stds) == 5
    floor = report.noise_floor(121.0, np.full(5, 50.0), 10)
    chance = report.flat_pass_chance(121.0, np.full(5, 50.0), 10)
    text = report.holds_table(runs, step=500)
    assert f"| gru | 0 | 5 | 160.0 (200) | 121.0 | 0.76 | {floor:.2f} | {chance:.0%} | **no** |" in text
    # one episode per evaluation: its std says nothing of the noise
    assert "| ode | 0 | 5 | 160.0 (200) | 121.0 | 0.76 | – | – | **no** |" in text
    assert f"the 1 of 2 runs with a logged std flat at its last-three level" in text
    assert f"it would hold with chance {chance:.0%}." in text
    assert np.isnan(report.noise_floor(121.0, np.full(5, 50.0), 1))


def test_holds_table_marks_a_run_that_never_rose_above_its_first_evaluation(tmp_path):
    make_run(tmp_path, "dmc_cartpole_swingup", "ode", 1, [74, 75, 78, 74, 73])  # locked
    make_run(tmp_path, "dmc_cartpole_swingup", "ode", 2, [74, 190, 180, 170, 160])
    runs = report.load_runs(tmp_path)
    text = report.holds_table(runs, step=500)
    assert "| 78.0 (300) | 75.0 | 0.96 | – | – | yes, flat (best < 1.25 x first) |" in text
    assert "| 190.0 (200) | 170.0 | 0.89 | – | – | yes |" in text
    assert "2 of 2 runs with a verdict hold. 1 of them flat" in text
    # a looser threshold no longer calls it flat
    assert "yes, flat" not in report.holds_table(runs, step=500, rise=1.05)


def test_report_writes_holds_and_rejects_a_bad_hold(tmp_path, capsys):
    synthetic_sweep(tmp_path / "runs")
    assert report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    assert "runs with a verdict hold" in (tmp_path / "out" / "holds.md").read_text()
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "bad"), "--hold", "1.5"])
    assert exit_info.value.code == 2 and "--hold 1.5" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "bad"), "--rise", "0.5"])
    assert exit_info.value.code == 2 and "--rise 0.5" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_keep_runs_copies_the_small_files_and_rebuilds_the_same_table(tmp_path):
    synthetic_sweep(tmp_path / "runs")
    run = tmp_path / "runs" / "dmc_walker_walk" / "gru" / "s0"
    (run / "done.json").write_text('{"step": 200}')
    (run / "checkpoint.pt").write_bytes(b"large")
    assert report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--step", "200",
                        "--keep-runs"]) == 0
    kept = tmp_path / "out" / "runs" / "dmc_walker_walk" / "gru" / "s0"
    assert sorted(p.name for p in kept.iterdir()) == ["config.yaml", "done.json", "metrics.jsonl"]
    assert len(list((tmp_path / "out" / "runs").rglob("config.yaml"))) == 6
    again = report.summarise(report.load_runs(tmp_path / "out" / "runs"), 200)
    assert again == report.summarise(report.load_runs(tmp_path / "runs"), 200)


def test_run_curve_without_stds_has_no_noise_floor():
    """A curve built without one std per evaluation marks them not logged (NaN): its
    holds row gets a ratio and no floor."""
    run = report.RunCurve("t", "gru", 0, 100, np.array([100, 200, 300, 400]),
                          np.array([10.0, 40.0, 30.0, 20.0]))
    assert np.isnan(run.stds).all() and len(run.stds) == 4
    assert "| 30.0 | 0.75 | – | – | **no** |" in report.holds_table([run], step=400)
