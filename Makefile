# Two commands: `make demo` runs the main job, `make test` runs the tests.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench sample-logs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sanav demo --out out/demo

# The timing-sensitive tests (paced 30 fps recording, signals, servo watchdogs, camera stalls)
# run serially after the parallel suite, so the other worker's load cannot fail them.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 -m "not slow and not realtime"
	$(BIN)/python -m pytest -q -p no:xdist -m "realtime and not slow"

lint: $(STAMP)
	$(BIN)/ruff check sanav_replay recorder analysis tests benchmarks
	$(BIN)/mypy sanav_replay recorder analysis

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m benchmarks.run_all

sample-logs: $(STAMP)
	$(BIN)/python scripts/make_sample_logs.py

clean:
	rm -rf $(VENV) out .pytest_cache
