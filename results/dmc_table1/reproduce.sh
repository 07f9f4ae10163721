#!/usr/bin/env bash
# Rebuilds results/dmc_table1/{table.md,table.csv,holds.md,curves.png} from the kept runs'
# metrics in results/dmc_table1/runs (no training). Run from anywhere: bash results/dmc_table1/reproduce.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-.venv/bin/python}
"$PY" -m dreamer.experiments.report results/dmc_table1/runs --out results/dmc_table1 --step 100000
