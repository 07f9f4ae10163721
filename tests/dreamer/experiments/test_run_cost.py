import gzip
import json

import pytest

from dreamer import config as configuration
from dreamer.experiments import run_cost


def write_run(root, variant, rows, threads=2, zipped=False, blocks=()):
    logdir = root / "gym_hopper" / variant / "s0"
    logdir.mkdir(parents=True)
    config = configuration.compose(["defaults", "debug", *blocks], variant,
                                   {"task": "gym_hopper", "seed": 0, "mf_threads": threads})
    configuration.save(config, logdir / "config.yaml")
    text = "".join(json.dumps(r) + "\n" for r in rows)
    if zipped:
        (logdir / "metrics.jsonl.gz").write_bytes(gzip.compress(text.encode()))
    else:
        (logdir / "metrics.jsonl").write_text(text)
    return logdir


def test_hours_sum_each_interval_over_its_rate_and_nfe_is_summarised(tmp_path):
    rows = [{"step": 1000, "fps": 10.0, "ode_nfe": 14.0},
            {"step": 2000, "eval_return": 5.0},  # no fps: not a cost row
            {"step": 3000, "fps": 5.0, "ode_nfe": 20.0},
            {"step": 4000, "fps": 2.0, "ode_nfe": 26.0}]
    cost = run_cost.run_cost(write_run(tmp_path, "noda_sac", rows, zipped=True))
    # 1000 / 10 + 2000 / 5 + 1000 / 2 = 1000 s
    assert cost.hours == pytest.approx(1000 / 3600)
    assert cost.core_hours == pytest.approx(2 * 1000 / 3600)
    assert cost.steps == 4000
    assert cost.nfe == (14.0, 20.0, 26.0, 26.0)


def test_table_has_a_row_per_run_and_dashes_without_an_ode(tmp_path):
    write_run(tmp_path / "a", "sac", [{"step": 1000, "fps": 100.0}])
    write_run(tmp_path / "b", "noda_sac", [{"step": 1000, "fps": 10.0, "ode_nfe": 30.0}],
              blocks=["mixed"])
    out = tmp_path / "cost.md"
    assert run_cost.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 4
    sac = next(line for line in lines if "| sac |" in line)
    noda = next(line for line in lines if "| noda_sac |" in line)
    assert "| sac | - | 0 | 1,000 |" in sac and sac.endswith("- | - | - | - |")
    assert "| noda_sac | mixed | 0 |" in noda and noda.endswith("30.0 | 30.0 | 30.0 | 30.0 |")


def test_a_root_without_runs_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="no run"):
        run_cost.main([str(tmp_path)])
