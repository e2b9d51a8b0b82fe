# `make run` and `make test` each bootstrap .venv from nothing (idempotent: a stamp file skips the
# install when pyproject.toml and constraints.txt are unchanged), then do their job.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.quadtune-installed

.PHONY: run test spec bench lint lock clean

$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "quadtune needs Python 3.11+, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	@touch $(STAMP)

# The main job: tune the embedded paper rig, then sweep the recommended design of each axis
# (10,000 Monte Carlo scenarios each; recommended.txt names them relative to itself). Everything goes
# to out/paper/, the Makefile's own directory, which each run replaces (hence --force; each of gains/
# and sweep/ is swapped in whole once complete); nothing outside it is written. An axis without a passing
# design (exit 1) is still swept, and make reports the failure.
OUT := out/paper
run: $(STAMP)
	$(BIN)/tune design --out $(OUT)/gains --force; status=$$?; \
	$(BIN)/tune sweep $(OUT)/gains/recommended.txt --out $(OUT)/sweep --force && exit $$status

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/evaluator.py
	$(BIN)/python benchmarks/design.py
	$(BIN)/python benchmarks/sweep.py
	$(BIN)/python benchmarks/runtime.py
	$(BIN)/python benchmarks/identify.py

spec: $(STAMP)
	$(BIN)/python -m pytest -m spec

lint: $(STAMP)
	$(BIN)/ruff check plant tuner runtime tests benchmarks
	$(BIN)/mypy

# Refresh the lock from a clean environment with the newest releases.
lock:
	rm -rf .lockenv && $(PYTHON) -m venv .lockenv && .lockenv/bin/pip install --quiet -e '.[test]'
	.lockenv/bin/pip freeze --exclude-editable | grep -v '^quadtune' > constraints.txt && rm -rf .lockenv

clean:
	rm -rf $(VENV)
