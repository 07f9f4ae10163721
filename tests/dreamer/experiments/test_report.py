import numpy as np
import pytest
from PIL import Image

from dreamer.experiments import report


def synthetic_sweep(make_run, root):
    make_run(root, "dmc_walker_walk", "gru", 0, [1, 10])
    make_run(root, "dmc_walker_walk", "gru", 1, [3, 20])
    make_run(root, "dmc_walker_walk", "ode", 0, [2, 30])
    make_run(root, "dmc_walker_walk", "ode", 1, [4, 50])
    make_run(root, "dmc_walker_walk", "ode", 2, [5])  # shorter run: no eval at 200
    make_run(root, "dmc_hopper_stand", "gru", 0, [7, 8])  # only one seed, one variant


def test_table_numbers_match_hand_computation(tmp_path, make_run):
    synthetic_sweep(make_run, tmp_path / "runs")
    runs = report.load_runs(tmp_path / "runs")
    table, left_out = report.summarise(runs, 200)
    assert table["dmc_walker_walk"]["gru"] == (15.0, 5.0, 2)
    assert table["dmc_walker_walk"]["ode"] == (40.0, 10.0, 2)
    assert table["dmc_hopper_stand"]["gru"] == (8.0, 0.0, 1)
    assert left_out == ["dmc_walker_walk/ode/s2: no eval at step 200 (last eval: 100)"]
    early, _ = report.summarise(runs, 100)
    assert early["dmc_walker_walk"]["ode"] == (np.mean([2, 4, 5]), np.std([2, 4, 5]), 3)


def test_report_writes_markdown_csv_and_one_panel_per_task(tmp_path, make_run):
    synthetic_sweep(make_run, tmp_path / "runs")
    assert report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--step", "200"]) == 0
    markdown = (tmp_path / "out" / "table.md").read_text()
    assert "**40.0 ± 10.0 (n=2)**" in markdown and "15.0 ± 5.0 (n=2)" in markdown
    assert "| NODA-Dreamer |" in markdown and "–" in markdown  # ode has no hopper run
    csv_lines = (tmp_path / "out" / "table.csv").read_text().splitlines()
    assert csv_lines[0] == "task,variant,step,mean,std,seeds"
    assert "dmc_walker_walk,ode,200,40.0,10.0,2" in csv_lines
    with Image.open(tmp_path / "out" / "curves.png") as image:
        assert image.width == 450 * 2  # 4.5 inches x 100 dpi per task panel, 2 tasks


def test_a_variant_has_one_colour_in_every_panel(tmp_path, monkeypatch, make_run):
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


def test_published_curves_are_read_per_task_and_drawn_up_to_the_runs_reach(tmp_path, monkeypatch,
                                                                          make_run):
    from matplotlib.figure import Figure
    curves = report.published_curves()
    labels = [label for label, *_ in curves["gym_hopper"]]
    assert labels == ["MBPO, published (Hopper-v2)", "Spinning Up SAC, published (Hopper-v3)"]
    _, steps, mean, std = curves["gym_hopper"][0]
    assert mean[steps == 100_000].tolist() == [3325.0] and std[steps == 100_000].tolist() == [310.0]
    assert [label for label, *_ in curves["gym_half_cheetah"]] == [
        "Spinning Up SAC, published (HalfCheetah-v3)"]
    make_run(tmp_path / "runs", "gym_hopper", "sac", 0, [10.0] * 100)  # evaluations to 10k
    saved = []
    monkeypatch.setattr(Figure, "savefig", lambda figure, *a, **k: saved.append(figure))
    report.plot_curves(report.load_runs(tmp_path / "runs"), tmp_path)
    lines = {line.get_label(): line for line in saved[0].axes[0].get_lines()}
    assert lines["MBPO, published (Hopper-v2)"].get_xdata().tolist() == [6000, 10000]  # to 10.5k
    assert lines["Spinning Up SAC, published (Hopper-v3)"].get_xdata().tolist() == []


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


def test_report_writes_holds_and_rejects_a_bad_hold(tmp_path, capsys, make_run):
    synthetic_sweep(make_run, tmp_path / "runs")
    assert report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    assert "runs with a verdict hold" in (tmp_path / "out" / "holds.md").read_text()
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "bad"), "--hold", "1.5"])
    assert exit_info.value.code == 2 and "--hold 1.5" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "bad"), "--rise", "0.5"])
    assert exit_info.value.code == 2 and "--rise 0.5" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_keep_runs_copies_the_small_files_and_rebuilds_the_same_table(tmp_path, make_run):
    synthetic_sweep(make_run, tmp_path / "runs")
    run = tmp_path / "runs" / "dmc_walker_walk" / "gru" / "s0"
    (run / "done.json").write_text('{"step": 200}')
    (run / "checkpoint.pt").write_bytes(b"large")
    (run / "final_eval.json").write_text('{"step": 200, "returns": [1.0]}')
    assert report.main([str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--step", "200",
                        "--keep-runs"]) == 0
    kept = tmp_path / "out" / "runs" / "dmc_walker_walk" / "gru" / "s0"
    assert sorted(p.name for p in kept.iterdir()) == ["config.yaml", "done.json", "final_eval.json",
                                                        "metrics.jsonl.gz"]
    assert len(list((tmp_path / "out" / "runs").rglob("config.yaml"))) == 6
    again = report.summarise(report.load_runs(tmp_path / "out" / "runs"), 200)
    assert again == report.summarise(report.load_runs(tmp_path / "runs"), 200)
