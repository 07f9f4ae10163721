import json
import pathlib

import numpy as np
import pytest
import torch

from dreamer import checkpoint
from dreamer import config as configuration
from dreamer.agent import Dreamer
from dreamer.reevaluate import logged_evaluations, main, play, rule_steps, table


def _run(tmp_path: pathlib.Path, returns: list[float], kept: list[int]) -> pathlib.Path:
    """A run folder (debug: cartpole balance) with evaluations every 100 env steps at
    `returns` (std 5) and checkpoints kept at the steps `kept`."""
    config = configuration.compose(["defaults", "debug"], "gru", {})
    torch.manual_seed(0)
    agent = Dreamer(config, 1, torch.device("cpu"))
    tmp_path.mkdir(parents=True, exist_ok=True)
    configuration.save(config, tmp_path / "config.yaml")
    rows = [{"step": 100 * (i + 1), "eval_return": r, "eval_return_std": 5.0}
            for i, r in enumerate(returns)]
    rows.insert(1, {"step": 150, "train_return": 1.0})  # other rows are skipped
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "checkpoints").mkdir(parents=True, exist_ok=True)
    for at in kept:
        checkpoint.save(checkpoint.run_checkpoint(tmp_path, at), {"agent": agent.training_state()})
    return tmp_path


def test_the_rule_steps_are_the_best_and_the_last_three(tmp_path):
    run = _run(tmp_path, [10, 90, 40, 50, 60, 30], [])
    logged = logged_evaluations(run)
    assert sorted(logged) == [100, 200, 300, 400, 500, 600] and logged[200] == (90.0, 5.0)
    assert rule_steps(logged, 600) == (200, [400, 500, 600])
    assert rule_steps(logged, 450) == (200, [200, 300, 400])  # only evaluations up to the step
    with pytest.raises(ValueError, match="needs 3 evaluations up to step 250"):
        rule_steps(logged, 250)


def test_the_table_gives_both_ratios():
    logged = {100: (100.0, 5.0), 200: (60.0, 5.0), 300: (60.0, 5.0), 400: (60.0, 5.0)}
    new = {100: np.array([70.0, 90.0]), 200: np.array([60.0, 60.0]),
           300: np.array([50.0, 70.0]), 400: np.array([60.0, 60.0])}
    text = table(pathlib.Path("r"), logged, 100, [200, 300, 400], new, 10)
    assert "| 100 | best | 100.0 ± 5.0 | 80.0 ± 10.0 | 10.0 |" in text
    assert "| 300 | last three | 60.0 ± 5.0 | 60.0 ± 10.0 | 10.0 |" in text
    assert ("0.60 from the run's evaluations; from the new ones 0.75 against the run's best "
            "checkpoint and 0.75 against the highest of these (100).") in text
    new[300] = np.array([90.0, 110.0])  # a last-three checkpoint above the best one, anew
    text = table(pathlib.Path("r"), logged, 100, [200, 300, 400], new, 10)
    assert "0.92 against the run's best checkpoint and 0.73 against the highest of these (300)." in text


def test_play_is_the_evaluation_rule_and_repeats_itself(tmp_path):
    run = _run(tmp_path, [10, 20, 30], [300])
    first, again = play(run, 300, episodes=2), play(run, 300, episodes=2)
    assert first.shape == (2,) and np.all(first >= 0)
    np.testing.assert_array_equal(first, again)  # seeded: the same episodes each time


def test_main_writes_the_table_and_refuses_bad_input_before_writing(tmp_path, capsys):
    run = _run(tmp_path / "run", [10, 20, 15, 12], [200, 400])
    out = tmp_path / "out" / "t.md"
    for argv, message in ([["--episodes", "1"], "--episodes 1"],
                          [["--at", "300"], "no kept checkpoint at 300"],
                          [["--step", "250"], "needs 3 evaluations up to step 250"],
                          [[], "no kept checkpoint at 300"]):  # the rule's steps: 200, 200-400
        with pytest.raises(SystemExit) as exit_info:
            main([str(run), "--out", str(out), *argv])
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
        assert not out.exists()
    assert main([str(run), "--at", "200", "400", "--episodes", "2", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| 200 | best, last three | 20.0 ± 5.0 |" in text and "| 400 | last three |" in text
    assert "Ratio" not in text  # the last three are not all re-evaluated
