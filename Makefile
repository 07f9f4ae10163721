# NODA-Dreamer. `make install` builds .venv with pinned packages; the other targets use it.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl

.PHONY: install train test bench bench-full tensorboard smoke-sweep smoke-study device-bundle device-check clean

install: $(VENV)/.installed

$(VENV)/.installed: requirements.txt constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt -c constraints.txt
	@ldconfig -p | grep -q libEGL || echo "warning: libEGL not found; install libegl1 libegl-mesa0 (or use MUJOCO_GL=osmesa)"
	touch $@

# The `cpu` preset on walker_walk: 25k env steps, 2,100 updates; about 25 min at fp32 on the
# project's 2-core AMD EPYC (~0.7 s per update). `precision: auto` picks bf16 where the CPU
# has fast bf16 (docs/performance.md).
train: install
	$(PY) train.py --configs defaults cpu --variant gru --seed 0 \
		--logdir runs/cpu_walker_walk_gru_s0

test: install
	$(PY) -m pytest -q

# The headline rows (docs/performance.md); `make bench-full` adds every solver variant,
# the other pixel variants at DreamerV1's sizes and more rounds.
bench: install
	$(PY) bench/bench.py --headline
	OMP_NUM_THREADS=1 $(PY) bench/bench_state.py --headline --rounds 3 --steps 300 --warmup 1500

bench-full: install
	$(PY) bench/bench.py
	OMP_NUM_THREADS=1 $(PY) bench/bench_state.py

# Table-1 protocol in miniature: debug preset, 2 variants x 2 seeds, then the report.
smoke-sweep: install
	$(PY) -m dreamer.experiments.sweep --tasks dmc_cartpole_balance --variants gru ode --seeds 0 1 \
		--steps 600 --configs defaults debug --root runs/smoke_sweep --jobs 2
	$(PY) -m dreamer.experiments.report runs/smoke_sweep --out results/smoke_sweep

# World-model study in miniature: 3 cells x 2 data sizes x 2 seeds, tiny networks.
smoke-study: install
	$(PY) -m dreamer.studies.wmstudy --task dmc_pendulum_swingup --cells gru ode ode_hamiltonian \
		--train-episodes 2 4 --test-episodes 2 --seeds 0 1 --updates 30 \
		--configs defaults debug --out results/smoke_study

# GPU: build device_bundle/ here (wheels + trimmed dm_control, <= 64 MiB), carry it with the
# checkout to a CUDA machine and run `bash bench/device_check.sh` there (docs/gpu.md).
device-bundle: install
	$(PY) bench/device_bundle.py

device-check:
	bash bench/device_check.sh

tensorboard: install
	$(PY) -m tensorboard.main --logdir runs --host localhost --port 6006

clean:
	rm -rf $(VENV) bench/results.json bench/results_state.json
