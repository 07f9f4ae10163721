#!/usr/bin/env bash
# Rebuilds results/ode_tolerance/cost.md and regularised/cost.md (each run's wall hours and its
# training NFE over the run) from the kept metrics (no training). tolerance.md and tolerance.csv
# need the runs' checkpoints, which are not committed (README.md gives the commands).
# Run from anywhere: bash results/ode_tolerance/reproduce.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-.venv/bin/python}
OUT=results/ode_tolerance
"$PY" -m dreamer.experiments.run_cost $OUT/runs --out $OUT/cost.md > /dev/null
"$PY" -m dreamer.experiments.run_cost $OUT/regularised/runs --out $OUT/regularised/cost.md > /dev/null
