"""The sketch gate's SAM3X8E layer: its register claims against Atmel's SVD, and the gate itself (issue 21)."""

from __future__ import annotations

import re
import subprocess

import pytest
from hil_support import ROOT
from qemu_support import needs_m3
from sam3x8e_svd import Peripheral, check, load_svd

from support import exclusive

HEADER = ROOT / "firmware" / "due" / "sam3x8e.h"


@pytest.fixture(scope="module")
def svd() -> dict[str, Peripheral]:
    return load_svd()


def test_every_register_claim_of_the_sam3x8e_layer_matches_the_vendor_svd(svd: dict[str, Peripheral]) -> None:
    report = check(HEADER.read_text(), svd)
    assert report.errors == []
    assert report.checked > 150  # the bases, IDs, registers (PIO per port, PWM per channel) and fields
    assert sorted(report.datasheet_only) == ["CKGR_MOR_KEY_PASSWD", "WDT_CR_KEY_PASSWD"]  # the write keys alone


PLANTED = [
    ("#define UART_THR SAM_REG(UART_BASE + 0x001Cu)", "#define UART_THR SAM_REG(UART_BASE + 0x0018u)", "UART_THR at"),
    ("#define TWI1_BASE 0x40090000u", "#define TWI1_BASE 0x4008C000u", "TWI1_BASE is 0x4008C000"),
    ("#define UART_CR_TXEN (1u << 6)", "#define UART_CR_TXEN (1u << 5)", "UART_CR_TXEN: bits 5+1"),
    ("#define ID_TWI1 23u", "#define ID_TWI1 22u", "ID_TWI1 is 22"),
    ("0x020Cu + 0x20u * (ch)", "0x020Cu + 0x10u * (ch)", "PWM_CPRD(1) at"),
    ("#define PIO_ABSR(base) SAM_REG((base) + 0x0070u)", "#define PIO_ABSR(base) SAM_REG((base) + 0x0074u)", "PIO_ABSR at"),
    ("#define PMC_MCKR_CSS_PLLA_CLK PMC_MCKR_CSS(0x2u)", "#define PMC_MCKR_CSS_PLLA_CLK PMC_MCKR_CSS(0x3u)", "PLLA_CLK"),
    ("#define SYST_BASE 0xE000E010u", "#define SYST_BASE 0xE000E000u", "SYST_BASE is 0xE000E000"),
    ("#define UART_CR_RSTRX (1u << 2)", "#define UART_CR_RSTRX ((1u << 2))", "not a claim this check can read"),
]


@pytest.mark.parametrize(("right", "wrong", "said"), PLANTED, ids=[p[2].split()[0].rstrip(":") for p in PLANTED])
def test_the_svd_check_catches_a_planted_wrong_claim(svd: dict[str, Peripheral], right: str, wrong: str, said: str) -> None:
    text = HEADER.read_text()
    assert right in text
    report = check(text.replace(right, wrong, 1), svd)
    assert report.errors, "the planted error went unnoticed"
    assert any(said in e for e in report.errors), report.errors


def test_the_layer_reaches_the_hardware_only_through_the_checked_header() -> None:
    """No address in the layer's code but sam3x8e.h's: a literal of 0x40000000 or more anywhere else would bypass the check."""
    for path in sorted((ROOT / "firmware" / "due").glob("*")):
        if path.name == "sam3x8e.h" or path.suffix not in (".h", ".cpp", ".c"):
            continue
        literals = [int(h, 16) for h in re.findall(r"0x([0-9A-Fa-f]+)", path.read_text())]
        assert [hex(v) for v in literals if v >= 0x40000000] == [], path.name


@needs_m3
def test_the_sketch_gate_builds_links_and_fits_its_budgets() -> None:
    with exclusive(ROOT / "firmware" / ".build.lock"):  # pytest-xdist workers: one make at a time
        proc = subprocess.run(["make", "-s", "firmware-due"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = re.search(r"flash (\d+) B of budget (\d+) .* RAM (\d+) B of budget (\d+)", proc.stdout)
    assert m, proc.stdout
    flash, flash_budget, ram, ram_budget = map(int, m.groups())
    assert 0 < flash <= flash_budget and 0 < ram <= ram_budget
    out = subprocess.run(["arm-none-eabi-objdump", "-h", str(ROOT / "firmware/build/due/quadtune_due.elf")],
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    vma = {s[1]: int(s[3], 16) for s in (ln.split() for ln in out.splitlines()) if len(s) > 6 and s[0].isdigit()}
    assert vma[".text"] == 0x00080000  # the Due's flash (datasheet 7.2)
    assert vma[".data"] == 0x20070000  # its SRAM, SRAM0's mirror contiguous with SRAM1
