"""The sketch gate's register layer (firmware/due/sam3x8e.h) checked against Atmel's ATSAM3X8E.svd.

Every ``#define`` of the header is one claim in one of the forms its comment lists: a base address, a peripheral ID,
a register's address, a field's bit offset and width, a field's enumerated value. Each is compared with the vendor's
SVD (shipped by the PyPI package cmsis-svd); the Cortex-M3's own SysTick and NVIC, which the SVD does not describe,
with the ARMv7-M Architecture Reference Manual (B3.3.2 Table B3-7, B3.4.3 Table B3-8). A define that fits no form
is an error, so nothing in the header goes unchecked except what says ``datasheet:`` (the write keys).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

SVD_PATH = Path(str(files("cmsis_svd") / "data" / "Atmel" / "ATSAM3X8E.svd"))
PIO_PORTS = ("PIOA", "PIOB", "PIOC")
PWM_CHANNELS = range(8)


@dataclass
class Field:
    offset: int
    width: int
    values: dict[str, int] = field(default_factory=dict)


@dataclass
class Register:
    offset: int
    fields: dict[str, Field] = field(default_factory=dict)


@dataclass
class Peripheral:
    base: int
    interrupt: int | None
    registers: dict[str, Register]


ARMV7M = {
    "SYST": Peripheral(0xE000E010, None, {
        "SYST_CSR": Register(0x0, {"ENABLE": Field(0, 1), "TICKINT": Field(1, 1), "CLKSOURCE": Field(2, 1),
                                   "COUNTFLAG": Field(16, 1)}),
        "SYST_RVR": Register(0x4, {"RELOAD": Field(0, 24)}),
        "SYST_CVR": Register(0x8, {"CURRENT": Field(0, 24)}),
    }),
    "NVIC": Peripheral(0xE000E100, None, {"NVIC_ISER0": Register(0x0), "NVIC_ISER1": Register(0x4)}),
}  # fmt: skip
"""The Cortex-M3's system timer and interrupt set-enable registers (ARMv7-M ARM): not in a vendor's SVD."""


def _int(text: str | None) -> int:
    assert text is not None
    return int(text, 0)


def load_svd(path: Path = SVD_PATH) -> dict[str, Peripheral]:
    """The SVD's peripherals by name (a ``derivedFrom`` peripheral takes its parent's registers)."""
    root = ET.parse(path).getroot()
    elements = {p.findtext("name"): p for p in root.iter("peripheral")}
    out: dict[str, Peripheral] = {}
    for name, p in elements.items():
        source = elements[p.get("derivedFrom")] if p.get("derivedFrom") else p
        registers: dict[str, Register] = {}
        for r in source.findall("registers/register"):
            fields = {}
            for f in r.findall("fields/field"):
                enumerated = f.findall("enumeratedValues/enumeratedValue")
                values = {v.findtext("name") or "": _int(v.findtext("value")) for v in enumerated}
                fields[f.findtext("name") or ""] = Field(_int(f.findtext("bitOffset")), _int(f.findtext("bitWidth")), values)
            registers[r.findtext("name") or ""] = Register(_int(r.findtext("addressOffset")), fields)
        irq = p.find("interrupt/value")
        out[str(name)] = Peripheral(_int(p.findtext("baseAddress")), None if irq is None else _int(irq.text), registers)
    return out


@dataclass
class Report:
    checked: int = 0
    errors: list[str] = field(default_factory=list)
    datasheet_only: list[str] = field(default_factory=list)


HEX = r"(0x[0-9A-Fa-f]+)u"
BASE = re.compile(rf"#define (\w+)_BASE {HEX}\b")
ID = re.compile(r"#define ID_(\w+) (\d+)u\b")
REG = re.compile(rf"#define (\w+) SAM_REG\((\w+)_BASE \+ {HEX}\)")
PIO_REG = re.compile(rf"#define PIO_(\w+)\(base\) SAM_REG\(\(base\) \+ {HEX}\)")
PWM_REG = re.compile(rf"#define PWM_(\w+)\(ch\) SAM_REG\(PWM_BASE \+ {HEX} \+ {HEX} \* \(ch\)\)")
BIT = re.compile(r"#define (\w+) \(1u << (\d+)\)")
MSK = re.compile(rf"#define (\w+)_Msk \({HEX} << (\d+)\)")
SETTER = re.compile(r"#define (\w+)\(v\) \(\(\(uint32_t\)\(v\) << (\d+)\) & (\w+)_Msk\)")
ENUM = re.compile(rf"#define (\w+) (\w+)\({HEX}\)")
STRUCTURAL = re.compile(r"#define (SAM3X8E_H|SAM_REG\(address\) .*)$")


def check(header: str, svd: dict[str, Peripheral] | None = None) -> Report:
    """Every claim of ``header`` (the text of sam3x8e.h) against the SVD and the ARMv7-M registers."""
    svd = {**(svd if svd is not None else load_svd()), **ARMV7M}
    report = Report()
    # register macro -> the SVD registers it stands for (one per PIO port or PWM channel), as (label, Register)
    registers: dict[str, list[tuple[str, Register]]] = {}
    setters: dict[str, int] = {}
    lines = [ln.split("/*")[0].strip() if "datasheet:" not in ln else ln.strip() for ln in header.splitlines()]
    defines = [(n + 1, ln) for n, ln in enumerate(lines) if ln.startswith("#define")]

    def error(n: int, text: str) -> None:
        report.errors.append(f"sam3x8e.h:{n}: {text}")

    def svd_register(n: int, periph: str, name: str) -> Register | None:
        p = svd.get(periph)
        if p is None:
            error(n, f"{name}: no peripheral {periph} in the SVD")
            return None
        reg = p.registers.get(name) or p.registers.get(name.removeprefix(periph + "_"))
        if reg is None:
            error(n, f"{name}: no register of that name in {periph}")
        return reg

    for n, ln in defines:  # first pass: bases, IDs, registers
        if m := BASE.fullmatch(ln):
            report.checked += 1
            periph, value = m.group(1), int(m.group(2), 16)
            if periph not in svd:
                error(n, f"{periph}_BASE: no peripheral {periph}")
            elif svd[periph].base != value:
                error(n, f"{periph}_BASE is 0x{value:08X}, the SVD says 0x{svd[periph].base:08X}")
        elif m := ID.fullmatch(ln):
            report.checked += 1
            periph, value = m.group(1), int(m.group(2))
            if periph not in svd or svd[periph].interrupt != value:
                error(n, f"ID_{periph} is {value}, the SVD's interrupt is {svd.get(periph) and svd[periph].interrupt}")
        elif m := REG.fullmatch(ln):
            report.checked += 1
            name, periph, offset = m.group(1), m.group(2), int(m.group(3), 16)
            if (reg := svd_register(n, periph, name)) is not None:
                registers[name] = [(name, reg)]
                if reg.offset != offset:
                    error(n, f"{name} at {periph} + 0x{offset:04X}, the SVD says + 0x{reg.offset:04X}")
        elif m := PIO_REG.fullmatch(ln):
            name, offset = m.group(1), int(m.group(2), 16)
            registers["PIO_" + name] = []
            for port in PIO_PORTS:
                report.checked += 1
                if (reg := svd_register(n, port, name)) is not None:
                    registers["PIO_" + name].append((f"{port}.{name}", reg))
                    if reg.offset != offset:
                        error(n, f"PIO_{name} at + 0x{offset:04X}, the SVD's {port}.{name} at + 0x{reg.offset:04X}")
        elif m := PWM_REG.fullmatch(ln):
            name, offset, stride = m.group(1), int(m.group(2), 16), int(m.group(3), 16)
            registers["PWM_" + name] = []
            for ch in PWM_CHANNELS:
                report.checked += 1
                if (reg := svd_register(n, "PWM", f"{name}{ch}")) is not None:
                    registers["PWM_" + name].append((f"PWM.{name}{ch}", reg))
                    if reg.offset != offset + stride * ch:
                        at = offset + stride * ch
                        error(n, f"PWM_{name}({ch}) at + 0x{at:04X}, the SVD's {name}{ch} at + 0x{reg.offset:04X}")

    def split(name: str) -> tuple[str, str] | None:
        """(register macro, field) of a field macro: the longest register macro it starts with."""
        owners = [r for r in registers if name.startswith(r + "_")]
        if not owners:
            return None
        owner = max(owners, key=len)
        return owner, name[len(owner) + 1 :]

    def check_field(n: int, name: str, offset: int, width: int) -> None:
        owner = split(name)
        if owner is None:
            error(n, f"{name}: a field of no register defined above")
            return
        for label, reg in registers[owner[0]]:
            report.checked += 1
            f = reg.fields.get(owner[1])
            if f is None:
                error(n, f"{name}: no field {owner[1]} in {label}")
            elif (f.offset, f.width) != (offset, width):
                error(n, f"{name}: bits {offset}+{width}, the SVD's {label}.{owner[1]} is bits {f.offset}+{f.width}")

    for n, ln in defines:  # second pass: fields, setters, values
        if any(p.fullmatch(ln) for p in (BASE, ID, REG, PIO_REG, PWM_REG)) or STRUCTURAL.fullmatch(ln):
            continue
        if "datasheet:" in ln:
            report.datasheet_only.append(ln.split()[1])
        elif m := BIT.fullmatch(ln):
            check_field(n, m.group(1), int(m.group(2)), 1)
        elif m := MSK.fullmatch(ln):
            mask, shift = int(m.group(2), 16), int(m.group(3))
            if mask & (mask + 1):
                error(n, f"{m.group(1)}_Msk: 0x{mask:X} is not a run of ones from bit 0")
            setters[m.group(1)] = shift
            check_field(n, m.group(1), shift, mask.bit_length())
        elif m := SETTER.fullmatch(ln):
            report.checked += 1
            if m.group(1) != m.group(3) or setters.get(m.group(1)) != int(m.group(2)):
                error(n, f"{m.group(1)}(v): shifted by {m.group(2)}, its mask {m.group(3)}_Msk by {setters.get(m.group(3))}")
        elif (m := ENUM.fullmatch(ln)) and m.group(2) in setters:
            setter, value = m.group(2), int(m.group(3), 16)
            owner = split(setter)
            value_name = m.group(1).removeprefix(setter + "_")
            for label, reg in registers[owner[0]] if owner else []:
                report.checked += 1
                known = reg.fields[owner[1]].values if owner[1] in reg.fields else {}
                if known.get(value_name) != value:
                    error(n, f"{m.group(1)} = {value}, the SVD's {label}.{owner[1]} {value_name} = {known.get(value_name)}")
        else:
            error(n, f"not a claim this check can read: {ln}")
    return report
