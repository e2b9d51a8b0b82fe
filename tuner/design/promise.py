"""What a search promises, kept over every design its run judged: fast is fastest, robust undominated, a target met if it can be.

A search is local: ``--objective fast`` can end slower in the worst case than the family's robust search (issue 19:
a "fast" pitch PID at 2.04 s that fails, where the default search found a passing one at 1.91 s), and a robust
search can end below a design another search of the same run found (the yaw PI: front point 02 had more spec
margin and settled sooner). The promises are about the gain file, not about one search, so they are kept over
every design the run judged, claimed (interior plants and command noise included), for any family:

- ``fast``: the passing design with the smallest worst-case settling time (ties: the larger spec margin);
- ``robust``: the passing design with the largest spec margin (ties: the faster), which nothing judged dominates;
- ``settling T``: among the passing designs with worst-case settling <= T, the most robust; if none meets T,
  the fastest passing one, said so;
- in every case, a failing design is written only if the run judged no passing one (then, for ``fast``, the fastest;
  otherwise the one with the largest spec margin).

:func:`kept` returns the asked design when it keeps the promise, else the one that does, with ``goal["note"]``
saying which search it came from and why.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

from plant.rig import Rig
from tuner.design.axis import design
from tuner.design.claim import claimed
from tuner.design.goal import Goal, goal_for
from tuner.design.problem import Problem
from tuner.design.recommend import settling
from tuner.design.tuned import Design
from tuner.design.worst_case import tune_robustly
from tuner.judge.spec import Spec

__all__ = ["default_design", "dominates", "kept", "undominated"]


def dominates(a: Design, b: Design) -> bool:
    """Whether ``a`` passes and is at least as robust (spec margin) and as fast (worst settling) as ``b``, one strictly."""
    if not a.assessment.passed:
        return False
    ma, mb, sa, sb = a.assessment.margin, b.assessment.margin, settling(a), settling(b)
    return ma >= mb and sa <= sb and (ma > mb or sa < sb)


def undominated(d: Design, judged: Sequence[Design]) -> bool:
    """Whether no design of ``judged`` dominates ``d`` (:func:`dominates`)."""
    return not any(dominates(o, d) for o in judged if o is not d)


def _robust_key(d: Design) -> tuple[bool, float, float]:
    return (d.assessment.passed, d.assessment.margin, -settling(d))


def _pick(goal: Goal, judged: Sequence[Design]) -> tuple[Design, bool]:
    """The design the promise of ``goal`` names among ``judged``, and whether it meets the goal."""
    passing = [d for d in judged if d.assessment.passed]
    if not passing:  # fast: still the fastest (never slower than the default); else the largest margin
        if goal.kind == "fast":
            return min(judged, key=lambda d: (settling(d), -d.assessment.margin)), False
        return max(judged, key=_robust_key), False
    if goal.kind == "fast":
        return min(passing, key=lambda d: (settling(d), -d.assessment.margin)), True
    if goal.kind == "settling":
        meeting = [d for d in passing if settling(d) <= goal.target]
        if meeting:
            return max(meeting, key=_robust_key), True
        return min(passing, key=lambda d: (settling(d), -d.assessment.margin)), False
    return max(passing, key=_robust_key), True


def _source(d: Design) -> str:
    g = d.goal or {}
    if "objective" in g:
        return f"the --objective {g['objective']} search"
    if "settling_target" in g:
        return f"the --settling {g['settling_target']:.3g} search"
    return "the default search (what `tune design` without the option writes)"


def kept(asked: Design, judged: Sequence[Design], goal: Goal) -> Design:
    """The design that keeps ``goal``'s promise among ``judged`` (which holds ``asked``), its ``goal`` block updated.

    ``asked`` is the design the asked search returned; every design must have been claimed (:func:`claimed`).
    """
    chosen, met = _pick(goal, judged)
    block = dict(asked.goal or {})
    block["met"] = met
    if chosen is asked or (settling(chosen) == settling(asked) and chosen.assessment.margin == asked.assessment.margin):
        block.pop("note", None)  # the search's own note judged before the claims: said again from the claimed verdict
        if not met:
            block["note"] = _unmet(goal, chosen)
        return dataclasses.replace(asked, goal=block)
    a = asked.assessment
    why = (f"{_source(asked)} ended at a design that fails ({a.binding} on {a.binding_scenario})" if not a.passed else
           f"{_source(asked)} ended at worst-case settling {settling(asked):.3f} s, spec margin {a.margin:+.1%}")  # fmt: skip
    block["note"] = (
        f"{why}; {_source(chosen)} of this run judged a design that keeps the promise better (worst-case settling "
        f"{settling(chosen):.3f} s, spec margin {chosen.assessment.margin:+.1%}), and it is the one written"
        + ("" if met else f"; {_unmet(goal, chosen)}")
    )
    return dataclasses.replace(chosen, goal=block)


def _unmet(goal: Goal, d: Design) -> str:
    if not d.assessment.passed:
        return "no design this run judged passes every requirement on every scenario: the most robust one is written"
    if goal.kind == "settling" and not math.isinf(goal.target):
        return (f"cannot meet worst-case settling <= {goal.target:.3g} s with every requirement on every scenario: the "
                f"fastest passing {d.controller} found settles in {settling(d):.3f} s worst case, and is the one "
                "written")  # fmt: skip
    return "goal not met"


def default_design(
    rig: Rig, spec: Spec, axis: str, controller: str, *, seed: int = 0, nominal_only: bool = False,
    progress: Callable[[str], None] | None = None, effort: float = 1.0, problem: Problem | None = None,
) -> Design:  # fmt: skip
    """The design `tune design` writes for a family without an option, claimed: its default search, kept as a promise.

    The default search of a robust-first family (:data:`tuner.design.goal.DEFAULT_FAST` names the others) is the
    robust one with the interior worst-case loop (:func:`tuner.design.worst_case.tune_robustly`); its fast search runs
    beside it, and where that found a passing design with a larger spec margin (a local search can: the yaw PI's did),
    that one is written (the robust promise over both, :func:`kept`), said in the design's ``parameters``. The same
    value for the same seed in every run, so that a knob's or a front's comparison with "the default" is with it.
    """
    run: dict[str, Any] = dict(seed=seed, nominal_only=nominal_only, progress=progress, problem=problem)
    robust = claimed(tune_robustly(rig, spec, axis, controller, effort=effort, **run), rig, spec, problem)
    if goal_for(controller, None).kind != "robust":
        return robust
    fast = claimed(design(rig, spec, axis, controller, goal=Goal("fast"), effort=effort, **run), rig, spec, problem)
    chosen, _ = _pick(Goal("robust"), [robust, fast])
    if chosen is robust:
        return robust
    why = (f"the fast search's design has the larger spec margin ({fast.assessment.margin:+.1%} against "
           f"{robust.assessment.margin:+.1%}, worst-case settling {settling(fast):.3f} s against {settling(robust):.3f} s): "
           "the robust promise over both searches writes it")  # fmt: skip
    return dataclasses.replace(fast, parameters={**fast.parameters, "promise": why}, goal=None)
