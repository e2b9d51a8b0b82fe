"""The firmware's core on the Cortex-M3 instruction set (the Due's CPU, no FPU), emulated by QEMU (issue 21).

The core's C tests (firmware/tests/test_core.c, unchanged) built for -mcpu=cortex-m3 -mthumb -mfloat-abi=soft with
full newlib and with newlib-nano in the Due's 96 kB of RAM, run on QEMU's mps2-an385 with semihosting; and one
worst-case tick (firmware/tests/bench_tick.c) counted in instructions under ``-icount`` against its budget.
"""

from __future__ import annotations

import re

import pytest
from hil_support import ROOT
from qemu_support import M3_BUILD, build, needs_m3, run_m3

TICK_BUDGET = 10_000
"""Instructions one worst-case tick may take on the Cortex-M3 (docs/benchmarks.md): issue 21's target. At the Due's
84 MHz, even the cycle model's pessimistic bound for 10,000 instructions (about 2.2 cycles each with the flash's
wait states) is 0.26 ms of the 10 ms period."""

pytestmark = needs_m3


@pytest.mark.parametrize("libc", ["newlib", "nano"])
def test_the_core_tests_pass_on_the_cortex_m3(libc: str) -> None:
    elf = M3_BUILD / f"test_core-{libc}.elf"
    build(str(elf.relative_to(ROOT)))
    proc = run_m3(elf, "firmware/vectors.json")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    checks = re.search(r"firmware core: (\d+) checks, 0 failed", proc.stdout)
    assert checks and int(checks.group(1)) > 2000, proc.stdout  # the host build runs 2140 on the same vectors


def test_a_failing_run_on_the_cortex_m3_exits_nonzero() -> None:
    """The exit status crosses semihosting (SYS_EXIT_EXTENDED): a test run that cannot read its vectors says so."""
    elf = M3_BUILD / "test_core-nano.elf"
    build(str(elf.relative_to(ROOT)))
    proc = run_m3(elf, "firmware/no-such-vectors.json")
    assert proc.returncode == 2, proc.stdout + proc.stderr  # test_core.c's main: 2 when the file does not parse


def test_one_tick_on_the_cortex_m3_stays_within_its_instruction_budget() -> None:
    elf = M3_BUILD / "bench_tick.elf"
    build(str(elf.relative_to(ROOT)))
    proc = run_m3(elf, "1000", icount=True)
    assert proc.returncode == 0, proc.stderr
    calibration = re.search(r"calibration: 1000 nops measure ([\d.]+) instructions", proc.stdout)
    tick = re.search(r"icount: 1000 ticks, ([\d.]+) instructions per tick .*single ticks \d+ to (\d+), \+-(\d+)", proc.stdout)
    assert calibration and tick, proc.stdout
    # the method first: a block of exactly 1000 instructions measures 1000 (SysTick resolves 40, averaged over 400)
    assert float(calibration.group(1)) == pytest.approx(1000.0, abs=3.0), proc.stdout
    mean, worst, resolution = float(tick.group(1)), int(tick.group(2)), int(tick.group(3))
    assert mean <= TICK_BUDGET, proc.stdout
    assert worst + resolution <= TICK_BUDGET, proc.stdout  # every single tick, at the top of its reading's range
