# omnirig: the two commands a newcomer needs are `make demo` and `make test`.
# Each creates .venv if needed, installs the project (editable, with dev extras) and its system needs.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.omnirig-installed
DEMO_OUT ?= runs/demo

.PHONY: help setup sysdeps test test-slow test-all lint demo clean

help:
	@echo "make demo       render a small dataset, run the methods, benchmark them, write a report"
	@echo "make test       install everything needed and run the fast test suite"
	@echo "make test-slow  run only the slow tests;  make test-all  run every test"
	@echo "make lint       ruff (lint and format check) and the import floors (import-linter)"

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[dev,distributed]'
	@touch $(STAMP)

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

clean:
	rm -rf $(VENV) .pytest_cache runs
