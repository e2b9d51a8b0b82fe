"""Table-3-style tables of designs: rise, settling, overshoot, steady-state error, peak |u|, pass; nominal and worst case."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rich.table import Table

from tuner.judge.assess import Assessment

__all__ = ["Row", "markdown_table", "rich_table"]

_HEAD = ("axis", "controller", "case", "rise s", "settling s", "overshoot %", "ss error %", "peak |u| PWM", "pass")


@dataclass(frozen=True)
class Row:
    """One design in a comparison table."""

    label: str  #: e.g. the gain file's name
    axis: str
    controller: str
    assessment: Assessment


def _fmt(v: float, digits: int = 2) -> str:
    return "never" if math.isinf(v) else f"{v:.{digits}f}"


def _cells(row: Row) -> list[list[str]]:
    a = row.assessment
    out = []
    for case, m, ok in (("nominal", a.nominal, a.nominal_pass), (f"worst of {a.scenarios}", a.worst, a.passed)):
        out.append([
            row.axis, row.controller, case,
            _fmt(m["rise_time"]), _fmt(m["settling_time"]), _fmt(m["overshoot"], 1),
            _fmt(m["steady_state_error"]), _fmt(m["peak_u"], 1), "yes" if ok else "NO",
        ])  # fmt: skip
    return out


def binding_note(a: Assessment) -> str:
    """Which requirement binds and where, in words."""
    verb = "binds" if a.passed else "fails"
    return f"{a.binding} {verb} (margin {a.margin * 100:+.1f} %) on {a.binding_scenario}"


def rich_table(rows: Sequence[Row], title: str) -> Table:
    """A rich table for the terminal."""
    table = Table(title=title, title_justify="left")
    table.add_column("design")
    for h in _HEAD:
        table.add_column(h, justify="right" if h.endswith(("s", "%", "PWM")) else "left")
    table.add_column("binding requirement")
    for row in rows:
        nominal, worst = _cells(row)
        table.add_row(row.label, *nominal, "")
        table.add_row("", *worst, binding_note(row.assessment), end_section=True)
    return table


def markdown_table(rows: Sequence[Row]) -> str:
    """The same table in Markdown (for summary.md)."""
    lines = ["| design | " + " | ".join(_HEAD) + " | binding requirement |", "|" + "---|" * (len(_HEAD) + 2)]
    for row in rows:
        nominal, worst = _cells(row)
        lines.append(f"| {row.label} | " + " | ".join(nominal) + " | |")
        lines.append("| | " + " | ".join(worst) + f" | {binding_note(row.assessment)} |")
    return "\n".join(lines) + "\n"
