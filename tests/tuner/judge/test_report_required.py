"""summary.md's margins table states what is required, and the summary says how the rule's disk floor differs from the spec's.

The required values are read here from tuner/specs/paper.toml with tomllib; a worst margin below its floor
is in bold, one at or above it is not.
"""

from __future__ import annotations

import tomllib

from plant.rig import load_rig
from runtime.laws import LQRGains, PIDGains
from support import REPO
from tuner.design.job import _two_disk_margins
from tuner.design.recommend import DISK_MARGIN_FLOOR
from tuner.judge.assess import assess
from tuner.judge.report import Row, robustness_markdown
from tuner.judge.spec import load_spec

PAPER = tomllib.loads((REPO / "tuner" / "specs" / "paper.toml").read_text())


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_the_margins_table_has_a_required_row_and_bolds_what_fails() -> None:
    rig, spec = load_rig(), load_spec()
    searched = LQRGains((61.23244689464366, 13.863123292410139), 132.94900559747362).servo(50.0)  # fails its floors
    pid = PIDGains(40.0, 30.0, 8.0).servo(50.0)
    rows = [Row("lqr.json", "pitch", "lqr", assess(searched, rig, "pitch", spec)),
            Row("pid.json", "pitch", "pid", assess(pid, rig, "pitch", spec))]  # fmt: skip
    table = robustness_markdown(rows, {"pitch": spec.requirements("pitch")}).splitlines()
    p = PAPER["pitch"]
    required = _cells(table[2])
    assert required == [
        "required (pitch, spec)", f">= {p['gain_margin_db']:g}", f">= {p['gain_margin_db']:g}",
        f">= {p['phase_margin_deg']:g}", f">= {p['delay_margin_ms']:g}", f">= {p['disk_margin']:g}", "",
        f"<= {p['disturbance_peak_deg']:g} deg", f"< {p['disturbance_recovery']:g}",
    ]  # fmt: skip
    floors = [p["gain_margin_db"], p["gain_margin_db"], p["phase_margin_deg"], p["delay_margin_ms"], p["disk_margin"]]
    for line in table[3:]:
        cells = _cells(line)
        for cell, floor in zip(cells[1:6], floors, strict=True):
            value = float(cell.strip("*"))
            assert cell.startswith("**") == (value < floor), (cells[0], cell, floor)
    lqr = _cells(table[3])
    assert lqr[0] == "lqr.json" and lqr[5].startswith("**")  # its disk margin fails the 0.2 requirement
    assert len(table) == 5  # one required row for the axis, however many designs


def test_the_summary_says_how_the_rules_disk_floor_differs_from_the_requirement() -> None:
    text = _two_disk_margins(load_spec(), ["pitch", "roll", "yaw"])
    assert f"requirement ({PAPER['pitch']['disk_margin']:g};" in text and "decides pass or fail" in text
    assert f"The rule's floor ({DISK_MARGIN_FLOOR:g}) is not a requirement" in text
    assert "\n" not in text
