# Quick start: `make demo` (set up + main job) and `make test` (set up + test suite).
# EXTRAS picks the optional dependencies: `test` by default; CI (.ci/run) sets
# EXTRAS=test,distributed so the Ray executor's tests run there (without ray they skip).
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
EXTRAS ?= test
# pytest-xdist workers for `make test` (the machine's 2 cores; whole files per worker, so a module's
# fixtures are built once); TEST_WORKERS=0 runs the suite in one process.
TEST_WORKERS ?= 2
comma := ,
STAMP := $(VENV)/.installed-$(subst $(comma),-,$(EXTRAS))

.PHONY: setup demo test bench clean

$(STAMP): pyproject.toml Makefile
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# Pinned CPU torch first: a bare `torch` requirement would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[$(EXTRAS)]"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/daecrit demo --out out/demo

test: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q tests -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(BIN)/python scripts/bench_env.py --json out/bench_env.json

clean:
	rm -rf $(VENV) out
