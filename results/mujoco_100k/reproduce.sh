#!/usr/bin/env bash
# Rebuilds results/mujoco_100k/{table.md,table.csv,holds.md,curves.png}, aggregate/ (Hopper),
# aggregate_half_cheetah/ and pilot/ from the kept runs (config, gzipped metrics,
# final_eval.json) in results/mujoco_100k/runs and pilot/runs (no training).
# Run from anywhere: bash results/mujoco_100k/reproduce.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-.venv/bin/python}
OUT=results/mujoco_100k
"$PY" -m dreamer.experiments.report $OUT/runs --out $OUT --step 100000 > /dev/null
"$PY" -m dreamer.experiments.aggregate $OUT/runs --out $OUT/aggregate --step 100000 \
    --tasks gym_hopper --reps 2000 --seed 0 --pairs sac_b256:sac > /dev/null
"$PY" -m dreamer.experiments.aggregate $OUT/runs --out $OUT/aggregate_half_cheetah \
    --step 100000 --tasks gym_half_cheetah --reps 2000 --seed 0 --pairs sac_b256:sac > /dev/null
for schedule in mixed branched; do  # one report each: both runs are noda_sac seed 0
    "$PY" -m dreamer.experiments.report $OUT/pilot/runs/gym_hopper/noda_sac_$schedule \
        --out $OUT/pilot/$schedule --step 28000 > /dev/null
done
"$PY" -m dreamer.experiments.run_cost $OUT/runs $OUT/pilot/runs --out $OUT/cost.md > /dev/null
