"""Runaway: the measured response against the prediction made before arming, and the rig's yaw-rate ceiling.

A loop that diverges from what its design predicts (a motor spinning the other way, an axis wired
backwards, a rig far outside the uncertainty set the design was judged on) is stopped before it
runs away. Two checks, either of which is the fault ``runaway`` (:data:`runtime.safety.FAULTS`):

- **Divergence from the prediction.** Before arming, the deploy judges every gain file afresh on the
  rig's uncertainty set (:mod:`tuner.deploy.validate`); from those responses it makes, for this run's
  references, the *tube* of every scenario's predicted response (:class:`Tube`: at each tick the
  lowest and the highest of them, by superposition of each scenario's step response). While the
  profile plays, an axis whose measured output (the angle the law uses, or the yaw rate) lies more
  than :data:`MARGIN` outside its tube for :data:`HOLD` without a break has run away.
- **The yaw-rate ceiling.** Whatever the prediction, a yaw rate beyond the rig's ceiling
  (:attr:`runtime.safety.SafetyLimits.yaw_rate_ceiling`; a rig file's ``[safety] yaw_rate_ceiling``,
  else 120 deg/s) on any sample while the motors spin is a runaway at once: the rig's yaw is free,
  and nothing else stops it (pitch and roll have the ±35° envelope).

The bound and the time are chosen (docs/decisions.md, issue 20) so that the rig's IMU noise, the
nonlinear simulator's terms (``sin``, coupling, per-motor saturation), the complementary filter and
the firmware HIL stay far inside them, while a reversed yaw (which saturates at ±50 PWM and would run
to some 440 deg/s) is stopped below 180 deg/s. Times are the loop's own, so a tick the machine did not
schedule neither counts for nor against a divergence.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["HOLD", "MARGIN", "RunawayWatch", "Tube", "over_ceiling"]

MARGIN = {"pitch": math.radians(5.0), "roll": math.radians(5.0), "yaw": math.radians(15.0)}
"""How far outside its tube an axis may be [rad, yaw rad/s]: half the default spec's step (10 deg, 30 deg/s)."""

HOLD = 0.1
"""How long an axis must stay beyond :data:`MARGIN` to be a runaway [s]: ten samples at 100 Hz."""


@dataclass(frozen=True)
class Tube:
    """The range of an axis's predicted responses over the uncertainty set, one value per tick of the run.

    ``lower`` and ``upper`` [rad, yaw rad/s] are indexed by the tick counted from the profile's start;
    beyond their end the last value holds. ``margin`` is how far outside the measured output may be.
    """

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    margin: float

    def outside(self, n: int, y: float) -> float:
        """How far ``y`` lies beyond the tube widened by the margin at tick ``n``; 0 inside (a non-finite ``y``: inf)."""
        if not math.isfinite(y):
            return math.inf
        k = min(max(n, 0), self.lower.size - 1)
        lo, hi = float(self.lower[k]) - self.margin, float(self.upper[k]) + self.margin
        return max(lo - y, y - hi, 0.0)


class RunawayWatch:
    """The divergence check over a run: per axis its tube, and since when it has been outside.

    Parameters
    ----------
    tubes : per axis with a prediction, its tube
    hold : how long a divergence must last to be a runaway [s]
    """

    def __init__(self, tubes: Mapping[str, Tube], hold: float = HOLD) -> None:
        self.tubes = dict(tubes)
        self.hold = hold
        self._since: dict[str, float] = {}

    def check(self, now: float, n: int, measured: Mapping[str, float]) -> str | None:
        """A complaint if an axis has been outside its tube for ``hold`` by ``now`` [s]; ``n`` is the run's tick."""
        for axis, tube in self.tubes.items():
            y = measured[axis]
            beyond = tube.outside(n, y)
            if beyond <= 0.0:
                self._since.pop(axis, None)
                continue
            since = self._since.setdefault(axis, now)
            if now - since >= self.hold - 1e-9:
                unit, scale = ("deg/s", "rate ") if axis == "yaw" else ("deg", "")
                k = min(max(n, 0), tube.lower.size - 1)
                return (f"{axis} {scale}{math.degrees(y):.1f} {unit} for {(now - since) * 1e3:.0f} ms outside the predicted "
                        f"{math.degrees(tube.lower[k]):.1f}..{math.degrees(tube.upper[k]):.1f} {unit} "
                        f"(± {math.degrees(tube.margin):g} {unit}): the loop diverges from its design")  # fmt: skip
        return None

    def reset(self) -> None:
        """Forget every divergence (a new run)."""
        self._since.clear()


def over_ceiling(yaw_rate: float, ceiling: float) -> str | None:
    """A complaint if ``|yaw_rate|`` [rad/s] exceeds the rig's ``ceiling`` [rad/s]."""
    if abs(yaw_rate) > ceiling:
        return f"yaw rate {math.degrees(yaw_rate):.0f} deg/s beyond the rig's ceiling ±{math.degrees(ceiling):.0f} deg/s"
    return None
