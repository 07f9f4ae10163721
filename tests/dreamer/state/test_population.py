"""Seed populations: several seeds of a state variant in one process, in lockstep."""
import subprocess
import sys
import pathlib

import numpy as np
import pytest
import torch
from scipy import stats

from dreamer import config as configuration
from dreamer.common.logger import read_metrics
from dreamer.state.population import batched_update
from dreamer.state.trainer import PopulationTrainer, StateTrainer

ROOT = pathlib.Path(__file__).resolve().parents[3]


def config(variant="sac", **overrides):
    return configuration.compose(["defaults", "debug"], variant,
                                 {"task": "gym_hopper", **overrides})


def params(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


def train(*args):
    return subprocess.run([sys.executable, "train.py", *args], cwd=ROOT, capture_output=True,
                          text=True)


def test_a_population_of_one_is_the_single_run_to_the_bit(tmp_path):
    common = ["--configs", "defaults", "debug", "--task", "gym_hopper", "--variant", "noda_sac",
              "--steps", "300"]
    single = train(*common, "--seed", "3", "--logdir", str(tmp_path / "single"))
    population = train(*common, "--seeds", "3", "--logdir", str(tmp_path / "pop" / "s{seed}"))
    assert single.returncode == 0 and population.returncode == 0, population.stderr
    drop = ("fps",)
    rows = [[{k: v for k, v in r.items() if k not in drop} for r in read_metrics(d / "metrics.jsonl")]
            for d in (tmp_path / "single", tmp_path / "pop" / "s3")]
    assert rows[0] == rows[1] and len(rows[0]) > 3
    assert (tmp_path / "single" / "config.yaml").read_text() == \
        (tmp_path / "pop" / "s3" / "config.yaml").read_text()
    saved = [torch.load(d / "checkpoint.pt", weights_only=True)
             for d in (tmp_path / "single", tmp_path / "pop" / "s3")]
    for name in ("actor", "critics"):
        for key, value in saved[0]["agent"][name].items():
            assert torch.equal(value, saved[1]["agent"][name][key])


@pytest.mark.parametrize("variant", ["sac", "td3", "ae_sac", "noda_sac"])
def test_each_member_writes_what_a_separate_run_writes(tmp_path, variant):
    seeds = (0, 1, 2)
    trainer = PopulationTrainer([config(variant, seed=s, steps=250) for s in seeds],
                                [tmp_path / f"s{s}" for s in seeds])
    trainer.run()
    separate = StateTrainer(config(variant, seed=1, steps=250), tmp_path / "alone")
    separate.run()
    for seed, member in zip(seeds, trainer.members):
        folder = tmp_path / f"s{seed}"
        assert sorted(p.name for p in folder.iterdir() if not p.name.startswith("events")) == \
            sorted(p.name for p in (tmp_path / "alone").iterdir() if not p.name.startswith("events"))
        assert member.step == 250 and member.counters["updates"] == separate.counters["updates"]
        evals = [r["step"] for r in read_metrics(folder / "metrics.jsonl") if "eval_return" in r]
        assert evals == [200, 250]
    # the members differ (their own seeds) ...
    assert not torch.equal(params(trainer.members[0].agent.actor),
                           params(trainer.members[1].agent.actor))
    # ... and member 1 started as the separate run of seed 1 did: the same replay
    assert torch.equal(trainer.members[1].replay.data["obs"][:100],
                       separate.replay.data["obs"][:100])


def test_the_batched_update_is_each_agents_own_update_without_noise(tmp_path):
    """TD3 without target noise is deterministic: a batched update of two agents equals each
    agent's own update on its own batch (up to the order of float sums)."""
    settings = dict(td3_target_noise=0.0, steps=100, td3_policy_delay=1)
    pop = PopulationTrainer([config("td3", seed=s, **settings) for s in (0, 1)],
                            [tmp_path / "p0", tmp_path / "p1"])
    alone = [StateTrainer(config("td3", seed=s, **settings), tmp_path / f"a{s}") for s in (0, 1)]
    batches = [{k: torch.randn(8, *shape) for k, shape in
                (("obs", (11,)), ("action", (3,)), ("reward", ()), ("next_obs", (11,)),
                 ("done", ()))} for _ in range(2)]
    for _ in range(3):
        together = batched_update(pop.members, batches)
        own = [a.agent.update(b) for a, b in zip(alone, batches)]
    for member, single, mine, theirs in zip(pop.members, alone, together, own):
        torch.testing.assert_close(params(member.agent.actor), params(single.agent.actor),
                                   rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(params(member.agent.critics), params(single.agent.critics),
                                   rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(mine["critic_loss"], theirs["critic_loss"], rtol=1e-4, atol=1e-5)


def test_members_return_what_separate_runs_return_in_distribution(tmp_path):
    """Statistically, not bitwise, equal: on a short Pendulum run the members' evaluation
    returns and those of separate runs of the same seeds come from one distribution."""
    seeds = range(4)
    settings = dict(task="gym_pendulum", steps=600, mf_eval_every=200, mf_eval_episodes=2)
    pop = PopulationTrainer([config("sac", seed=s, **settings) for s in seeds],
                            [tmp_path / f"p{s}" for s in seeds])
    pop.run()
    for s in seeds:
        StateTrainer(config("sac", seed=s, **settings), tmp_path / f"a{s}").run()
    returns = {kind: [r["eval_return"] for s in seeds
                      for r in read_metrics(tmp_path / f"{kind}{s}" / "metrics.jsonl")
                      if "eval_return" in r] for kind in ("p", "a")}
    assert len(returns["p"]) == len(returns["a"]) == 12
    assert stats.mannwhitneyu(returns["p"], returns["a"]).pvalue > 0.01
    assert not np.array_equal(returns["p"], returns["a"])  # not the same runs bitwise


class Killed(Exception):
    pass


def test_a_killed_population_resumes_each_member_from_its_own_checkpoint(tmp_path):
    settings = dict(steps=400, checkpoint_every=100)
    dirs = [tmp_path / f"s{s}" for s in (0, 1)]
    first = PopulationTrainer([config("sac", seed=s, **settings) for s in (0, 1)], dirs)
    step = first.members[1].env_step

    def env_step():
        if first.members[1].step == 330:
            raise Killed
        step()
    first.members[1].env_step = env_step
    with pytest.raises(Killed):
        first.run()
    again = PopulationTrainer([config("sac", seed=s, **settings) for s in (0, 1)], dirs)
    assert again.resumed_from is not None
    again.run()
    for d in dirs:
        evals = [r["step"] for r in read_metrics(d / "metrics.jsonl") if "eval_return" in r]
        assert evals == [200, 400] and (d / "done.json").exists()


def test_population_members_must_differ_only_in_the_seed(tmp_path):
    with pytest.raises(ValueError, match="mf_lr"):
        PopulationTrainer([config("sac", seed=0), config("sac", seed=1, mf_lr=0.01)],
                          [tmp_path / "a", tmp_path / "b"])


def test_train_py_refuses_a_population_template_without_seed(tmp_path):
    result = train("--configs", "defaults", "debug", "--variant", "sac", "--seeds", "0", "1",
                   "--logdir", str(tmp_path / "same"))
    assert result.returncode == 2 and "{seed}" in result.stderr
    assert not (tmp_path / "same").exists()


def test_precision_auto_is_resolved_and_recorded_for_the_cpu(tmp_path, monkeypatch):
    from models import kernels
    monkeypatch.setattr(kernels, "CPU_BF16", False)  # an AVX2-only CPU: auto is fp32
    trainer = PopulationTrainer([config(seed=s, steps=50, precision="auto") for s in (0, 1)],
                                [tmp_path / f"s{s}" for s in (0, 1)])
    assert [m.config.precision for m in trainer.members] == ["32", "32"]
    assert "precision: '32'" in (tmp_path / "s0" / "config.yaml").read_text()


def test_a_single_run_records_the_fp32_it_trains_in(tmp_path, capsys):
    run = StateTrainer(config(steps=50, precision="bf16"), tmp_path / "single")
    assert run.config.precision == "32"
    assert "precision: '32'" in (tmp_path / "single" / "config.yaml").read_text()
    assert "this single run trains in fp32" in capsys.readouterr().err
