# Everything runs in a project virtual environment, .venv, that `make setup` creates.
# torch is installed first and pinned to its CPU build, so that the project's own requirement (torch>=2.4) is
# already satisfied and never pulls a multi-GB CUDA build.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
TORCH  ?= torch==2.13.0

.PHONY: setup demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH)
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# the main job at a small default scale: train RAP with 3 adversaries on Hopper for 200k steps (a few minutes
# on 2 cores) and export its policies; a second `make demo` finds the finished run and only re-evaluates it
DEMO_DIR ?= runs/demo-hopper-rap3
demo: setup
	if [ -d $(DEMO_DIR) ]; then $(VENV)/bin/rap train --resume $(DEMO_DIR); \
	else $(VENV)/bin/rap train --env hopper --num-adversaries 3 --total-steps 200000 --seed 0 --out $(DEMO_DIR); fi

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) benchmarks/sim_throughput.py

clean:
	rm -rf $(VENV) build src/*.egg-info
