"""What a recommendation costs and what it misses, in words: the lines `tune design` and ``summary.md`` give under it.

The rule (:mod:`tuner.design.recommend`) ranks by settling time above its floors; it does not look at how much of the
actuator's authority the choice uses or how much sensor noise it puts on the motors. :func:`verdict` says, for one
axis's recommendation (issue 23):

- when no design passes: that none is recommended, which design is the least-failing one and by what measure, and
  every requirement it fails (:func:`tuner.judge.failing.failures`);
- when the choice passes but misses a rule floor: which floor, by how much, and which judged designs meet it;
- always (:func:`cost`): the choice's worst peak |u| over the judged scenarios against the spec's limit, and its worst
  command noise against the spec's limit, beside the quietest passing design judged with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from tuner.design.recommend import FALLBACK, Recommendation, misses, name, settling
from tuner.design.tuned import Design
from tuner.judge.failing import failures, failures_text
from tuner.judge.spec import Requirements

__all__ = ["cost", "floors_note", "headline", "met_by", "summary_lines", "verdict"]


def _noise(d: Design) -> float:
    """Worst command noise [PWM RMS] over the scenarios (NaN: not judged)."""
    block = d.assessment.claims.get("command_noise")
    return math.nan if not block else float(block["worst"])


def cost(d: Design, req: Requirements, others: Sequence[Design] = ()) -> str:
    """``d``'s authority and noise: ``peak |u| 49.3 of 50 PWM (99 %, worst of 66 scenarios, on ...); command noise 1.69
    PWM RMS, limit 2.5 (68 %; the quietest passing design judged here, pitch-pid, 0.06)``.

    The limit of |u| is the spec's ``u_max``; where the axis states none, the rule's cap (``peak_u_cap``).
    """
    a = d.assessment
    peaks = np.asarray(a.evaluation.metrics[0], dtype=float)[:, 4]
    s = int(np.argmax(np.nan_to_num(peaks, nan=np.inf)))
    where = a.labels[s] if s < len(a.labels) else str(s)
    limit, kind = (req.u_max, "") if math.isfinite(req.u_max) else (req.peak_u_cap, " (the rule's cap: the spec sets no limit)")
    used = float(peaks[s])
    text = (f"peak |u| {used:.1f} of {limit:g} PWM{kind} ({used / limit:.0%}, worst of {a.scenarios} scenarios, on "
            f"{where})")  # fmt: skip
    noise = _noise(d)
    if math.isnan(noise):
        return text + "; command noise not judged"
    if math.isfinite(req.command_noise):
        text += f"; command noise {noise:.3g} PWM RMS, limit {req.command_noise:g} ({noise / req.command_noise:.0%}"
    else:
        text += f"; command noise {noise:.3g} PWM RMS (the spec sets no limit"
    quiet = [o for o in others if o.assessment.passed and not math.isnan(_noise(o))]
    quietest = min(quiet, key=_noise, default=None)
    if quietest is not None and quietest is not d and _noise(quietest) < noise:
        text += f"; the quietest passing design judged here, {name(quietest)}, {_noise(quietest):.3g}"
    return text + ")"


def floors_note(r: Recommendation, designs: Sequence[Design], req: Requirements) -> str:
    """The rule's floors a passing choice misses, each with how far short and the judged designs that meet it ("" for
    none): ``misses the rule's disk margin floor: disk margin 0.202 below the 0.5 floor (0.298 short); met by pitch-mpc
    (passes, worst-case settling 0.800 s)``."""
    if not r.chosen.assessment.passed:
        return ""
    missed = misses(r.chosen, req)
    parts = []
    for floor in FALLBACK:
        if floor not in missed:
            continue
        meet = [d for d in designs if d is not r.chosen and d.assessment.passed and floor not in misses(d, req)]
        meet.sort(key=settling)
        who = ("met by " + ", ".join(f"{name(d)} (passes, worst-case settling {settling(d):.3f} s)" for d in meet)
               if meet else "no design judged here meets it")  # fmt: skip
        parts.append(f"misses the rule's {'caps' if floor == 'caps' else floor + ' floor'}: {missed[floor]}; {who}")
    return "; ".join(parts)


def met_by(missed: Design, designs: Sequence[Design], target: float) -> str:
    """For a design that missed ``--settling target`` [s]: which other designs of its axis judged in the run meet it
    (passing, worst-case settling <= target), or that none does and whether other families were tuned."""
    others = [d for d in designs if d.axis == missed.axis and d is not missed]
    meet = sorted((d for d in others if d.assessment.passed and settling(d) <= target), key=settling)
    if meet:
        return "met in this run by " + ", ".join(f"{name(d)} ({settling(d):.3f} s worst case)" for d in meet)
    if not others:
        return f"no other family was tuned on {missed.axis} in this run (--controller all tunes every family)"
    return f"no design tuned on {missed.axis} in this run meets it"


def headline(r: Recommendation) -> str:
    """One axis's recommendation in a few words: ``recommended pitch-lqr-ff.json passes``, or, when no design passes,
    ``NO DESIGN PASSES; the best failing design is pitch-lqr-ff.json (largest worst-case spec margin, -272.8 %),
    written but not recommended``."""
    d = r.chosen
    file = f"{d.axis}-{d.controller}.json"
    if d.assessment.passed:
        return f"recommended {file} passes"
    return (f"NO DESIGN PASSES; the best failing design is {file} (largest worst-case spec margin, "
            f"{100 * d.assessment.margin:+.1f} %), written but not recommended")  # fmt: skip


def verdict(r: Recommendation, designs: Sequence[Design], req: Requirements) -> list[str]:
    """The sentences under one axis's :func:`headline`: what a failing choice fails (every requirement), or the rule
    floors a passing one misses; then what it costs (:func:`cost`)."""
    d = r.chosen
    lines = []
    if not d.assessment.passed:
        lines.append(f"it {failures_text(failures(d.assessment, req))}")
    else:
        note = floors_note(r, designs, req)
        if note:
            lines.append(f"it passes the spec but {note}")
    lines.append(f"costs: {cost(d, req, designs)}")
    return lines


def summary_lines(axis: str, r: Recommendation, designs: Sequence[Design], req: Requirements, binding: str) -> list[str]:
    """``summary.md``'s entry of one axis under "Recommended": the verdict, every failure or missed floor, the cost and
    the runner-up; ``binding`` is the chosen design's binding note (:func:`tuner.judge.report.binding_note`)."""
    d = r.chosen
    file = f"`{d.axis}-{d.controller}.json`"
    if d.assessment.passed:
        lines = [f"- **{axis}**: {file} passes on every scenario: {binding}; {r.why_chosen}."]
    else:
        lines = [f"- **{axis}**: **no design meets the spec; none is recommended.** The best failing design, {file}, is "
                 f"written (recommended.txt lists it; `tune deploy` refuses it without --force): the least-failing by "
                 f"worst-case spec margin ({d.assessment.margin:+.1%}, its smallest relative margin over every requirement "
                 "and scenario)."]  # fmt: skip
    lines += [f"  {line[0].upper()}{line[1:]}." for line in verdict(r, designs, req)]
    if r.runner_up is not None:
        lines.append(f"  Runner-up `{name(r.runner_up)}`, lost: {r.why_runner_up_lost}.")
    return lines
