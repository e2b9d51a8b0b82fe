"""Assessing one design on a rig's nominal model and its uncertainty set: what gain files predict and `tune evaluate` prints."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plant.rig import Rig
from plant.uncertainty import Scenario, scenarios
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.judge.disturbance import DisturbanceResponse, input_per_torque, reject
from tuner.judge.evaluator import Evaluation, ScenarioBatch, evaluate, scenario_batch
from tuner.judge.linear_law import linear_law
from tuner.judge.margins import LoopMargins, loop_margins, worst_margins
from tuner.judge.metrics import METRICS
from tuner.judge.robust_verdict import robust_margins
from tuner.judge.spec import Requirements, Spec
from tuner.judge.verdict import STRICT, margins

__all__ = ["Assessment", "assess", "assess_on", "judged_on"]


@dataclass(frozen=True)
class Assessment:
    """A design's predicted performance.

    ``nominal`` are the metrics on the nominal scenario; ``worst`` the worst value of each metric
    over all scenarios (each may come from a different scenario). ``margin`` is the smallest
    relative margin over requirements and scenarios; ``binding`` names that requirement and
    ``binding_scenario`` the scenario where it binds. The requirements are the step's and any
    robustness ones of the spec (:mod:`tuner.judge.robust_verdict`): ``stability`` holds every
    scenario's stability margins (:mod:`tuner.judge.margins`), ``disturbance`` the torque step's
    response when the spec asks for one, and ``labels`` the scenarios' names. ``claims`` holds the checks
    beyond the scenarios that :func:`tuner.design.claim.claimed` adds before a gain file is written (interior
    plants, command noise); ``passed``, ``margin`` and ``binding`` then cover them too.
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
    stability: LoopMargins | None = None
    disturbance: DisturbanceResponse | None = None
    disturbance_pwm: float = 0.0  #: the steady command that cancels the torque [PWM]
    labels: tuple[str, ...] = ()

    def margins_block(self) -> dict[str, Any] | None:
        """The ``margins`` block of a gain file (worst over the set, with the scenario), or None."""
        return None if self.stability is None else worst_margins(self.stability, self.labels)

    def disturbance_block(self) -> dict[str, Any] | None:
        """The ``disturbance`` block of a gain file, or None when the spec asks for no torque step."""
        return None if self.disturbance is None else self.disturbance.block(self.labels, self.disturbance_pwm)

    def predicted(self) -> dict[str, Any]:
        """The ``predicted`` block of a gain file."""
        robust = {k: v for k, v in (("margins", self.margins_block()), ("disturbance", self.disturbance_block())) if v}
        return {
            "nominal": self.nominal,
            "worst": self.worst,
            "scenarios": self.scenarios,
            "pass": self.passed,
            "nominal_pass": self.nominal_pass,
            "margin": self.margin,
            "binding": {"requirement": self.binding, "scenario": self.binding_scenario},
            **robust,
            **self.claims,
        }


def judged_on(
    gains: ServoGains | ModelFollowingGains | MpcGains | RobustFfGains,
    cases: list[Scenario],
    req: Requirements,
    sample_time: float,
    *,
    trajectories: bool = False,
    batch: ScenarioBatch | None = None,
) -> Evaluation:
    """The evaluation of one law on ``cases``: the batched evaluator, or for an MPC law its exact twin
    (:func:`tuner.judge.mpc_twin.evaluate_mpc`, whose metrics are the evaluator's; a robust-ff law its twin,
    :func:`tuner.judge.robust_ff_twin.evaluate_robust_ff`); ``batch`` the cases packed."""
    batch = scenario_batch(cases, sample_time) if batch is None else batch
    if isinstance(gains, MpcGains):
        from tuner.judge.mpc_twin import evaluate_mpc

        m = gains.matrices(sample_time)
        return evaluate_mpc([m], batch, req.step, req.horizon, req.settling_band, trajectories=trajectories)
    if isinstance(gains, RobustFfGains):
        from tuner.judge.robust_ff_twin import evaluate_robust_ff

        return evaluate_robust_ff([gains], batch, req.step, req.horizon, req.settling_band, trajectories=trajectories)
    return evaluate([gains], batch, req.step, req.horizon, req.settling_band, trajectories=trajectories)


def assess_on(
    gains: ServoGains | ModelFollowingGains | MpcGains | RobustFfGains,
    cases: list[Scenario],
    req: Requirements,
    sample_time: float,
    *,
    trajectories: bool = False,
    rig: Rig | None = None,
) -> Assessment:
    """Assess ``gains`` on ``cases`` (the first is taken as nominal) against ``req``.

    The torque-to-plant-input gain of a disturbance test is ``rig``'s (:func:`plant.uncertainty.torque_input`), else
    the scenarios' own (:attr:`plant.uncertainty.Scenario.torque_input`, set by :func:`plant.uncertainty.scenarios`).
    """
    batch = scenario_batch(cases, sample_time)  # discretised once for the step, the margins and the push
    ev = judged_on(gains, cases, req, sample_time, trajectories=trajectories, batch=batch)
    m = ev.metrics[0]
    stability = loop_margins(linear_law(gains, sample_time), batch)
    disturbance, pwm = None, 0.0
    if req.disturbance_torque > 0:
        axis = cases[0].axis
        per_torque = input_per_torque(rig, axis) if rig is not None else cases[0].torque_input
        if per_torque is None:
            raise TypeError("a disturbance test needs the rig or scenarios that know their torque input")
        band = math.radians(req.disturbance_band_deg) if req.disturbance_band_deg > 0 else req.settling_band * req.step
        disturbance = reject(gains, cases, sample_time, req.disturbance_torque, per_torque, band, req.horizon, batch=batch)
        pwm = req.disturbance_torque * per_torque / cases[0].actuator.gain
    names, extra, extra_strict = robust_margins(req, stability, disturbance)
    mar = np.concatenate((margins(m, req), extra), axis=1)
    strict = np.concatenate((STRICT, extra_strict))
    ok = np.all(np.where(strict, mar > 0, mar >= 0), axis=1)
    every = (*METRICS, *names)
    s, j = np.unravel_index(int(np.argmin(mar)), mar.shape)
    return Assessment(
        nominal=dict(zip(METRICS, (float(v) for v in m[0]), strict=True)),
        worst=dict(zip(METRICS, (float(v) for v in m.max(axis=0)), strict=True)),
        scenarios=len(cases),
        nominal_pass=bool(ok[0]),
        passed=bool(ok.all()),
        margin=float(mar[s, j]),
        binding=every[int(j)],
        binding_scenario=cases[int(s)].label,
        evaluation=ev,
        stability=stability,
        disturbance=disturbance,
        disturbance_pwm=pwm,
        labels=tuple(c.label for c in cases),
    )


def assess(
    gains: ServoGains | ModelFollowingGains | MpcGains | RobustFfGains,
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
        gains, cases[:1] if nominal_only else cases, spec.requirements(axis), rig.sample_time, trajectories=trajectories,
        rig=rig,
    )  # fmt: skip
