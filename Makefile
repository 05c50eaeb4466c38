# The two commands of the README: `make run` and `make test`. Both set up first.
SHELL := /bin/bash
ENV := source launch_scripts/env.sh &&

.PHONY: setup run demo test lint bench relock

setup:
	@launch_scripts/setup.sh

run: setup
	@$(ENV) python launch_scripts/experiment.py --profile quick

demo: setup
	@$(ENV) python launch_scripts/injector_demo.py

lint: setup
	@$(ENV) ruff check . && ruff format --check .

# Test files run in TEST_WORKERS processes side by side (pytest-xdist, a file's tests in one
# of them, so module fixtures run once); 0: all in pytest's own process, one after another.
TEST_WORKERS ?= 2
test: setup lint
	@$(ENV) python -m pytest -n $(TEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

# Every benchmark with a target, 3 runs each, one table (docs/results/bench.md); exit 1 on a
# miss. BENCH_ARGS="--quick", "--only sim_rate", "--repeat 5", "--smoke" (plumbing only,
# no table written).
bench: setup
	@$(ENV) python benchmarks/run_all.py $(BENCH_ARGS)

relock:
	@launch_scripts/setup.sh --relock
