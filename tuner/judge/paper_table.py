"""The paper's measured Table 3 beside the model's predictions, and the model-rig gaps beyond :data:`GAP_FACTOR`.

Ahmad & Fareed (2024) measured each of their hand-tuned designs on the physical rig (Table 3: rise time,
settling time, overshoot, acceptable). `tune evaluate` judges the same designs (``tuner/examples/``) on the
rig's models; where a file's gains are the paper's design for its axis and family, the measured values are
printed beside the nominal prediction, and a metric the model predicts more than :data:`GAP_FACTOR` times off
the measured one, either way, is flagged: there the model the designs are judged on does not describe the rig
they ran on (the yaw PI: 38.7 % overshoot and 0.36 s rise predicted, 5 % and 4 s measured).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from tuner.judge.report import Row

__all__ = ["GAP_FACTOR", "MEASURED", "Measured", "gaps", "measured_for", "paper_table", "table_3_markdown"]

GAP_FACTOR = 4.0
"""A predicted metric more than this many times the measured one, or less than its 1/GAP_FACTOR, is a model-rig gap.

Table 3's figures have one significant figure (0.2 s may be 0.15-0.25 s, a factor of 1.7 between its ends), and
the model is judged on a ±20 % set: 4 is well beyond what rounding and the set explain."""

OVERSHOOT_FLOOR = 1.0
"""Overshoots [%] are compared from this floor up (0 % against 2 % is no gap of a factor of infinity)."""


@dataclass(frozen=True)
class Measured:
    """One row of Table 3: rise [s], settling [s], overshoot [%] on the rig, and whether the paper found it acceptable."""

    axis: str
    controller: str
    rise_time: float
    settling_time: float
    overshoot: float
    acceptable: bool
    example: str  #: the gain file of this design in tuner/examples/


MEASURED = (
    Measured("pitch", "pid", 2.0, 3.0, 17.0, False, "paper-pid-pitch.json"),
    Measured("pitch", "lqr", 2.5, 3.0, 2.0, False, "paper-lqr-pitch.json"),
    Measured("pitch", "lqr-ff", 0.3, 1.0, 2.0, True, "paper-lqr-ff-pitch.json"),
    Measured("roll", "pid", 2.0, 3.0, 5.0, False, "paper-pid-roll.json"),
    Measured("roll", "lqr", 3.5, 4.0, 2.0, False, "paper-lqr-roll.json"),
    Measured("roll", "lqr-ff", 0.2, 1.0, 5.0, True, "paper-lqr-ff-roll.json"),
    Measured("yaw", "pi", 4.0, 8.0, 5.0, True, "paper-pi-yaw.json"),
)
"""Table 3 of the paper (measured on the rig), row by row."""


def _example_gains(name: str) -> object:
    return json.loads((resources.files("tuner") / "examples" / name).read_text(encoding="utf-8"))["gains"]


def measured_for(axis: str, controller: str, gains: object) -> Measured | None:
    """The Table 3 row of the paper's design with exactly these ``gains`` on ``axis`` and ``controller``, if any."""
    for m in MEASURED:
        if (m.axis, m.controller) == (axis, controller) and _example_gains(m.example) == gains:
            return m
    return None


def _ratio(predicted: float, measured: float) -> float:
    return predicted / measured if measured > 0 else math.inf


def gaps(nominal: dict[str, float], m: Measured) -> list[str]:
    """Each metric whose nominal prediction is beyond :data:`GAP_FACTOR` of the measured one, in words."""
    out = []
    pairs = (
        ("rise", nominal["rise_time"], m.rise_time),
        ("settling", nominal["settling_time"], m.settling_time),
        ("overshoot", max(nominal["overshoot"], OVERSHOOT_FLOOR), max(m.overshoot, OVERSHOOT_FLOOR)),
    )
    for name, predicted, measured in pairs:
        r = _ratio(predicted, measured)
        if r > GAP_FACTOR:
            out.append(f"{name} {r:.3g}x the rig's" if name == "overshoot" else f"{name} {r:.3g}x slower")
        elif r < 1.0 / GAP_FACTOR:
            out.append(f"{name} {1 / r:.3g}x below the rig's" if name == "overshoot" else f"{name} {1 / r:.3g}x faster")
    return out


def _cell(predicted: float, measured: float, digits: int) -> str:
    shown = "never" if math.isinf(predicted) else f"{predicted:.{digits}f}"
    return f"{shown} ({measured:g})"


def paper_table(rows: Sequence[Row], gains: Sequence[object]) -> RenderableType | None:
    """The paper's designs among ``rows`` (``gains`` their files' gains, in order): predicted (measured) per metric, the
    paper's verdict, the model-rig gaps; None when no row is one of the paper's designs."""
    table = Table(box=None, padding=(0, 1, 0, 0), header_style="bold underline")
    table.add_column("design", overflow="fold")
    for h in ("rise s", "settle s", "OS %", "rig ok"):
        table.add_column(h, justify="right", no_wrap=True)
    table.add_column("model-rig gap (beyond " + f"{GAP_FACTOR:g}x)", overflow="fold")
    found = 0
    for row, g in zip(rows, gains, strict=True):
        m = measured_for(row.axis, row.controller, g)
        if m is None:
            continue
        found += 1
        n = row.assessment.nominal
        flagged = gaps(n, m)
        table.add_row(
            Text(row.label), _cell(n["rise_time"], m.rise_time, 2), _cell(n["settling_time"], m.settling_time, 2),
            _cell(n["overshoot"], m.overshoot, 1), "yes" if m.acceptable else "no",
            "GAP: " + ", ".join(flagged) if flagged else "",
        )  # fmt: skip
    if not found:
        return None
    head = Text("The paper's designs, nominal model prediction (in brackets: measured on the rig, the paper's Table 3):")
    note = Text(
        f"A GAP is a metric predicted more than {GAP_FACTOR:g}x off the rig's, either way: there the model does not "
        "describe the rig the paper ran on, and neither does a design's prediction on it."
    )
    return Group(head, table, note)


def table_3_markdown() -> str:
    """Table 3 as a Markdown table (summary.md quotes it for the paper rig)."""
    lines = ["| axis | controller | rise s | settling s | overshoot % | acceptable |", "|---|---|---|---|---|---|"]
    for m in MEASURED:
        lines.append(f"| {m.axis} | {m.controller.upper()} | {m.rise_time:g} | {m.settling_time:g} | {m.overshoot:g} | "
                     f"{'yes' if m.acceptable else 'no'} |")  # fmt: skip
    return "\n".join(lines) + "\n"
