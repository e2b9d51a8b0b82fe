"""The response-time knob: `tune design --settling T` and `--objective robust|balanced|fast`, per axis and family.

- ``--settling T``: the most robust design meeting every requirement with worst-case settling <= T
  (:class:`tuner.design.goal.Goal` ``settling``). If the search finds none, the family's fastest
  passing design (the ``fast`` goal) is written instead, and the design says plainly that the target
  was not met and how fast the fastest passing one is.
- ``--objective robust``: the largest worst-case spec margin, for every family (today's default of PID/PI, LQR, LQR-FF).
- ``--objective fast``: the smallest worst-case settling with the speed-first margin floors (today's default of
  2-DOF and MPC), for every family.
- ``--objective balanced``: the settling target half-way between the family's fastest passing and most robust
  designs' worst-case settling times (:data:`BALANCED`), so that it is met by construction; three searches.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from plant.rig import Rig
from plant.uncertainty import scenarios
from tuner.design.axis import Design, design
from tuner.design.goal import Goal, check_target, minimum_settling_time
from tuner.design.problem import Problem
from tuner.design.recommend import settling
from tuner.judge.spec import Spec

__all__ = ["BALANCED", "design_to", "promised", "settling_bound"]

BALANCED = 0.5
"""``--objective balanced``'s settling target: fast + 0.5 x (robust - fast) of the family's worst-case settling times."""


def settling_bound(rig: Rig, spec: Spec, axis: str) -> float:
    """The minimum-time bound [s] on ``axis``: no law settles sooner (:func:`tuner.design.goal.minimum_settling_time`)."""
    req = spec.requirements(axis)
    nominal = scenarios(rig, axis, spec.robustness)[0]
    return minimum_settling_time(nominal, req, rig.sample_time, min(rig.u_max, req.u_max))


def check_settling(target: float, rig: Rig, spec: Spec, axes: tuple[str, ...], *, force: bool = False) -> None:
    """Refuse (InputError) a ``--settling`` target that is not positive, below any asked axis's bound or, unless
    ``force``, beyond an asked axis's simulated horizon: a unit slip (``--settling 600`` meant as 600 ms)."""
    from tuner.unit_slip import check_seconds

    check_target(target, axes[0], 0.0)
    for axis in axes:
        bound = settling_bound(rig, spec, axis)
        check_target(target, axis, bound)
        horizon = spec.requirements(axis).horizon
        check_seconds("--settling", target, bound, horizon, force=force,
                      what=f"a worst-case settling target within {axis}'s simulated horizon")  # fmt: skip


def design_to(
    rig: Rig, spec: Spec, axis: str, controller: str, *, settling_target: float | None = None, objective: str | None = None,
    seed: int = 0, nominal_only: bool = False, progress: Callable[[str], None] | None = None, effort: float = 1.0,
    problem: Problem | None = None,
) -> Design:  # fmt: skip
    """The design of one family for a settling target [s] or an ``--objective`` preset; its ``goal`` says what was met.

    ``effort`` scales each search's budget (:func:`tuner.design.axis.design`).
    """
    run: dict[str, Any] = dict(seed=seed, nominal_only=nominal_only, progress=progress, effort=effort, problem=problem)
    if objective in ("robust", "fast"):
        d = design(rig, spec, axis, controller, goal=Goal("robust" if objective == "robust" else "fast"), **run)
        return dataclasses.replace(d, goal={"objective": objective, "met": d.assessment.passed})
    if objective == "balanced":
        fast = design(rig, spec, axis, controller, goal=Goal("fast"), **run)
        robust = design(rig, spec, axis, controller, goal=Goal("robust"), **run)
        if not (fast.assessment.passed and robust.assessment.passed):
            best = max((fast, robust), key=lambda d: (d.assessment.passed, d.assessment.margin))
            return dataclasses.replace(best, goal={"objective": "balanced", "met": False,
                                                   "note": "no passing design to balance: the best one by margin"})  # fmt: skip
        target = settling(fast) + BALANCED * (settling(robust) - settling(fast))
        d = _to_target(rig, spec, axis, controller, target, fallback=fast, run=run)
        goal = dict(d.goal or {})
        return dataclasses.replace(d, goal={"objective": "balanced", **goal})
    assert settling_target is not None
    return _to_target(rig, spec, axis, controller, settling_target, fallback=None, run=run)


def _to_target(
    rig: Rig, spec: Spec, axis: str, controller: str, target: float, *, fallback: Design | None, run: dict[str, Any]
) -> Design:
    d = design(rig, spec, axis, controller, goal=Goal("settling", target), **run)
    if _meets(d, target):
        return dataclasses.replace(d, goal={"settling_target": target, "met": True})
    fast = fallback or design(rig, spec, axis, controller, goal=Goal("fast"), **run)
    if _meets(fast, target):
        return dataclasses.replace(fast, goal={"settling_target": target, "met": True})
    if fast.assessment.passed:
        a = fast.assessment
        note = (f"cannot meet worst-case settling <= {target:.3g} s with every requirement on every scenario: the fastest "
                f"passing {controller} found settles in {settling(fast):.3f} s worst case, and is the one written; its "
                f"tightest requirement, which a faster design breaks first: {a.binding.replace('_', ' ')} (margin "
                f"{100 * a.margin:+.1f} %) on {a.binding_scenario}")  # fmt: skip
        return dataclasses.replace(fast, goal={"settling_target": target, "met": False, "note": note})
    best = max((d, fast), key=lambda x: (x.assessment.passed, x.assessment.margin))
    note = (f"cannot meet worst-case settling <= {target:.3g} s: no {controller} design found passes every requirement "
            "on every scenario; the best one by margin is written")  # fmt: skip
    return dataclasses.replace(best, goal={"settling_target": target, "met": False, "note": note})


def _meets(d: Design, target: float) -> bool:
    return d.assessment.passed and settling(d) <= target


def promised(goal: dict[str, Any]) -> Goal:
    """The promise a knob's design makes (:mod:`tuner.design.promise`), from its ``goal`` block: a settling target
    (``--settling T``, or the target ``balanced`` resolved to), else ``fast`` or ``robust``."""
    if "settling_target" in goal:
        return Goal("settling", float(goal["settling_target"]))
    return Goal("fast") if goal.get("objective") == "fast" else Goal("robust")
