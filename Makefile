# NODA-Dreamer. `make install` builds .venv with pinned packages; the other targets use it.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl

.PHONY: install train test bench tensorboard clean

install: $(VENV)/.installed

$(VENV)/.installed: requirements.txt constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt -c constraints.txt
	@ldconfig -p | grep -q libEGL || echo "warning: libEGL not found; install libegl1 libegl-mesa0 (or use MUJOCO_GL=osmesa)"
	touch $@

# The embedded default: the `cpu` preset on cartpole-balance, about 15 minutes on 2 cores.
train: install
	$(PY) train.py --configs defaults cpu --variant gru --seed 0 \
		--logdir runs/cpu_cartpole_balance_gru_s0

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) bench/bench.py

tensorboard: install
	$(PY) -m tensorboard.main --logdir runs --host localhost --port 6006

clean:
	rm -rf $(VENV) bench/results.json
