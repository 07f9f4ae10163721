#!/usr/bin/env bash
# Rebuilds results.csv, tables.md and the PNGs of results/time_aware from the saved study rows
# (rows/*.json) through the study's --report-only mode: nothing is trained.
#   bash results/time_aware/reproduce.sh           # rebuild the report from the rows
#   bash results/time_aware/reproduce.sh --train   # rerun the study (rows already saved with
#                                                  # these settings are kept), then the report
# The study ran as one process per task, 1 torch thread each, niced: the machine's two cores
# were shared with two long training runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-.venv/bin/python}
OUT=results/time_aware
if [[ "${1:-}" == "--train" ]]; then
  SIZES="--configs defaults cpu --precision 32 --batch_size 8 --batch_length 24 --cnn_depth 8
         --deter 64 --stoch 16 --hidden 64 --units 100 --ode_hidden 64"
  for task in dmc_cartpole_swingup dmc_pendulum_swingup; do
    # shellcheck disable=SC2086
    OMP_NUM_THREADS=1 nice -n 10 "$PY" -m dreamer.studies.wmtime --task $task \
      --updates 500 --pretrain 1500 --episodes 10 --test-episodes 5 --windows 32 --seeds 0 1 2 --threads 1 \
      --device cpu --cache data/wm_cache --models data/wmtime_models --out $OUT $SIZES \
      > $OUT/log_$task.txt 2>&1 &
  done
  wait
fi
"$PY" -m dreamer.studies.wmtime --report-only --out $OUT > /dev/null
# agents/: the cartpole_balance attempt's table and curves from its kept metrics
"$PY" -m dreamer.experiments.report $OUT/agents/runs --out $OUT/agents --step 20000 > /dev/null
