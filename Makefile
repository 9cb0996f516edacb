# One local command = CI: `.ci/run` calls `make test`.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-slow bench bench-hard lint clean

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "need $(PY) on PATH (or make PY=python3)"; exit 2; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,dev]"
	touch $(STAMP)

install: $(STAMP)  ## .venv with gcss installed (.venv/bin/gcss)

demo: $(STAMP)  ## run the bolt-pulling example; outputs in out/bolt-pulling
	$(BIN)/gcss optimize tasks/bolt_pulling.yaml -o out/bolt-pulling
	@echo "outputs: out/bolt-pulling (open the recording with: $(BIN)/rerun out/bolt-pulling/recording.rrd)"

test: $(STAMP)  ## run the test suite but its slow end-to-end tier, on every core (pytest-xdist; tests sharing a module fixture on one worker)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest tests -n auto --dist loadgroup -m "not slow"

test-slow: $(STAMP)  ## the slow tier: end-to-end runs of hard tasks, studies and controller reruns (CI runs it after make test)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest tests -n auto --dist loadgroup -m slow

bench: $(STAMP)  ## benchmark the solvers and memory (prints tables; see README)
	$(BIN)/python bench/bench.py
	$(BIN)/python bench/memory.py

bench-hard: $(STAMP)  ## random hard tasks: the global strategy against greedy and the per-waypoint bound (several minutes)
	$(BIN)/python bench/hard_tasks.py --count 20 --seed 1

lint: $(STAMP)  ## ruff (its default rules and the docstring rules) on the code, tests and scripts; mypy strict on the whole package; the import layers
	$(BIN)/ruff check gcss_cli tests bench $(wildcard scripts)
	$(BIN)/mypy
	$(BIN)/lint-imports

clean:
	rm -rf $(VENV) out build *.egg-info
