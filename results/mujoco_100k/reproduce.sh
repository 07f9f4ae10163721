#!/usr/bin/env bash
# Rebuilds results/mujoco_100k/{table.md,table.csv,holds.md,curves.png} and aggregate/ from the
# kept runs (config, gzipped metrics, final_eval.json) in results/mujoco_100k/runs (no training).
# Run from anywhere: bash results/mujoco_100k/reproduce.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-.venv/bin/python}
OUT=results/mujoco_100k
"$PY" -m dreamer.experiments.report $OUT/runs --out $OUT --step 100000 > /dev/null
"$PY" -m dreamer.experiments.aggregate $OUT/runs --out $OUT/aggregate --step 100000 --reps 2000 --seed 0 > /dev/null
