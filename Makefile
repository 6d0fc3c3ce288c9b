# Two commands: `make demo` runs the main job, `make test` runs the tests.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench sample-logs clean kernels native mutation

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The planner kernels compiled ahead of time (numba.pycc, needs a C compiler): a process then
# starts without loading numba (~0.5 s). Without a compiler numba compiles them at run time.
KERNEL_SRC := $(addprefix sanav_replay/planning/,kernels.py grid.py astar.py shape_aware.py anyangle.py)
KERNELS := $(VENV)/.kernels

$(KERNELS): $(STAMP) $(KERNEL_SRC)
	$(BIN)/python -m sanav_replay.planning.kernels || echo "make: going on; numba compiles the planner kernels at run time"
	touch $(KERNELS)

# The JPEG rectangle decoder (C against the system's libjpeg-turbo, needs libjpeg-dev): a
# replay then decodes only the parts of a frame the tracker reads. Without it, whole frames.
JPEG := $(VENV)/.jpeg

$(JPEG): $(STAMP) sanav_replay/vision/jpeg_region.c
	$(BIN)/python -m sanav_replay.vision.jpeg || echo "make: going on; frames are decoded whole by OpenCV"
	touch $(JPEG)

NATIVE := $(KERNELS) $(JPEG)

# Bytecode of our own modules, written once: an editable install writes none, and where
# PYTHONDONTWRITEBYTECODE is set (many container images do) every process would compile
# them again (~0.1 s more to a replay's first frame; see benchmarks/bench_replay.py). Python
# never runs a .pyc older than its source.
PY_SRC := $(shell find sanav_replay recorder analysis -name '*.py')
BYTECODE := $(VENV)/.bytecode

$(BYTECODE): $(STAMP) $(PY_SRC)
	$(BIN)/python -m compileall -q sanav_replay recorder analysis
	touch $(BYTECODE)

BUILT := $(NATIVE) $(BYTECODE)

kernels: $(KERNELS)

native: $(NATIVE)

demo: $(BUILT)
	$(BIN)/sanav demo --out out/demo

# The timing-sensitive tests (paced 30 fps recording, signals, servo watchdogs, camera stalls)
# run serially after the parallel suite, so the other worker's load cannot fail them.
test: $(BUILT)
	$(BIN)/python -m pytest -q -n 2 -m "not slow and not realtime"
	$(BIN)/python -m pytest -q -p no:xdist -m "realtime and not slow"

# Mutation testing of the chapter's rules and the published numbers (docs/mutation.md): tens of
# minutes on a loaded machine, so not part of `make test` or CI. `make mutation ARGS=reader`
# runs one target; ARGS=--list lists the mutants.
mutation: $(BUILT)
	nice $(BIN)/python scripts/mutation.py $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check sanav_replay recorder analysis tests benchmarks
	$(BIN)/mypy sanav_replay recorder analysis

bench: $(BUILT)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m benchmarks.run_all

sample-logs: $(NATIVE)
	$(BIN)/python scripts/make_sample_logs.py

clean:
	rm -rf $(VENV) out .pytest_cache
