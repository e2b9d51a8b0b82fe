"""Table-3-style tables of designs: rise, settling, overshoot, steady-state error, peak |u|, pass; nominal and worst case.

The terminal table is designed for 80 columns: a design by its name (never cut), short column
heads with their units, and what binds (requirement, margin, scenario) in a note per design below
the table, where a long scenario label wraps as prose instead of stretching a column. It has no
box lines, so piped output is plain text. The Markdown table (summary.md) keeps every column.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from tuner.judge.assess import Assessment

__all__ = ["REQUIREMENTS", "Row", "binding_note", "markdown_table", "rich_table"]

_HEAD = ("axis", "controller", "case", "rise s", "settling s", "overshoot %", "ss error %", "peak |u| PWM", "pass")
_SHORT = ("case", "rise s", "settle s", "OS %", "sse %", "|u| PWM", "pass")
"""The terminal's heads for the columns of :data:`_HEAD` from "case" on (axis and controller are in the note)."""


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


REQUIREMENTS = {
    "rise_time": "rise time",
    "settling_time": "settling time",
    "overshoot": "overshoot",
    "steady_state_error": "steady-state error",
    "peak_u": "peak |u|",
}
"""Each metric's requirement as a sentence names it (the metric names are the gain files' keys)."""


def binding_note(a: Assessment) -> str:
    """Which requirement binds and where, in words."""
    verb = "binds" if a.passed else "fails"
    return f"{REQUIREMENTS.get(a.binding, a.binding)} {verb} (margin {a.margin * 100:+.1f} %) on {a.binding_scenario}"


def rich_table(rows: Sequence[Row], title: str) -> RenderableType:
    """The table for the terminal (80 columns): a row per design and case, then a note per design on what binds."""
    table = Table(title=title, title_justify="left", box=None, padding=(0, 1, 0, 0), header_style="bold underline")
    table.add_column("design", overflow="fold")  # a name longer than the screen folds: it is never cut to "pit…"
    for h in _SHORT:
        table.add_column(h, justify="left" if h in ("case", "pass") else "right", no_wrap=True)
    notes = []
    for row in rows:
        nominal, worst = (cells[2:] for cells in _cells(row))
        table.add_row(Text(row.label), *nominal)
        table.add_row("", *worst)
        notes.append(Text(f"{row.label} ({row.axis} {row.controller}): {binding_note(row.assessment)}"))
    legend = Text("OS overshoot, sse steady-state error, |u| peak demand before the clamp.")
    return Group(table, legend, Text("What binds (the smallest margin), and where:"), *notes)


def _md(cell: str) -> str:
    """A Markdown table cell: a pipe inside it (``|u|``) escaped, so it does not end the cell."""
    return cell.replace("|", "\\|")


def markdown_table(rows: Sequence[Row]) -> str:
    """The same table in Markdown (for summary.md), every column kept."""
    head = ["design", *_HEAD, "binding requirement"]
    lines = ["| " + " | ".join(_md(h) for h in head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        nominal, worst = _cells(row)
        lines.append("| " + " | ".join(_md(c) for c in [row.label, *nominal, ""]) + " |")
        lines.append("| " + " | ".join(_md(c) for c in ["", *worst, binding_note(row.assessment)]) + " |")
    return "\n".join(lines) + "\n"
