"""Table-3-style tables of designs: rise, settling, overshoot, steady-state error, peak |u|, pass; nominal and worst case.

The terminal table is designed for 80 columns: a design by its name (never cut), short column
heads with their units, and what binds (requirement, margin, scenario) in a note per design below
the table, where a long scenario label wraps as prose instead of stretching a column. It has no
box lines, so piped output is plain text. The Markdown table (summary.md) keeps every column.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from tuner.judge.assess import Assessment
from tuner.judge.robust_verdict import ROBUST_REQUIREMENTS
from tuner.judge.spec import Requirements

__all__ = [
    "REQUIREMENTS", "Row", "binding_note", "markdown_table", "rich_table", "robustness_markdown", "robustness_note",
    "verdict_note",
]  # fmt: skip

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
    gains: str = ""  #: the design's gains in one line (:func:`tuner.gains_text.gains_text`); shown under its note
    requirements: Requirements | None = None  #: what it was judged against: a failing design's note then names every failure


def verdict_note(row: Row) -> str:
    """What binds and where (:func:`binding_note`); for a failing design judged against known requirements, every
    requirement it fails (:func:`tuner.judge.failing.failures`), not only the one that binds."""
    a = row.assessment
    if a.passed or row.requirements is None:
        return binding_note(a)
    from tuner.judge.failing import failures, failures_text

    return failures_text(failures(a, row.requirements))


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
    **ROBUST_REQUIREMENTS,
}
"""Each metric's requirement as a sentence names it (the metric names are the gain files' keys)."""


def binding_note(a: Assessment) -> str:
    """Which requirement binds and where, in words."""
    verb = "binds" if a.passed else "fails"
    return f"{REQUIREMENTS.get(a.binding, a.binding)} {verb} (margin {a.margin * 100:+.1f} %) on {a.binding_scenario}"


def _db(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.1f}"


def robustness_note(a: Assessment, axis: str) -> str:
    """The worst stability margins over the set (and the torque step's response), in one line of words."""
    if a.stability is None:
        return "no stability margins"
    w = {k: v["value"] for k, v in (a.margins_block() or {})["worst"].items()}
    text = (
        f"margins (worst of {a.scenarios}): gain up {_db(w['gain_margin_upper_db'])} dB, "
        f"down {_db(w['gain_margin_lower_db'])} dB, "
        f"phase {_fmt(w['phase_margin_deg'], 1)} deg, delay {_fmt(w['delay_margin_ms'], 1)} ms, disk {w['disk_margin']:.3f}"
    )
    unstable = int((~a.stability.stable).sum())
    if unstable:
        text += f"; the unsaturated loop is UNSTABLE on {unstable} scenario{'s' if unstable > 1 else ''}"
    d = a.disturbance_block()
    if d is not None:
        unit = "deg/s" if axis == "yaw" else "deg"
        recovery = d["worst"]["recovery_time"]["value"]
        back = f"never back within ±{d['band_deg']:.2f} {unit}" if math.isinf(recovery) else (
            f"back within ±{d['band_deg']:.2f} {unit} in {recovery:.2f} s")  # fmt: skip
        peak = d["worst"]["peak_deg"]["value"]
        text += f"; a {d['torque_nm']:g} N m push ({d['equivalent_pwm']:.1f} PWM): peak {peak:.2f} {unit}, {back}"
    return text


def robustness_markdown(rows: Sequence[Row], requirements: Mapping[str, Requirements] | None = None) -> str:
    """Stability margins (worst over the set, and the scenario of the worst disk margin) and disturbance rejection.

    With ``requirements`` (per axis), a ``required`` row per axis gives the spec's floors and limits first
    (``-`` where none is stated), and a worst value that fails its requirement is in bold.
    """
    head = ["design", "gain up dB", "gain down dB", "phase deg", "delay ms", "disk", "worst disk on", "push peak", "recovery s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    shown: set[str] = set()
    for row in rows:
        block = row.assessment.margins_block()
        if block is None:
            continue
        req = None if requirements is None else requirements.get(row.axis)
        unit = "deg/s" if row.axis == "yaw" else "deg"
        if req is not None and row.axis not in shown:
            shown.add(row.axis)
            lines.append("| " + " | ".join(_md(c) for c in _required_cells(row.axis, req, unit)) + " |")
        w = block["worst"]
        d = row.assessment.disturbance_block()
        peak = "" if d is None else f"{d['worst']['peak_deg']['value']:.2f} {unit}"
        rec = "" if d is None else _fmt(d["worst"]["recovery_time"]["value"])

        def bold(text: str, value: float, name: str, req: Requirements | None = req) -> str:
            floor = 0.0 if req is None else float(getattr(req, name))
            return f"**{text}**" if floor > 0 and value < floor else text

        cells = [
            row.label,
            bold(_db(w["gain_margin_upper_db"]["value"]), w["gain_margin_upper_db"]["value"], "gain_margin_db"),
            bold(_db(w["gain_margin_lower_db"]["value"]), w["gain_margin_lower_db"]["value"], "gain_margin_db"),
            bold(_fmt(w["phase_margin_deg"]["value"], 1), w["phase_margin_deg"]["value"], "phase_margin_deg"),
            bold(_fmt(w["delay_margin_ms"]["value"], 1), w["delay_margin_ms"]["value"], "delay_margin_ms"),
            bold(f"{w['disk_margin']['value']:.3f}", w["disk_margin"]["value"], "disk_margin"),
            w["disk_margin"]["scenario"], peak, rec,
        ]  # fmt: skip
        lines.append("| " + " | ".join(_md(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def _required_cells(axis: str, req: Requirements, unit: str) -> list[str]:
    """The ``required`` row of :func:`robustness_markdown`: the spec's floors (>=) and limits (<=, <) on ``axis``."""

    def floor(v: float, digits: str = "g") -> str:
        return f">= {v:{digits}}" if v > 0 else "-"

    pushed = req.disturbance_torque > 0
    peak = f"<= {req.disturbance_peak_deg:g} {unit}" if pushed and math.isfinite(req.disturbance_peak_deg) else "-"
    rec = f"< {req.disturbance_recovery:g}" if pushed and math.isfinite(req.disturbance_recovery) else "-"
    gm = floor(req.gain_margin_db)
    return [f"required ({axis}, spec)", gm, gm, floor(req.phase_margin_deg), floor(req.delay_margin_ms),
            floor(req.disk_margin), "", peak, rec]  # fmt: skip


def rich_table(rows: Sequence[Row], title: str, *, verbose: bool = True) -> RenderableType:
    """The table for the terminal (80 columns): a row per design and case, then a note per design on what binds.

    Not ``verbose`` (`tune design`'s default): a row per design, its worst case over the set (what passes or fails
    it), and no notes; `tune design --verbose` and `tune evaluate` show the nominal row and the notes too.
    """
    # the title above the table, not its caption: a caption wraps to the table's width, however wide the screen
    table = Table(box=None, padding=(0, 1, 0, 0), header_style="bold underline")
    table.add_column("design", overflow="fold")  # a name longer than the screen folds: it is never cut to "pit…"
    for h in _SHORT:
        table.add_column(h, justify="left" if h in ("case", "pass") else "right", no_wrap=True)
    notes = []
    for row in rows:
        nominal, worst = (cells[2:] for cells in _cells(row))
        if verbose:
            table.add_row(Text(row.label), *nominal)
            table.add_row("", *worst)
        else:
            table.add_row(Text(row.label), *worst)
        notes.append(Text(f"{row.label} ({row.axis} {row.controller}): {verdict_note(row)}"))
        if row.gains:
            notes.append(Text(f"  gains: {row.gains}"))
        if row.assessment.stability is not None:
            notes.append(Text(f"  {robustness_note(row.assessment, row.axis)}"))
    legend = Text("OS overshoot, sse steady-state error, |u| peak demand before the clamp.")
    if not verbose:
        return Group(Text(title), table, legend, *(Text(line) for row in rows if (line := _fails_line(row))))
    head = "What binds (the smallest margin), and where; for a failing design, every requirement it fails:"
    return Group(Text(title), table, legend, Text(head), *notes)


def _fails_line(row: Row) -> str:
    """``pitch-pid.json fails: settling time, gain margin`` for a failing design judged against known requirements."""
    if row.assessment.passed or row.requirements is None:
        return ""
    from tuner.judge.failing import failures, requirement_name

    names = dict.fromkeys(requirement_name(f.requirement) for f in failures(row.assessment, row.requirements))
    return f"{row.label} fails: {', '.join(names)} (--verbose: the values and where)"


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
        lines.append("| " + " | ".join(_md(c) for c in ["", *worst, verdict_note(row)]) + " |")
    return "\n".join(lines) + "\n"
