"""bench/sb3_compare.py: SB3's SAC and TD3 at our variants' settings, in the report's layout."""
import json
import pathlib
import sys

import pytest

pytest.importorskip("stable_baselines3")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bench"))
import sb3_compare  # noqa: E402

from dreamer import config as configuration  # noqa: E402


@pytest.mark.parametrize("algo", sb3_compare.ALGOS)
def test_run_writes_the_report_layout(tmp_path: pathlib.Path, algo: str) -> None:
    logdir = tmp_path / "gym_hopper" / f"sb3_{algo}" / "s0"
    sb3_compare.run("gym_hopper", 0, 200, logdir, eval_every=100, eval_episodes=1, algo=algo)
    rows = [json.loads(line) for line in (logdir / "metrics.jsonl").read_text().splitlines()]
    assert [row["step"] for row in rows] == [100, 200]
    assert all({"eval_return", "eval_return_std", "fps"} <= set(row) for row in rows)
    assert configuration.load(logdir / "config.yaml")["variant"] == f"sb3_{algo}"
    assert json.loads((logdir / "done.json").read_text()) == {"step": 200}


def test_td3_takes_our_td3_settings() -> None:
    import gymnasium
    defaults = configuration.compose(["defaults"], "td3", {"task": "gym_hopper"})
    model = sb3_compare.make_model("td3", gymnasium.make("Hopper-v5"), defaults, 0)
    assert model.policy_delay == defaults.td3_policy_delay
    assert model.target_policy_noise == defaults.td3_target_noise
    assert model.target_noise_clip == defaults.td3_noise_clip
    assert model.action_noise._sigma.tolist() == [defaults.td3_act_noise] * 3
    assert model.batch_size == defaults.mf_batch_size
    assert model.policy.net_arch == [defaults.mf_hidden] * defaults.mf_layers


def test_bad_task_is_a_one_line_error(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_:
        sb3_compare.main(["--tasks", "gym_hoper"])
    assert exit_.value.code == 2
    assert "'gym_hoper'" in capsys.readouterr().err
