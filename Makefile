# `make run` and `make test` each bootstrap .venv from nothing (idempotent: a stamp file skips the
# install when pyproject.toml and constraints.txt are unchanged), then do their job. `make run` installs
# what running needs (the package and its dependencies); `make test` (and `lint`, `spec`) adds the test
# extra on top (pytest, hypothesis, ruff, mypy, selenium...).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.quadtune-installed
TEST_STAMP := $(VENV)/.quadtune-test-installed

.PHONY: run test test-quick spec bench lint lock clean firmware firmware-test firmware-sketch firmware-m3 firmware-due firmware-arm

$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "quadtune needs Python 3.11+, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e .
	-$(BIN)/python -m tuner.warm_cache  # the numba kernels compiled once, here, so that the first command is warm (a failure only leaves it cold)
	@touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	@touch $(TEST_STAMP)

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
test: firmware-test firmware-arm $(TEST_STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile

# The pure tests: models, judge, laws, estimator, protocol, safety, the lock-step loop. No real time, no pty, no
# subprocess, no design job: what a change to the maths or the wire format needs first (README: how long each takes).
QUICK := tests/plant tests/tuner/judge tests/runtime/test_laws.py tests/runtime/test_estimator_euler.py \
	tests/runtime/test_estimator_vectors.py tests/runtime/test_protocol.py tests/runtime/test_protocol_constants.py \
	tests/runtime/test_safety.py tests/runtime/test_profile_input.py tests/runtime/test_loop.py tests/test_hypothesis_profile.py
test-quick: $(TEST_STAMP)
	$(BIN)/python -m pytest -x $(QUICK)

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

spec: $(TEST_STAMP)
	$(BIN)/python -m pytest -m spec

lint: $(TEST_STAMP)
	$(BIN)/ruff check plant tuner runtime tests benchmarks
	$(BIN)/mypy

# Refresh the lock from a clean environment with the newest releases.
lock:
	rm -rf .lockenv && $(PYTHON) -m venv .lockenv && .lockenv/bin/pip install --quiet -e '.[test]'
	.lockenv/bin/pip freeze --exclude-editable | grep -v '^quadtune' > constraints.txt && rm -rf .lockenv

clean:
	rm -rf $(VENV) $(FW_BUILD)

# The core's C tests on the Cortex-M3 instruction set (issue 21): built for the Due's CPU (-mcpu=cortex-m3, no FPU)
# with full newlib and with newlib-nano, in 96 kB of RAM (the Due's), and run on QEMU's mps2-an385 with
# semihosting (firmware/m3: the startup file, the linker script, the system calls). Without Debian's
# gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm: one line and success (.ci/run installs them).
M3_BUILD := $(FW_BUILD)/m3
M3_FLAGS := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft -std=c99 -O2 -Wall -Wextra -Wpedantic -Werror \
	-ffunction-sections -fdata-sections
M3_LINK := -nostartfiles -T firmware/m3/mps2_an385.ld -Wl,--gc-sections
M3_RT := firmware/m3/startup.c firmware/m3/semihost.c
M3_TOOLS := $(ARM_CC) arm-none-eabi-g++ qemu-system-arm
M3_MISSING = $(shell for t in $(M3_TOOLS); do command -v $$t >/dev/null 2>&1 || printf '%s ' $$t; done; \
	printf 'int main(void){return 0;}' | $(ARM_CC) -x c - -o /dev/null -specs=nosys.specs 2>/dev/null || printf 'newlib')
QEMU_M3 := timeout 120 qemu-system-arm -M mps2-an385 -display none -monitor none -serial null -semihosting-config enable=on,target=native

$(M3_BUILD)/test_core-%.elf: $(FW_CORE) firmware/tests/test_core.c firmware/tests/json_min.c $(FW_HEADERS) $(M3_RT) firmware/m3/semihost.h firmware/m3/mps2_an385.ld
	@mkdir -p $(M3_BUILD)
	$(ARM_CC) $(M3_FLAGS) $(if $(filter nano,$*),-specs=nano.specs) $(M3_LINK) -o $@ $(M3_RT) $(FW_CORE) \
		firmware/tests/test_core.c firmware/tests/json_min.c -lm

firmware-m3:
ifeq ($(strip $(M3_MISSING)),)
	@$(MAKE) --no-print-directory -s $(M3_BUILD)/test_core-newlib.elf $(M3_BUILD)/test_core-nano.elf
	@for v in newlib nano; do printf 'cortex-m3 (%s): ' $$v; \
		$(QEMU_M3),arg=test_core,arg=firmware/vectors.json -kernel $(M3_BUILD)/test_core-$$v.elf || exit 1; done
else
	@echo "make firmware-m3: $(strip $(M3_MISSING)) not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm): the Cortex-M3 tests skipped"
endif

# One worst-case tick (firmware/tests/bench_tick.c) counted in instructions under QEMU -icount (bench_icount.c):
# built -Os as the Arduino IDE builds the sketch; tests/firmware/test_m3.py holds it to its budget.
$(M3_BUILD)/bench_tick.elf: $(FW_CORE) firmware/tests/bench_tick.c firmware/m3/bench_icount.c $(FW_HEADERS) $(M3_RT) firmware/m3/semihost.h firmware/m3/mps2_an385.ld
	@mkdir -p $(M3_BUILD)
	$(ARM_CC) $(filter-out -O2,$(M3_FLAGS)) -Os -DQT_BENCH_MARKS -specs=nano.specs $(M3_LINK) -o $@ $(M3_RT) $(FW_CORE) \
		firmware/tests/bench_tick.c firmware/m3/bench_icount.c -lm

# The sketch gate (issue 21): the unchanged firmware/quadtune_due/quadtune_due.ino, compiled as the Arduino IDE
# does (-Os, Arduino.h included first) against firmware/due, a thin SAM3X8E layer (UART, PWM, TWI1, WDT, PMC,
# SysTick: registers in firmware/due/sam3x8e.h, checked against Atmel's SVD by tests/firmware/test_sam3x8e.py),
# linked for the Due's memory map (flash 0x00080000, SRAM 0x20070000), and its flash and RAM held to budgets.
# What it proves and what it does not: firmware/README.md, "The sketch gate".
DUE_BUILD := $(FW_BUILD)/due
DUE_FLAGS := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft -Os -ffunction-sections -fdata-sections -Wall -Wextra -Werror
DUE_CXX := -std=gnu++11 -fno-exceptions -fno-rtti -fno-threadsafe-statics -fno-use-cxa-atexit
DUE_LAYER := $(wildcard firmware/due/*.cpp)
DUE_FLASH_BUDGET := 32768
DUE_RAM_BUDGET := 8192
DUE_TOOLS := $(ARM_CC) arm-none-eabi-g++ arm-none-eabi-size
DUE_MISSING = $(shell for t in $(DUE_TOOLS); do command -v $$t >/dev/null 2>&1 || printf '%s ' $$t; done; \
	printf 'int main(void){return 0;}' | $(ARM_CC) -x c - -o /dev/null -specs=nosys.specs 2>/dev/null || printf 'newlib')

$(DUE_BUILD)/quadtune_due.elf: firmware/quadtune_due/quadtune_due.ino firmware/quadtune_due/rig_config.h $(FW_CORE) \
		$(wildcard firmware/core/*.h) $(DUE_LAYER) $(wildcard firmware/due/*.h) firmware/due/due.ld
	@mkdir -p $(DUE_BUILD)
	@for f in $(FW_CORE); do $(ARM_CC) $(DUE_FLAGS) -std=c99 -c $$f -o $(DUE_BUILD)/$$(basename $$f .c).o || exit 1; done
	@for f in $(DUE_LAYER); do arm-none-eabi-g++ $(DUE_FLAGS) $(DUE_CXX) -c $$f -o $(DUE_BUILD)/$$(basename $$f .cpp).o || exit 1; done
	@# the rig name is a NUL-padded field, not a C string: strncpy filling it to the last byte is meant
	arm-none-eabi-g++ $(DUE_FLAGS) $(DUE_CXX) -Wno-stringop-truncation -x c++ -include Arduino.h -Ifirmware/due -Ifirmware/core \
		-c firmware/quadtune_due/quadtune_due.ino -o $(DUE_BUILD)/quadtune_due.o
	arm-none-eabi-g++ -mcpu=cortex-m3 -mthumb -mfloat-abi=soft -nostartfiles -T firmware/due/due.ld -Wl,--gc-sections \
		-specs=nano.specs -specs=nosys.specs -o $@ $(DUE_BUILD)/*.o -lm

firmware-due:
ifeq ($(strip $(DUE_MISSING)),)
	@$(MAKE) --no-print-directory -s $(DUE_BUILD)/quadtune_due.elf
	@arm-none-eabi-size -A -d $(DUE_BUILD)/quadtune_due.elf | awk -v fb=$(DUE_FLASH_BUDGET) -v rb=$(DUE_RAM_BUDGET) ' \
		$$1 ~ /^\.(text|ARM\.exidx|preinit_array|init_array|fini_array)$$/ { flash += $$2 } \
		$$1 == ".data" { flash += $$2; ram += $$2 } $$1 == ".bss" || $$1 == ".stack" { ram += $$2 } \
		END { printf "sketch gate (Due, SAM3X8E): flash %d B of budget %d (the Due has 524288), RAM %d B of budget %d (static + 4096 stack; the Due has 98304)\n", flash, fb, ram, rb; \
		      if (flash > fb || ram > rb) { print "sketch gate: over budget"; exit 1 } }'
else
	@echo "make firmware-due: $(strip $(DUE_MISSING)) not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi): the sketch gate skipped"
endif

# The QEMU HIL image: the core and the simulated rig (firmware/host/plant.c) on the emulated Cortex-M3, the link on
# UART0 (tests/firmware/test_hil_m3.py runs it behind -serial pty).
$(M3_BUILD)/hil_m3.elf: $(FW_CORE) firmware/host/plant.c firmware/host/hil_rig.c firmware/m3/hil_m3.c $(FW_HEADERS) $(M3_RT) firmware/m3/semihost.h firmware/m3/mps2_an385.ld
	@mkdir -p $(M3_BUILD)
	$(ARM_CC) $(M3_FLAGS) -D_DEFAULT_SOURCE -specs=nano.specs $(M3_LINK) -o $@ $(M3_RT) $(FW_CORE) firmware/host/plant.c \
		firmware/host/hil_rig.c firmware/m3/hil_m3.c -lm

# What `make test` runs of the above: both, or one line saying what is missing and what is skipped.
firmware-arm:
ifeq ($(strip $(M3_MISSING)),)
	@$(MAKE) --no-print-directory firmware-m3 firmware-due
else
	@echo "make test: $(strip $(M3_MISSING)) not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm): the Cortex-M3 tests and the sketch gate skipped"
endif
