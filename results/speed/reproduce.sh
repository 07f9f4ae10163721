#!/usr/bin/env bash
# results/speed holds measurements (bench/bench_state.py records); a bench measures the machine
# it runs on, so nothing here can be rebuilt. This checks instead that each kept record is
# consistent: every contender's env_steps_per_s is the median of its per-round rates (to the
# record's 0.1 rounding). It writes nothing; exit 1 names a record that fails.
# Run from anywhere: bash results/speed/reproduce.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-.venv/bin/python}
"$PY" - results/speed/state_bench_history/*.json results/speed/bench_2026-12-21/results_state.json <<'PYTHON'
import json
import statistics
import sys

bad = 0
for path in sys.argv[1:]:
    record = json.load(open(path))
    for name, rate in record["env_steps_per_s"].items():
        median = statistics.median(record["per_round"][name])
        if abs(median - rate) > 0.051:
            print(f"{path}: {name} {rate} is not the median of its rounds ({median:.2f})")
            bad += 1
    print(f"{path}: {len(record['env_steps_per_s'])} contenders, {record['rounds']} rounds: "
          + ("consistent" if not bad else "see above"))
sys.exit(1 if bad else 0)
PYTHON
