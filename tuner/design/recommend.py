"""The recommendation rule: per axis, the fastest passing design with margins above stated floors, else the most robust.

The rule, as ``summary.md`` states it:

1. a design is *eligible* if it meets every requirement on every scenario, its worst-case spec margin
   (:attr:`tuner.judge.assess.Assessment.margin`) is at least :data:`SPEC_MARGIN_FLOOR` and its disk
   margin at least :data:`DISK_MARGIN_FLOOR`;
2. the recommended design is the eligible one with the smallest worst-case settling time (ties: the
   larger spec margin);
3. if none is eligible, the most robust: the largest spec margin, passing designs first.

The runner-up is the design the rule would pick without the recommended one, and ``summary.md`` says why it
lost (slower, below a floor, less robust, failing).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tuner.design.tuned import Design

__all__ = ["DISK_MARGIN_FLOOR", "RULE", "SPEC_MARGIN_FLOOR", "Recommendation", "disk_margin", "name", "recommend", "settling"]

SPEC_MARGIN_FLOOR = 0.10
"""Smallest worst-case relative spec margin of an eligible design: 10 % on every requirement and scenario.

The scenarios are the vertices of the box (and the nominals), and the models are fits: the two models of
the paper's pitch axis differ by 6-12 % in their coefficients (Eq. 13-14 against Eq. 15), and a plant inside
the box or a rig that drifted from its fit moves the metrics by a few per cent of their limits. 10 % keeps,
for the paper's spec, settling below 1.8 s, overshoot at most 9 %, |u| at most 45 PWM on every vertex."""

DISK_MARGIN_FLOOR = 0.5
"""Smallest disk margin (balanced, skew 0: python-control's ``disk_margins`` alpha) of an eligible design.

alpha = 0.5 tolerates, at once, a gain change in [0.6, 1.67] (-4.4/+4.4 dB) and a phase change of ±28 deg at
the actuator input: a little below the classical 6 dB / 30 deg pair taken one at a time, because a disk
margin holds for both together."""

RULE = (
    f"the fastest (smallest worst-case settling time) design that passes every requirement on every scenario with a "
    f"worst-case spec margin >= {SPEC_MARGIN_FLOOR:.0%} and a disk margin >= {DISK_MARGIN_FLOOR:g}; "
    "if none does, the most robust (largest worst-case spec margin, passing designs first)"
)


def disk_margin(design: Design) -> float:
    """The design's disk margin, worst over its scenarios, of the sampled loop broken at the actuator input
    (:mod:`tuner.judge.margins`; 0 where the loop is unstable). NaN: not computed (an assessment without margins)."""
    stability = design.assessment.stability
    return math.nan if stability is None else float(np.min(stability.value("disk_margin")))


def settling(design: Design) -> float:
    """Worst-case settling time [s] over the scenarios (inf if any scenario never settles)."""
    value = design.assessment.worst["settling_time"]
    return math.inf if math.isnan(value) else value


@dataclass(frozen=True)
class Recommendation:
    """The recommended design of one axis, the runner-up and why it lost."""

    chosen: Design
    runner_up: Design | None
    eligible: bool  #: the chosen design is above every floor (else it is the most robust fallback)
    why_chosen: str
    why_runner_up_lost: str


def _floors_missed(d: Design) -> list[str]:
    a = d.assessment
    out = []
    if not a.passed:
        out.append(f"fails {a.binding} on {a.binding_scenario}")
    if a.margin < SPEC_MARGIN_FLOOR:
        out.append(f"spec margin {a.margin:+.1%} below the {SPEC_MARGIN_FLOOR:.0%} floor")
    dm = disk_margin(d)
    if not math.isnan(dm) and dm < DISK_MARGIN_FLOOR:
        out.append(f"disk margin {dm:.2f} below the {DISK_MARGIN_FLOOR:g} floor")
    return out


def _order(designs: Sequence[Design]) -> list[Design]:
    """The designs in the rule's order of preference: eligible by speed, then the rest by robustness."""
    eligible = [d for d in designs if not _floors_missed(d)]
    rest = [d for d in designs if _floors_missed(d)]
    eligible.sort(key=lambda d: (settling(d), -d.assessment.margin))
    if eligible:
        rest.sort(key=lambda d: (not d.assessment.passed, settling(d), -d.assessment.margin))
    else:
        rest.sort(key=lambda d: (not d.assessment.passed, -d.assessment.margin))
    return eligible + rest


def name(d: Design) -> str:
    """How the summary names a design: its gain file's stem, with its front index if it is a front point."""
    index = (d.goal or {}).get("front_index")
    return f"{d.axis}-{d.controller}" + (f" front point {index:02d}" if index is not None else "")


def recommend(designs: Sequence[Design]) -> Recommendation:
    """Apply :data:`RULE` to the designs of one axis."""
    ordered = _order(designs)
    chosen = ordered[0]
    runner = ordered[1] if len(ordered) > 1 else None
    eligible = not _floors_missed(chosen)
    if eligible:
        why = (f"the fastest design above the floors: worst-case settling {settling(chosen):.3f} s, "
               f"spec margin {chosen.assessment.margin:+.1%}")  # fmt: skip
    else:
        why = f"no design is above every floor; the most robust: spec margin {chosen.assessment.margin:+.1%}"
    if runner is None:
        lost = "no other design was tuned on this axis"
    else:
        missed = _floors_missed(runner)
        if eligible and not missed:
            lost = f"slower: worst-case settling {settling(runner):.3f} s against {settling(chosen):.3f} s"
        elif eligible:
            lost = "; ".join(missed)
        else:
            lost = f"less robust: spec margin {runner.assessment.margin:+.1%} against {chosen.assessment.margin:+.1%}"
    faster = [d for d in designs if d is not chosen and d.assessment.passed and settling(d) < settling(chosen)]
    if faster and eligible:
        quickest = min(faster, key=settling)
        if quickest is not runner:
            lost += (f"; the fastest passing design, {name(quickest)} ({settling(quickest):.3f} s), "
                     f"{'; '.join(_floors_missed(quickest))}")  # fmt: skip
    return Recommendation(chosen, runner, eligible, why, lost)
