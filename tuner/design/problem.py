"""One design problem, built once per job: the rig, the spec, and each axis's scenario set and uncertainty box.

Every room of a design job takes the scenarios and the box of an axis from here instead of rebuilding them from the
raw rig and spec (do-mpc's ``model`` object, systune's ``genss``: the problem is one value passed down). Built in the
job's process and pickled once to each worker with the searches that need it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from plant.rig import Rig
from plant.uncertainty import Scenario, judged_spreads, robustness_for, scenarios
from tuner.design.interior import Box, box
from tuner.judge.spec import Spec

__all__ = ["Problem", "uncertainty_set"]


@dataclass(frozen=True)
class Problem:
    """The rig, the spec, and per axis the scenario set (:func:`plant.uncertainty.scenarios`) and box
    (:func:`tuner.design.interior.box`) every design of the job is searched and judged on."""

    rig: Rig
    spec: Spec
    cases: dict[str, tuple[Scenario, ...]]
    boxes: dict[str, Box]
    uncertainty: dict[str, dict[str, Any]]  #: per axis, the gain files' ``design.uncertainty_set`` (:func:`uncertainty_set`)

    @classmethod
    def build(cls, rig: Rig, spec: Spec, axes: Sequence[str]) -> Problem:
        """The problem of ``axes`` (each built once)."""
        axes = list(dict.fromkeys(axes))
        return cls(
            rig, spec, {a: tuple(scenarios(rig, a, spec.robustness)) for a in axes},
            {a: box(rig, a, spec.robustness) for a in axes}, {a: uncertainty_set(rig, spec, a) for a in axes},
        )  # fmt: skip

    def scenarios(self, axis: str) -> list[Scenario]:
        """The scenario set of ``axis``, the nominal first."""
        return list(self.cases[axis]) if axis in self.cases else scenarios(self.rig, axis, self.spec.robustness)

    def same_plants(self, axis: str, other: str) -> bool:
        """Whether ``axis`` poses ``other``'s problem plant for plant: the same scenarios (but for their axis), the same
        box and the same uncertainty set (the paper rig's roll and pitch, §3.1), so that a law judged on one is judged
        on the other (both axes built in this problem)."""
        mine, theirs = self.cases.get(axis), self.cases.get(other)
        if mine is None or theirs is None or len(mine) != len(theirs):
            return False
        same_cases = all(dataclasses.replace(b, axis=axis) == a for a, b in zip(mine, theirs, strict=True))
        return (same_cases and dataclasses.replace(self.boxes[other], axis=axis) == self.boxes[axis]
                and self.uncertainty[axis] == self.uncertainty[other])  # fmt: skip

    def box(self, axis: str) -> Box:
        """The uncertainty box of ``axis``."""
        return self.boxes[axis] if axis in self.boxes else box(self.rig, axis, self.spec.robustness)


def uncertainty_set(rig: Rig, spec: Spec, axis: str) -> dict[str, Any]:
    """The robustness the scenarios were built from, with the spec's and the rig file's range of each coefficient."""
    rob = robustness_for(rig, axis, spec.robustness)
    out: dict[str, Any] = {f.name: getattr(rob, f.name) for f in dataclasses.fields(rob)}
    spreads = judged_spreads(rig, axis, spec.robustness)
    out["rule"] = "each coefficient's spread is the wider of the spec's and the rig file's identified one (their union)"
    out["spreads_from"] = {s.name: s.source for s in spreads}
    out["spec_spreads"] = {s.name: s.spec for s in spreads}
    out["identified_spreads"] = {s.name: {"value": s.identified, "table": s.table} for s in spreads if s.identified is not None}
    return out
