"""Benchmark: one worst-case tick of the rig firmware on the Cortex-M3, counted instruction by instruction.

The tick is ``firmware/tests/bench_tick.c`` (a MOTORS and a HEARTBEAT received, then a tick that filters, latches
and sends SENSOR with attitude, the heartbeat echo and a STATUS), built -Os for the Cortex-M3 as the Arduino IDE
builds the sketch (``make firmware/build/m3/bench_tick.elf``), run on QEMU ``mps2-an385`` with an instruction
trace (``-singlestep -d exec,nochain``: one log line per executed instruction), ``--ticks`` ticks, the last one
counted (the first has no attitude to update yet). The count is exact and agrees with the ``-icount`` mean that
``tests/firmware/test_m3.py`` holds to its budget.

Cycles are a **model** over that trace, not a measurement: the Cortex-M3 Technical Reference Manual's instruction
timings (r2p1, section 18.2) with the pipeline refill P between 1 and 3 cycles, loads and stores 1 (pipelined)
or 2 cycles, IT folded or not, divides 2-12, at zero wait states; the SAM3X8E at 84 MHz reads its flash with
4 wait states (EEFC_FMR.FWS = 4), and the upper figure charges them on every taken branch, literal-pool load and
CRC-table read, as if the flash's prefetch buffer never hit. A DWT cycle count on a Due (firmware/README.md) is
the measurement.

Run: ``python benchmarks/firmware_tick.py``. The last line is
``firmware tick: <n> instructions, <lo>-<hi> cycles at 0 wait states, <= <max> cycles with 4 (<ms> ms at 84 MHz)``.
"""

from __future__ import annotations

import argparse
import collections
import re
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ELF = ROOT / "firmware" / "build" / "m3" / "bench_tick.elf"
CLOCK_HZ = 84e6  # the Due's SAM3X8E
FLASH_WAIT = 4  # EEFC_FMR.FWS at 84 MHz (SAM3X datasheet, 46.2 "Embedded Flash characteristics")


@dataclass(frozen=True)
class Insn:
    size: int
    mnemonic: str
    operands: str
    function: str


def disassembly(elf: Path) -> dict[int, Insn]:
    """Every instruction of the image by address, with its byte size and the function it is in."""
    out = subprocess.run(["arm-none-eabi-objdump", "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    insns: dict[int, Insn] = {}
    function = "?"
    for line in out.splitlines():
        if m := re.match(r"^[0-9a-f]+ <(.+)>:$", line):
            function = m.group(1)
        elif m := re.match(r"^\s+([0-9a-f]+):\s+((?:[0-9a-f]{4}\s?){1,2})\s+(\S+)\s*(.*)$", line):
            size = 2 * len(m.group(2).split())
            insns[int(m.group(1), 16)] = Insn(size, m.group(3), m.group(4).split(";")[0].strip(), function)
    return insns


def symbol(elf: Path, name: str) -> int:
    out = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    return next(int(a, 16) for a, _, n in (ln.split() for ln in out.splitlines() if len(ln.split()) == 3) if n == name)


def trace(elf: Path, ticks: int) -> list[list[int]]:
    """The PCs executed in each tick (qt_bench_begin's entry to qt_bench_end's), from QEMU's instruction trace."""
    begin, end = symbol(elf, "qt_bench_begin"), symbol(elf, "qt_bench_end")
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "trace.log"
        subprocess.run(["qemu-system-arm", "-M", "mps2-an385", "-display", "none", "-monitor", "none", "-serial", "null",
                        "-singlestep", "-d", "exec,nochain", "-D", str(log),
                        "-semihosting-config", f"enable=on,target=native,arg=bench,arg={ticks}", "-kernel", str(elf)],
                       check=True, capture_output=True, timeout=300)  # fmt: skip
        runs: list[list[int]] = []
        current: list[int] | None = None
        with log.open() as f:
            for line in f:
                m = re.search(r"\[[0-9a-f]+/([0-9a-f]+)/", line)
                if m is None:
                    continue
                pc = int(m.group(1), 16)
                if pc == begin:
                    current = []
                elif pc == end and current is not None:
                    runs.append(current)
                    current = None
                elif current is not None:
                    current.append(pc)
    return runs


def registers(operands: str) -> int:
    inside = operands[operands.find("{") + 1 : operands.find("}")]
    n = 0
    for part in inside.split(","):
        if "-" in part:
            a, b = (int(r.strip().lstrip("r")) for r in part.split("-"))
            n += b - a + 1
        elif part.strip():
            n += 1
    return n


def cycles(pcs: list[int], insns: dict[int, Insn]) -> tuple[int, int, int]:
    """(best, worst, worst with flash wait states) cycles of one executed instruction sequence."""
    best = worst = waits = 0
    previous = ""
    for pc, nxt in zip(pcs, [*pcs[1:], -1], strict=True):
        i = insns[pc]
        op = re.sub(r"(eq|ne|cs|cc|hs|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le)?(\.w|\.n)?$", "", i.mnemonic)
        taken = nxt not in (-1, pc + i.size)
        b = w = 1
        if op in ("b", "bl", "bx", "blx", "cbz", "cbnz"):
            b, w = (2, 4) if taken else (1, 1)
        elif op in ("tbb", "tbh"):
            b, w = 3, 5
        elif op in ("push", "pop", "ldmia", "ldm", "stmia", "stm", "stmdb", "ldmdb"):
            n = registers(i.operands)
            b = w = 1 + n
            if "pc" in i.operands and op.startswith(("pop", "ldm")):
                b, w = b + 1, w + 3
        elif op in ("ldrd", "strd"):
            b = w = 3
        elif op.startswith(("ldr", "str")):
            pipelined = previous.startswith(("ldr", "str"))
            b, w = (1 if pipelined else 2), 2
            if op.startswith("ldr") and i.operands.split(",")[0].strip() == "pc":
                b, w = 3, 5
        elif op in ("mla", "mls"):
            b = w = 2
        elif op in ("umull", "smull"):
            b, w = 3, 5
        elif op in ("umlal", "smlal"):
            b, w = 4, 7
        elif op in ("sdiv", "udiv"):
            b, w = 2, 12
        elif op.startswith("it"):
            b, w = 0, 1
        elif i.operands.split(",")[0].strip() == "pc":  # mov pc, add pc: a branch
            b, w = 2, 4
        best += b
        worst += w
        literal = op.startswith("ldr") and "[pc" in i.operands
        table = op == "ldrh" and i.function.startswith("qt_crc16")
        if taken or literal or table:
            waits += FLASH_WAIT
        previous = op
    return best, worst, worst + waits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=3, help="ticks run; the last is counted")
    parser.add_argument("--top", type=int, default=8, help="functions listed by their share")
    parser.add_argument("--elf", type=Path, help="an image built elsewhere (another revision's); default: make this one")
    args = parser.parse_args()
    elf = args.elf
    if elf is None:
        subprocess.run(["make", "-s", str(ELF.relative_to(ROOT))], cwd=ROOT, check=True)
        elf = ELF
    insns = disassembly(elf)
    runs = trace(elf, args.ticks)
    pcs = runs[-1]
    shares = collections.Counter(insns[pc].function for pc in pcs)
    print(f"instructions per tick (ticks 2..{len(runs)}): {[len(r) for r in runs[1:]]}")
    for name, n in shares.most_common(args.top):
        print(f"  {name:28s} {n:6d}  {100 * n / len(pcs):5.1f} %")
    best, worst, flash = cycles(pcs, insns)
    print(f"firmware tick: {len(pcs)} instructions, {best}-{worst} cycles at 0 wait states, <= {flash} cycles with "
          f"{FLASH_WAIT} ({1e3 * flash / CLOCK_HZ:.2f} ms at {CLOCK_HZ / 1e6:.0f} MHz)")  # fmt: skip


if __name__ == "__main__":
    main()
