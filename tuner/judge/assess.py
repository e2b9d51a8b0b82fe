"""Assessing one design on a rig's nominal model and its uncertainty set: what gain files predict and `tune evaluate` prints."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plant.rig import Rig
from plant.uncertainty import Scenario, scenarios
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from tuner.judge.evaluator import Evaluation, evaluate, scenario_batch
from tuner.judge.metrics import METRICS
from tuner.judge.spec import Requirements, Spec
from tuner.judge.verdict import margins, passes

__all__ = ["Assessment", "assess", "assess_on", "judged_on"]


@dataclass(frozen=True)
class Assessment:
    """A design's predicted performance.

    ``nominal`` are the metrics on the nominal scenario; ``worst`` the worst value of each metric
    over all scenarios (each may come from a different scenario). ``margin`` is the smallest
    relative margin over requirements and scenarios; ``binding`` names that requirement and
    ``binding_scenario`` the scenario where it binds. ``claims`` holds the checks beyond the scenarios
    that :func:`tuner.design.claim.claimed` adds before a gain file is written (interior plants, command
    noise); ``passed``, ``margin`` and ``binding`` then cover them too.
    """

    nominal: dict[str, float]
    worst: dict[str, float]
    scenarios: int
    nominal_pass: bool
    passed: bool
    margin: float
    binding: str
    binding_scenario: str
    evaluation: Evaluation
    claims: dict[str, Any] = field(default_factory=dict)  #: checks beyond the scenarios (tuner.design.claim), by name

    def predicted(self) -> dict[str, Any]:
        """The ``predicted`` block of a gain file."""
        return {
            "nominal": self.nominal,
            "worst": self.worst,
            "scenarios": self.scenarios,
            "pass": self.passed,
            "nominal_pass": self.nominal_pass,
            "margin": self.margin,
            "binding": {"requirement": self.binding, "scenario": self.binding_scenario},
            **self.claims,
        }


def judged_on(
    gains: ServoGains | ModelFollowingGains | MpcGains,
    cases: list[Scenario],
    req: Requirements,
    sample_time: float,
    *,
    trajectories: bool = False,
) -> Evaluation:
    """The evaluation of one law on ``cases``: the batched evaluator, or for an MPC law its exact twin
    (:func:`tuner.judge.mpc_twin.evaluate_mpc`, whose metrics are the evaluator's)."""
    batch = scenario_batch(cases, sample_time)
    if isinstance(gains, MpcGains):
        from tuner.judge.mpc_twin import evaluate_mpc

        m = gains.matrices(sample_time)
        return evaluate_mpc([m], batch, req.step, req.horizon, req.settling_band, trajectories=trajectories)
    return evaluate([gains], batch, req.step, req.horizon, req.settling_band, trajectories=trajectories)


def assess_on(
    gains: ServoGains | ModelFollowingGains | MpcGains,
    cases: list[Scenario],
    req: Requirements,
    sample_time: float,
    *,
    trajectories: bool = False,
) -> Assessment:
    """Assess ``gains`` on ``cases`` (the first is taken as nominal) against ``req``."""
    ev = judged_on(gains, cases, req, sample_time, trajectories=trajectories)
    m = ev.metrics[0]
    mar = margins(m, req)
    s, j = np.unravel_index(int(np.argmin(mar)), mar.shape)
    ok = passes(m, req)
    return Assessment(
        nominal=dict(zip(METRICS, (float(v) for v in m[0]), strict=True)),
        worst=dict(zip(METRICS, (float(v) for v in m.max(axis=0)), strict=True)),
        scenarios=len(cases),
        nominal_pass=bool(ok[0]),
        passed=bool(ok.all()),
        margin=float(mar[s, j]),
        binding=METRICS[int(j)],
        binding_scenario=cases[int(s)].label,
        evaluation=ev,
    )


def assess(
    gains: ServoGains | ModelFollowingGains | MpcGains,
    rig: Rig,
    axis: str,
    spec: Spec,
    *,
    nominal_only: bool = False,
    trajectories: bool = False,
) -> Assessment:
    """Assess ``gains`` on ``rig``'s ``axis`` over the spec's uncertainty set (or the nominal alone)."""
    cases = scenarios(rig, axis, spec.robustness)
    return assess_on(
        gains, cases[:1] if nominal_only else cases, spec.requirements(axis), rig.sample_time, trajectories=trajectories
    )
