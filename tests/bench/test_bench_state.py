"""bench/bench_state.py end to end at tiny sizes: every row it reports is made."""
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import bench_state  # noqa: E402


def test_the_state_bench_writes_every_row(tmp_path):
    run = tmp_path / "noda"
    subprocess.run([sys.executable, "train.py", "--configs", "defaults", "debug", "--variant",
                    "noda_sac", "--steps", "300", "--logdir", str(run)], cwd=ROOT, check=True,
                   capture_output=True)
    simulator = tmp_path / "sim.pt"
    assert bench_state.main(["--keep-simulator", str(run), "--simulator", str(simulator)]) == 0
    out = tmp_path / "state.json"
    assert bench_state.main(["--steps", "20", "--warmup", "150", "--update-after", "100",
                             "--rounds", "1", "--no-sb3", "--population", "2",
                             "--simulator", str(simulator), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    rates = result["env_steps_per_s"]
    for name in ("sac", "noda_sac", "sac_batch256", "noda_sac_torchode", "separate_2_fp32"):
        assert rates[name] > 0, name
    assert any(k.startswith("population_2_") for k in rates)
    assert result["population_over_separate"] > 0
    assert result["noda_sac_time_per_step_over_sac_batch256"] > 0
    nfe = result["saved_simulator_nfe"]
    assert nfe["trained_env_steps"] == 300
    assert nfe["trained"]["1e-07"] >= nfe["trained"]["1e-03"] > 0


def test_the_headline_times_only_its_rows(tmp_path):
    out = tmp_path / "state.json"
    assert bench_state.main(["--headline", "--steps", "20", "--warmup", "150",
                             "--update-after", "100", "--rounds", "1", "--no-sb3",
                             "--population", "2", "--simulator", "", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    rates = result["env_steps_per_s"]
    timed = {name for name in rates if not name.startswith(("population_", "separate_"))}
    assert timed == {name for name in bench_state.HEADLINE if not name.startswith("sb3_")}
    assert "separate_2_fp32" in rates and any(n.startswith("population_2_") for n in rates)
    assert "ae_sac" not in rates and "noda_sac_odeint" not in rates
    assert result["noda_sac_rk4_time_per_step_over_sac_batch256"] > 0
    assert "sac_over_sb3" not in result  # no SB3 row was timed
