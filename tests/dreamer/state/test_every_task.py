"""Every Gymnasium task of `GYM_TASKS` trains at the debug preset, model-free and with the
NODA simulator under the branched schedule (imagined transitions stopped by the task's own
termination rule), and its run writes evaluations."""
import math

import pytest

from dreamer import config as configuration
from dreamer.common.logger import read_metrics
from dreamer.state.trainer import StateTrainer
from envs.gym import GYM_TASKS


@pytest.mark.parametrize("task", sorted(GYM_TASKS))
def test_every_task_trains_at_the_debug_preset(tmp_path, task):
    for variant, extra in (("sac", {}), ("noda_sac", {"sim_schedule": "branched",
                                                      "sim_every": 50, "sim_branches": 16,
                                                      "sim_rollout": 2})):
        config = configuration.compose(["defaults", "debug"], variant,
                                       {"task": task, "steps": 200, **extra})
        trainer = StateTrainer(config, tmp_path / variant)
        trainer.run()
        rows = read_metrics(tmp_path / variant / "metrics.jsonl")
        evals = [r["eval_return"] for r in rows if "eval_return" in r]
        assert evals and all(math.isfinite(v) for v in evals), (task, variant)
        assert trainer.counters["updates"] > 0
        if variant == "noda_sac":  # SAC trained on imagined transitions of this task
            assert max(r.get("imagined_share", 0.0) for r in rows) > 0.5, task
