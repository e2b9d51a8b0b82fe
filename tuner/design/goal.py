"""What a design search aims for: the most robust design, the fastest, or the most robust under a settling target.

Speed against robustness, as the user chooses it (issue 11):

- ``robust``: the largest worst-case spec margin (:data:`tuner.design.objective.OBJECTIVE`), today's default
  of the PID/PI and LQR families;
- ``fast``: the smallest worst-case settling time among the designs that meet every requirement with a
  margin floor (:data:`tuner.design.objective.SPEED_OBJECTIVE`; the MPC's own,
  :func:`tuner.design.mpc_search.speed_score`), today's default of the 2-DOF and MPC families;
- ``settling T``: the hard goal "worst-case settling time <= T on every scenario", and among the designs
  that meet it, the largest worst-case spec margin (:func:`settling_score`), as systune minimises its
  soft goal subject to hard goals.

:func:`minimum_settling_time` is the bound below which no law can settle (bang-bang through the nominal
model), so that a target below it is refused as bad input before any search.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from plant.errors import InputError
from plant.uncertainty import Scenario
from tuner.judge.spec import Requirements

__all__ = [
    "DEFAULT_FAST", "OBJECTIVES", "Goal", "Score", "check_target", "goal_for", "minimum_settling_time", "settling_objective",
    "settling_score",
]  # fmt: skip

Score = Callable[[NDArray[np.float64], Requirements], NDArray[np.float64]]

OBJECTIVES = ("robust", "balanced", "fast")
"""The presets of ``tune design --objective``; ``balanced`` is resolved per family (:data:`tuner.design.knob.BALANCED`)."""

DEFAULT_FAST = frozenset({"2dof", "mpc", "robust-ff"})
"""Families whose search without a goal is speed first (as before issue 11); the others' is ``robust``."""


@dataclass(frozen=True)
class Goal:
    """One search goal: ``robust``, ``fast`` or ``settling`` (then ``target`` [s] is the worst-case settling limit)."""

    kind: Literal["robust", "fast", "settling"]
    target: float = math.inf  #: [s], the hard goal on the worst-case settling time (kind "settling")

    def describe(self) -> str:
        """The goal in words, for gain files and summaries."""
        if self.kind == "settling":
            return (f"hard goal: worst-case settling time <= {self.target:.3g} s on every scenario; among the designs "
                    "meeting it and every requirement, the largest worst-case relative spec margin")  # fmt: skip
        return {"robust": "the largest worst-case relative spec margin", "fast": "the smallest worst-case settling time "
                "among designs meeting every requirement with a margin floor"}[self.kind]  # fmt: skip


def goal_for(controller: str, goal: Goal | None) -> Goal:
    """The goal a family's search pursues: ``goal``, or without one its default (before issue 11)."""
    if goal is not None:
        return goal
    return Goal("fast") if controller in DEFAULT_FAST else Goal("robust")


def settling_score(metrics: NDArray[np.float64], req: Requirements, *, target: float, base: Score) -> NDArray[np.float64]:
    """Scores (C,) of metrics (C, S, 5) under the hard goal "worst settling <= target" [s]; higher is better.

    A candidate that meets the goal scores ``base`` (the max-min relative spec margin,
    :func:`tuner.design.objective.score`); one that misses it scores below -1, by how far it misses
    (``(target - worst settling) / target``) and by its spec margin if that is negative, so that a
    search that has not met the goal yet is led toward it. The settling time is the one in ``metrics``:
    the search's guarded settling (:data:`tuner.design.search.SEARCH_BAND`), which is never shorter than
    the plain one that gain files report.
    """
    soft = base(metrics, req)
    settle = np.nan_to_num(metrics[..., 1], nan=1e6, posinf=1e6).max(axis=1)
    hard = (target - settle) / target
    return np.asarray(np.where(hard >= 0.0, soft, np.minimum(soft, 0.0) - 1.0 + np.maximum(hard, -10.0)), dtype=np.float64)


def settling_objective(target: float, base: Score) -> Score:
    """:func:`settling_score` with its target [s] and base score bound, as a search's objective."""
    return functools.partial(settling_score, target=target, base=base)


def minimum_settling_time(case: Scenario, req: Requirements, sample_time: float, u_max: float) -> float:
    """A lower bound [s] on the settling time of any law with ``|u| <= u_max`` on the sampled loop of ``case``.

    From rest, ``y[k] = sum_j h[k - j] u[j]`` with ``h`` the impulse response of the ZOH plant with its
    actuator lag and computational delay, so no input sequence within ``|u| <= u_max`` (bang-bang with
    the sign of ``h`` is the one that attains it) brings ``y[k]`` beyond ``reach[k] = u_max sum_{j<k} |h[j]|``.
    The response cannot settle before it first reaches the band's near edge ``(1 - band) r``; the bound is
    that first crossing of ``reach``, interpolated between samples as :mod:`tuner.judge.metrics` interpolates
    (conservative: ``y`` is below ``reach`` at both ends of the interval). inf if ``reach`` never gets there
    within the horizon.
    """
    d = case.discrete(sample_time)
    n = round(req.horizon / sample_time) + 1
    level = (1.0 - req.settling_band) * abs(req.step)
    h = np.zeros(n)
    x = d.gamma.copy()
    for k in range(d.delay + 1, n):  # u[0] first moves y at sample delay + 1
        h[k] = float(d.cy @ x)
        x = d.phi @ x
    reach = u_max * np.cumsum(np.abs(h))
    above = np.nonzero(reach >= level)[0]
    if above.size == 0:
        return math.inf
    k = int(above[0])
    if k == 0:
        return 0.0
    return float((k - 1 + (level - reach[k - 1]) / (reach[k] - reach[k - 1])) * sample_time)


def check_target(target: float, axis: str, bound: float, option: str = "--settling") -> None:
    """Refuse (InputError) a settling target [s] that is not positive, or below ``axis``'s minimum-time ``bound`` [s]."""
    if not (target > 0.0 and math.isfinite(target)):
        raise InputError("option", option, target, "a worst-case settling time in s, > 0")
    if target < bound:
        raise InputError(
            "option", option, target,
            f"a worst-case settling time of at least {bound:.3f} s on {axis}: no law within |u| <= u_max settles sooner "
            "(bang-bang through the nominal model with its actuator lag and delay reaches the band no earlier)",
        )  # fmt: skip
