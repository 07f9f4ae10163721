"""Acting at other intervals: a debug run's checkpoint played at repeats 1, 2 and 4."""
import csv

import pytest

from dreamer.config import compose
from dreamer.diagnostics import intervals
from dreamer.experiments.run_dir import load_agent, load_config
from dreamer.pixel.agent import Dreamer
from dreamer.pixel.trainer import Trainer


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    logdir = tmp_path_factory.mktemp("intervals") / "run"
    Trainer(compose(["defaults", "debug"], "ode", {"steps": 200}), logdir).run()
    return logdir


def test_each_repeat_acts_every_repeat_steps_over_its_interval(run, monkeypatch):
    seen, act = [], Dreamer.act
    def spy(self, image, state, explore, dt=None):
        seen.append((explore, dt))
        return act(self, image, state, explore, dt)
    monkeypatch.setattr(Dreamer, "act", spy)
    config = load_config(run)
    agent = load_agent(run, action_dim=1)
    for repeat, dt in ((1, 0.5), (2, None), (4, 2.0)):
        seen.clear()
        first = intervals.play_at(agent, config, repeat, 1, seed=7)
        assert len(seen) == config.time_limit // repeat  # the same physical duration
        assert set(seen) == {(False, dt)}  # the evaluation rule, the filter told dt
        assert intervals.play_at(agent, config, repeat, 1, seed=7) == pytest.approx(first)


def test_table_and_csv(run, tmp_path, capsys):
    out = tmp_path / "acting.md"
    assert intervals.main([str(run), "--repeats", "1", "2", "4", "--episodes", "2",
                           "--out", str(out)]) == 0
    text = out.read_text()
    assert text == capsys.readouterr().out
    assert len(text.strip().splitlines()) == 2 + 3
    with open(out.with_suffix(".csv")) as file:
        rows = list(csv.DictReader(file))
    assert [int(r["repeat"]) for r in rows] == [1, 2, 4]
    assert [float(r["dt"]) for r in rows] == [0.5, 1.0, 2.0]
    assert float(rows[1]["ratio_to_train_repeat"]) == 1.0
    assert all(int(r["episodes"]) == 2 for r in rows)


@pytest.mark.parametrize("args, message", [(["--repeats", "0", "2"], "each must be >= 1"),
                                           (["--episodes", "0"], "must be >= 1")])
def test_bad_arguments_exit_2(run, tmp_path, capsys, args, message):
    out = tmp_path / "t.md"
    with pytest.raises(SystemExit) as exit_:
        intervals.main([str(run), "--out", str(out), *args])
    assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()


def test_a_folder_that_is_not_a_run_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        intervals.main([str(tmp_path)])
    assert exit_.value.code == 2 and "not a run folder" in capsys.readouterr().err
