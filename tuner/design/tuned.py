"""A tuned design: the gains of one family on one axis and everything its gain file records about how they were found.

Its own module so that every family's design function (:mod:`tuner.design.axis`, :mod:`tuner.design.mpc_design`, and
any new one) returns it without importing another family's search.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.uncertainty import Scenario
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.judge.assess import Assessment

__all__ = ["Design"]


@dataclass(frozen=True)
class Design:
    """A tuned design and everything a gain file records about how it was found."""

    axis: str
    controller: str
    gains: dict[str, Any]
    parameters: dict[str, Any]  #: Q and R where the family uses them
    servo: ServoGains | ModelFollowingGains | MpcGains | RobustFfGains  #: the law as it runs
    assessment: Assessment
    certificate: dict[str, Any]
    method: str
    stages: list[dict[str, Any]]  #: score after each stage
    simulations: int  #: step responses simulated
    wall_time: float  #: [s]
    seed: int
    cases: list[Scenario]
    reused_from: str | None = None  #: the axis whose search produced these gains, if not this one
    goal: dict[str, Any] | None = None  #: the asked goal and whether it was met (``tune design --settling/--objective``)
    theta: NDArray[np.float64] | None = None  #: the searched parameters it came from (a warm start for a front's next point)
