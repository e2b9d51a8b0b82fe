# `make run` and `make test` each bootstrap .venv from nothing (idempotent: a stamp file skips the
# install when pyproject.toml and constraints.txt are unchanged), then do their job.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.quadtune-installed

.PHONY: run test spec bench lint lock clean firmware firmware-test firmware-sketch

$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "quadtune needs Python 3.11+, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	@echo "building the kernel cache (the default tune design and a small sweep, once; issue 25)"
	-@$(BIN)/tune design --out $(VENV)/.warm-cache >/dev/null 2>&1; \
	  $(BIN)/tune sweep $(VENV)/.warm-cache/pitch-*.json --samples 2000 --out $(VENV)/.warm-cache/sweep >/dev/null 2>&1; \
	  rm -rf $(VENV)/.warm-cache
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

# The suite on every core (pytest-xdist), a test file per worker so that a module's fixtures are built once;
# `.venv/bin/python -m pytest <file>` runs one file in this process.
test: firmware-test $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile

# The rig firmware's portable core (firmware/core), built with the system cc: its unit tests read the
# wire-format vectors the Python tests read (firmware/vectors.json); the host HIL program that
# tests/firmware/ runs against `tune deploy` is built the same way (by the test itself, if absent).
CC ?= cc
FW_CFLAGS := -std=c99 -O2 -Wall -Wextra -Wpedantic -Werror
FW_BUILD := firmware/build
FW_CORE := $(wildcard firmware/core/*.c)
FW_HEADERS := $(wildcard firmware/core/*.h firmware/host/*.h firmware/tests/*.h)

$(FW_BUILD)/test_core: $(FW_CORE) firmware/tests/test_core.c firmware/tests/json_min.c $(FW_HEADERS)
	@mkdir -p $(FW_BUILD)
	$(CC) $(FW_CFLAGS) -o $@ $(FW_CORE) firmware/tests/test_core.c firmware/tests/json_min.c -lm

$(FW_BUILD)/hil: $(FW_CORE) $(wildcard firmware/host/*.c) $(FW_HEADERS)
	@mkdir -p $(FW_BUILD)
	$(CC) $(FW_CFLAGS) -D_DEFAULT_SOURCE -D_XOPEN_SOURCE=700 -o $@ $(FW_CORE) $(wildcard firmware/host/*.c) -lm

firmware-test: $(FW_BUILD)/test_core $(FW_BUILD)/hil
	$(FW_BUILD)/test_core firmware/vectors.json

# The Arduino IDE compiles only what is in the sketch's folder: copy the core beside the sketch.
firmware-sketch:
	cp firmware/core/qt_*.c firmware/core/qt_*.h firmware/quadtune_due/

# Cross-compile the core and the sketch's configuration for the Due (Cortex-M3, no FPU) and print
# flash/RAM sizes; without Debian's gcc-arm-none-eabi, one line and success.
ARM_CC := arm-none-eabi-gcc
ARM_FLAGS := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft -std=c99 -Os -ffunction-sections -fdata-sections -Wall -Wextra -Werror
firmware:
	@if ! command -v $(ARM_CC) >/dev/null 2>&1; then \
		echo "make firmware: $(ARM_CC) not found (apt-get install gcc-arm-none-eabi); skipped"; exit 0; fi; \
	mkdir -p $(FW_BUILD)/arm && \
	for f in $(FW_CORE); do $(ARM_CC) $(ARM_FLAGS) -c $$f -o $(FW_BUILD)/arm/$$(basename $$f .c).o || exit 1; done && \
	$(ARM_CC) $(ARM_FLAGS) -specs=nano.specs -specs=nosys.specs -Wl,--gc-sections -Wl,-e,qt_firmware_size_probe \
		-o $(FW_BUILD)/arm/core.elf firmware/tests/size_probe.c $(FW_BUILD)/arm/*.o -lm && \
	arm-none-eabi-size $(FW_BUILD)/arm/*.o $(FW_BUILD)/arm/core.elf

bench: $(STAMP)
	$(BIN)/python benchmarks/evaluator.py
	$(BIN)/python benchmarks/evaluator_small.py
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
	rm -rf $(VENV) $(FW_BUILD)
