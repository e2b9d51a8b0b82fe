"""A front's note adds up: the designs on it and those dropped (failing, dominated) are the designs searched.

When no design of a family passes, its front is its most robust failing design, which is kept, so it is
not also counted among the failing ones dropped (the trial's "1 of 2 designs on the front (2 failing dropped)").
"""

from __future__ import annotations

import re

import numpy as np

from plant.rig import load_rig
from support import REPO, SMALL_SET
from tuner.design.front import trace_front
from tuner.judge.spec import spec_from_text

STEP_AND_FLOORS = (REPO / "tuner" / "specs" / "paper.toml").read_text().split("[robustness]")[0]
UNREACHABLE = (
    STEP_AND_FLOORS.replace("gain_margin_db = 6.0", "gain_margin_db = 60.0")
    + SMALL_SET
)
"""The paper's requirements with a 60 dB gain-margin floor (a loop gain of 1/1000 of itself), on the identified
model's 8 vertices and nominal: no attitude design meets it, so every design a front searches fails."""


def test_a_front_whose_designs_all_fail_counts_what_it_kept_once() -> None:
    spec = spec_from_text(UNREACHABLE, "unreachable.toml")
    assert spec.requirements("pitch").gain_margin_db == 60.0
    front = trace_front(load_rig(), spec, "pitch", "lqr", 3, effort=0.25)
    assert not any(d.assessment.passed for d in front.points)
    # the margin-aware search trades the unreachable floor against the step, so which requirement binds varies;
    # the floor itself is missed on some scenario, whatever binds
    kept_design = front.points[0].assessment
    assert len(front.points) == 1 and kept_design.stability is not None
    gain_margin = np.minimum(kept_design.stability.gain_margin_upper_db, kept_design.stability.gain_margin_lower_db)
    assert gain_margin.min() < 60.0
    assert len(front.points) + sum(front.dropped.values()) == front.searched
    note = front.note()
    kept, searched = map(int, re.search(r"(\d+) of (\d+) designs on the front", note).groups())
    dropped = sum(int(n) for n in re.findall(r"(\d+) (?:failing|dominated)", note))
    assert kept + dropped == searched == front.searched, note
    assert "none of them passes: the front is the most robust failing one" in note
