# Everything runs in a project virtual environment, .venv, that `make setup` creates. The learning core is JAX
# (CPU wheel from the registry), so the install pulls no CUDA packages (BENCHMARKS.md: install size).
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: setup demo test test-slow mutate bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# the main job at a small default scale: train RAP with 3 adversaries on Hopper for 200k steps (31 s on one core
# of a 2-core Xeon, 25 Dec) and export its policies. A second `make demo` finds the finished run, says so and leaves it
# as it is: `rap train --resume` of a finished run trains and rewrites nothing (it exports again only a policy
# file that is missing; tests/test_train.py, tests/test_rough_edges.py). Delete $(DEMO_DIR) to train it anew.
DEMO_DIR ?= runs/demo-hopper-rap3
demo: setup
	if [ -d $(DEMO_DIR) ]; then $(VENV)/bin/rap train --resume $(DEMO_DIR); \
	else $(VENV)/bin/rap train --env hopper --num-adversaries 3 --total-steps 200000 --seed 0 --out $(DEMO_DIR); fi
	@echo
	@echo "The run is in $(DEMO_DIR) (agent.onnx, adversary_*.onnx, metrics.csv). Next, in this folder:"
	@echo "  source $(VENV)/bin/activate"
	@echo "  rap eval $(DEMO_DIR) --suite all                  # nominal, 11x11 grid, holdouts, its adversaries"
	@echo "  rap render $(DEMO_DIR) --out demo.gif             # watch it (add --adversary 0 to see one push)"

# the fast tier (pyproject.toml's addopts deselect the tests marked slow), one worker per core; test-slow runs
# those: a real Ray cluster, kill-and-resume, and anything above about 5 s (wall times in BENCHMARKS.md)
test: setup
	$(PY) -m pytest -n auto

test-slow: setup
	$(PY) -m pytest -m slow

# mutation testing (docs/MUTATION.md), not part of `make test`: cosmic-ray mutates each core module of
# tests/mutation_map.toml in copies of the working tree under build/mutation/ and runs only that module's tests for
# each mutant; `make mutate MODULE=src/rap/ppo/gae.py` (a module or a folder of the map), MUTATE_JOBS=N at once
MODULE      ?=
MUTATE_JOBS ?= 0
mutate: setup
	$(PY) tools/mutate.py $(addprefix --module ,$(MODULE)) --jobs $(MUTATE_JOBS)

bench: setup
	$(PY) benchmarks/sim_throughput.py

clean:
	rm -rf $(VENV) build src/*.egg-info
