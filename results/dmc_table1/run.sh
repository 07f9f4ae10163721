#!/usr/bin/env bash
# The paper's pixel Table 1 at the cpu preset (fp32, 10 evaluation episodes every 5k,
# checkpoints kept): two copies of this script ran side by side, one core each, from a
# frozen checkout of the code (git worktree of 7b4a18c), sharing the runs through the sweep's run lock.
# The walker_walk seeds 0 and 1 of each cell are the dmc_100k runs (results/dmc_100k: the
# same settings), so walker_walk starts at seed 2. hopper_stand is skipped: DreamerV1's
# published score at ~105k is 3 +- 2 (unlearned), so at 100k it separates nothing.
set -e
cd "$(dirname "$0")/../.."
ROOT=${ROOT:-runs/table1_cpu}
S=".venv/bin/python -m dreamer.experiments.sweep --steps 100000 --configs defaults cpu --root $ROOT --jobs 1 --threads 1 --eval_episodes 10 --precision 32 --keep_checkpoints true"
$S --tasks dmc_walker_walk --variants gru ode --seeds 2
for seed in 0 1 2; do
  $S --tasks dmc_walker_run dmc_finger_spin --variants gru ode --seeds $seed
done
$S --tasks dmc_walker_walk --variants bird --seeds 0 1 2
# then: the 30-episode final evaluation of every run above, line by line as they were
# trained (a sweep trains any unfinished run of its lines before evaluating, so the lines must
# name only this set's runs). The walker_walk seeds 0 and 1 (the dmc_100k runs) kept no
# checkpoint: their score stays their last 10-episode evaluation.
$S --tasks dmc_walker_walk --variants gru ode --seeds 2 --final-eval 30
$S --tasks dmc_walker_run dmc_finger_spin --variants gru ode --seeds 0 1 2 --final-eval 30
$S --tasks dmc_walker_walk --variants bird --seeds 0 1 2 --final-eval 30
