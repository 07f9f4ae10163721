import json

import numpy as np
from PIL import Image

from dreamer import config as configuration
from dreamer import report


def make_run(root, task, variant, seed, returns, eval_every=100):
    logdir = root / task / variant / f"s{seed}"
    logdir.mkdir(parents=True)
    config = configuration.compose(["defaults", "debug"], variant,
                                   {"task": task, "seed": seed, "eval_every": eval_every})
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


def test_paper_reference_values_are_kept_as_data():
    values = report.paper_values()
    assert values[("dmc_walker_walk", "ode")] == (764.9, 146.9)
    assert values[("dmc_hopper_stand", "gru")] == (198.0, 254.3)
    assert len(values) == 12
