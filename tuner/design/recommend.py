"""The recommendation rule: per axis, the fastest passing design above stated floors; below them, said which floor failed.

The rule, as ``summary.md`` states it (:data:`RULE`):

1. a design is *eligible* if it meets every requirement on every scenario, its worst-case spec margin
   (:attr:`tuner.judge.assess.Assessment.margin`) is at least :data:`SPEC_MARGIN_FLOOR`, its disk
   margin at least :data:`DISK_MARGIN_FLOOR`, and, where the spec states no overshoot or effort limit for the axis
   (the paper's yaw has no overshoot limit), its worst overshoot and peak |u| are within the rule's caps
   (:attr:`tuner.judge.spec.Requirements.overshoot_cap`, default 20 %; ``peak_u_cap``, default 50 PWM; both
   settable per axis in the spec file);
2. the recommended design is the eligible one with the smallest worst-case settling time (ties: the
   larger spec margin);
3. if none is eligible, the floors are given up one at a time in the order of :data:`FALLBACK` (the spec margin's
   first, the disk margin's last: a loop's tolerance of gain and phase at once is the rule's safety floor), and the
   fastest passing design above the floors left is recommended, saying which floor it misses; if no design passes,
   none is recommended: the one with the largest spec margin (the least-failing) is written, named as failing.

The runner-up is the design the rule would pick without the recommended one, and ``summary.md`` says why it
lost (slower, below a floor, failing, failing further).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tuner.design.tuned import Design
from tuner.judge.spec import Requirements

__all__ = [
    "DISK_MARGIN_FLOOR", "FALLBACK", "RULE", "SPEC_MARGIN_FLOOR", "Recommendation", "disk_margin", "misses", "name",
    "recommend", "settling",
]  # fmt: skip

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

FALLBACK = ("spec margin", "caps", "disk margin")
"""The order in which the rule gives up its floors when no passing design is above all of them (module docstring)."""

RULE = (
    f"the fastest (smallest worst-case settling time) design that passes every requirement on every scenario with a "
    f"worst-case spec margin >= {SPEC_MARGIN_FLOOR:.0%}, a disk margin >= {DISK_MARGIN_FLOOR:g} and, where the spec "
    "states no overshoot or peak |u| limit for the axis, its worst overshoot and peak |u| within the rule's caps; if "
    "none does, the floors are given up in this order until one does: the spec margin's, the caps, the disk margin's "
    "(the recommendation then says which floor it misses); if no design passes, none is recommended: the least-failing "
    "design (the largest worst-case spec margin) is written and named as failing, with every requirement it fails"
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
    eligible: bool  #: the chosen design is above every floor (else a fallback: below a floor, or failing)
    why_chosen: str
    why_runner_up_lost: str


def misses(d: Design, req: Requirements | None = None) -> dict[str, str]:
    """The rule's floors ``d`` misses, by :data:`FALLBACK` name, in words with how far short ({} for none)."""
    a = d.assessment
    out: dict[str, str] = {}
    if a.margin < SPEC_MARGIN_FLOOR:
        out["spec margin"] = (f"spec margin {a.margin:+.1%} below the {SPEC_MARGIN_FLOOR:.0%} floor "
                              f"({100 * (SPEC_MARGIN_FLOOR - a.margin):.1f} points short)")  # fmt: skip
    caps = []
    if req is not None and math.isinf(req.overshoot) and a.worst["overshoot"] > req.overshoot_cap:
        caps.append(f"worst overshoot {a.worst['overshoot']:.1f} % above the rule's {req.overshoot_cap:g} % cap (the spec "
                    "sets no overshoot limit on this axis)")  # fmt: skip
    if req is not None and math.isinf(req.u_max) and a.worst["peak_u"] > req.peak_u_cap:
        caps.append(f"peak |u| {a.worst['peak_u']:.1f} PWM above the rule's {req.peak_u_cap:g} PWM cap")
    if caps:
        out["caps"] = "; ".join(caps)
    dm = disk_margin(d)
    if not math.isnan(dm) and dm < DISK_MARGIN_FLOOR:
        out["disk margin"] = f"disk margin {dm:.3f} below the {DISK_MARGIN_FLOOR:g} floor ({DISK_MARGIN_FLOOR - dm:.3f} short)"
    return out


def _floors_missed(d: Design, req: Requirements | None = None) -> list[str]:
    a = d.assessment
    fails = [] if a.passed else [f"fails {a.binding} on {a.binding_scenario}"]
    return fails + list(misses(d, req).values())


def _given_up(designs: Sequence[Design], req: Requirements | None) -> tuple[str, ...]:
    """The floors the rule gives up (:data:`FALLBACK`, in order) before some passing design meets the rest."""
    passing = [d for d in designs if d.assessment.passed]
    for k in range(len(FALLBACK) + 1):
        dropped = FALLBACK[:k]
        if any(set(misses(d, req)) <= set(dropped) for d in passing):
            return dropped
    return FALLBACK


def _order(designs: Sequence[Design], req: Requirements | None) -> tuple[list[Design], tuple[str, ...]]:
    """The designs in the rule's order of preference, and the floors given up to rank the first."""
    dropped = _given_up(designs, req)
    ok = [d for d in designs if d.assessment.passed and set(misses(d, req)) <= set(dropped)]
    rest = [d for d in designs if d not in ok]
    ok.sort(key=lambda d: (settling(d), -d.assessment.margin))
    rest.sort(key=lambda d: (not d.assessment.passed, len(_floors_missed(d, req)), settling(d), -d.assessment.margin))
    if not ok:
        rest.sort(key=lambda d: (not d.assessment.passed, -d.assessment.margin))
    return ok + rest, dropped


def name(d: Design) -> str:
    """How the summary names a design: its gain file's stem, with its front index if it is a front point."""
    index = (d.goal or {}).get("front_index")
    return f"{d.axis}-{d.controller}" + (f" front point {index:02d}" if index is not None else "")


def recommend(designs: Sequence[Design], req: Requirements | None = None) -> Recommendation:
    """Apply :data:`RULE` to the designs of one axis, whose requirements ``req`` give the rule's caps (None: no caps)."""
    ordered, dropped = _order(designs, req)
    chosen = ordered[0]
    runner = ordered[1] if len(ordered) > 1 else None
    eligible = not _floors_missed(chosen, req)
    if eligible:
        why = (f"the fastest design above the floors: worst-case settling {settling(chosen):.3f} s, "
               f"spec margin {chosen.assessment.margin:+.1%}")  # fmt: skip
    elif chosen.assessment.passed:
        why = (f"no passing design is above every floor; with the {', '.join(dropped)} floor{'s' if len(dropped) > 1 else ''} "
               f"given up (the rule's fallback order), the fastest: worst-case settling {settling(chosen):.3f} s, which "
               f"misses {'; '.join(misses(chosen, req).values())}")  # fmt: skip
    else:
        why = (f"no design passes, so none is recommended; this is the least-failing one by worst-case spec margin "
               f"({chosen.assessment.margin:+.1%}, its smallest relative margin over every requirement and scenario)")
    if runner is None:
        lost = "no other design was tuned on this axis"
    else:
        missed = _floors_missed(runner, req)
        if not missed or (runner.assessment.passed and set(misses(runner, req)) <= set(dropped)):
            lost = f"slower: worst-case settling {settling(runner):.3f} s against {settling(chosen):.3f} s"
        elif chosen.assessment.passed:
            lost = "; ".join(missed)
        else:
            lost = f"fails further: spec margin {runner.assessment.margin:+.1%} against {chosen.assessment.margin:+.1%}"
    faster = [d for d in designs if d is not chosen and d.assessment.passed and settling(d) < settling(chosen)]
    if faster and chosen.assessment.passed:
        quickest = min(faster, key=settling)
        if quickest is not runner:
            lost += (f"; the fastest passing design, {name(quickest)} ({settling(quickest):.3f} s), "
                     f"{'; '.join(_floors_missed(quickest, req))}")  # fmt: skip
    return Recommendation(chosen, runner, eligible, why, lost)
