# omnirig: the two commands a newcomer needs are `make demo` and `make test`.
# Each creates .venv if needed, installs the project (editable, with dev extras) and its system needs.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.omnirig-installed
DEMO_OUT ?= runs/demo

.PHONY: help setup sysdeps test test-slow test-all lint demo shell clean

help:
	@echo "make demo       render a small dataset, run the methods, benchmark them, write a report"
	@echo "make test       install everything needed and run the fast test suite"
	@echo "make test-slow  run only the slow tests;  make test-all  run every test"
	@echo "make shell      a shell with .venv activated: rigsim, omnids and omnibench on PATH"
	@echo "make lint       ruff (lint and format check) and the import floors (import-linter)"

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || { echo "[install 1/2] creating $(VENV)"; $(PYTHON) -m venv $(VENV); }
	@echo "[install 2/2] installing the project and its Python dependencies into $(VENV) (PyTorch, Mitsuba, Ray, ...): about 4 minutes and 6.7 GB the first time"
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[dev,distributed]'
	@touch $(STAMP)
	@echo "[install] done: the commands rigsim, omnids and omnibench are in $(VENV)/bin (make shell, or: source $(VENV)/bin/activate)"

sysdeps:
	@bash scripts/install-sysdeps.sh

setup: sysdeps $(STAMP)

test: setup
	$(BIN)/python -m pytest -q --durations=15

test-slow: setup
	$(BIN)/python -m pytest -q -m slow

test-all: setup
	$(BIN)/python -m pytest -q -m "slow or not slow"

LINT_PATHS := omnicore scenes rigsim benchmark omnids omnirig tests bench

lint: setup
	$(BIN)/ruff check $(LINT_PATHS)
	$(BIN)/ruff format --check $(LINT_PATHS)
	$(BIN)/lint-imports

demo: setup
	bash scripts/demo.sh $(DEMO_OUT)

shell: setup
	@echo "[shell] .venv is active (rigsim, omnids, omnibench on PATH); exit to leave"
	@bash --init-file $(BIN)/activate -i

clean:
	rm -rf $(VENV) .pytest_cache runs
