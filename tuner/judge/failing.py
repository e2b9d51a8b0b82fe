"""Every requirement a design fails, not only the one that binds: what a failing verdict names (issue 23).

An :class:`tuner.judge.assess.Assessment` keeps its smallest relative margin and the requirement where it is
smallest (``binding``); a design that misses its settling time by 270 % and its gain margin by 80 % names the settling
time only. :func:`failures` lists each requirement that fails on some scenario, with its worst value, the scenario
where it is worst and its bound, worst margin first: the step's five metrics (:func:`tuner.judge.verdict.margins`),
the spec's robustness requirements (:func:`tuner.judge.robust_verdict.robust_margins`), and the checks beyond the
scenarios that :func:`tuner.design.claim.claimed` adds (interior plants, command noise). It recomputes the margins
from what the assessment holds, by the judge's own functions, so it names exactly what made ``passed`` false.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tuner.judge.assess import Assessment
from tuner.judge.metrics import METRICS
from tuner.judge.robust_verdict import ROBUST_REQUIREMENTS, ROBUST_UNITS, robust_bound, robust_margins
from tuner.judge.spec import Requirements
from tuner.judge.verdict import STRICT, limits, margins

__all__ = ["METRIC_UNITS", "Failure", "failures", "failures_text", "requirement_name"]

METRIC_UNITS = {"rise_time": "s", "settling_time": "s", "overshoot": "%", "steady_state_error": "%", "peak_u": "PWM"}
"""The unit of each step metric (:data:`tuner.judge.metrics.METRICS`)."""

_NAMES = {
    "rise_time": "rise time", "settling_time": "settling time", "overshoot": "overshoot",
    "steady_state_error": "steady-state error", "peak_u": "peak |u|", **ROBUST_REQUIREMENTS,
    "command_noise": "command noise", "interior": "interior plants",
}  # fmt: skip


def requirement_name(key: str) -> str:
    """A requirement as a sentence names it: ``settling_time`` -> ``settling time``, ``command_noise`` -> ``command noise``."""
    return _NAMES.get(key, key.replace("_", " "))


@dataclass(frozen=True)
class Failure:
    """One requirement a design fails: its worst value over the scenarios, where, and the bound it misses."""

    requirement: str  #: the gain file's key: a metric (``settling_time``), a robustness requirement, or a claim's
    margin: float  #: the worst relative margin over the scenarios (< 0, or 0 for a strict bound met at equality)
    scenario: str  #: the scenario (or interior plant) where it is worst
    value: str  #: the value there with its unit, e.g. ``1.118 s``, ``2.49 dB``, ``never``
    bound: str  #: what is required, e.g. ``below 0.3 s``, ``at least 12 dB`` ("" where the value says it: interior plants)

    def sentence(self) -> str:
        """``gain margin 2.49 dB, required at least 12 dB (margin -79.2 %), on identified nominal tau=0.1s delay=1``."""
        margin = f"margin {100 * self.margin:+.1f} %"
        required = f", required {self.bound}" if self.bound else ""
        return f"{requirement_name(self.requirement)} {self.value}{required} ({margin}), on {self.scenario}"

    def as_dict(self) -> dict[str, Any]:
        """The gain file's ``predicted.failing`` entry."""
        return {"requirement": self.requirement, "margin": self.margin, "scenario": self.scenario, "value": self.value,
                "bound": self.bound}  # fmt: skip


def _shown(value: float, unit: str) -> str:
    if math.isnan(value):
        return "diverged"
    if math.isinf(value):
        return "never" if value > 0 else "-inf"
    return f"{value:.4g}" + (f" {unit}" if unit else "")


def _failing_columns(mar: np.ndarray, strict: np.ndarray) -> list[int]:
    ok = np.where(strict, mar > 0, mar >= 0)
    return [int(j) for j in np.flatnonzero(~ok.all(axis=0))]


def failures(a: Assessment, req: Requirements) -> list[Failure]:
    """Every requirement ``a`` fails on some scenario (or beyond them), worst margin first; [] if it passes.

    ``req`` are the requirements ``a`` was judged against. A design judged failing whose margins here all hold (a
    check outside the requirements, e.g. the MPC's OSQP re-check) is named by its binding requirement, so a failing
    verdict never lists nothing.
    """
    labels = a.labels or tuple(str(i) for i in range(a.scenarios))
    out: list[Failure] = []
    metrics = np.asarray(a.evaluation.metrics[0], dtype=float)
    step = margins(metrics, req)
    lim = limits(req)
    for j in _failing_columns(step, STRICT):
        s = int(np.argmin(np.nan_to_num(step[:, j], nan=-np.inf)))
        unit = METRIC_UNITS[METRICS[j]]
        bound = f"{'below' if STRICT[j] else 'at most'} {lim[j]:g} {unit}"
        out.append(Failure(METRICS[j], float(step[s, j]), labels[s], _shown(float(metrics[s, j]), unit), bound))
    if a.stability is not None:
        names, extra, strict = robust_margins(req, a.stability, a.disturbance)
        for j in _failing_columns(extra, strict):
            s = int(np.argmin(np.nan_to_num(extra[:, j], nan=-np.inf)))
            value, bound = robust_bound(names[j], req, a.stability, a.disturbance, s)
            out.append(Failure(names[j], float(extra[s, j]), labels[s], _shown(value, ROBUST_UNITS[names[j]]), bound))
    out += _claim_failures(a.claims, req)
    if not a.passed and not out:
        out.append(Failure(a.binding, a.margin, a.binding_scenario, "see the gain file", "every requirement"))
    return sorted(out, key=lambda f: f.margin)


def _claim_failures(claims: dict[str, Any], req: Requirements) -> list[Failure]:
    """The interior plants' and the command noise's failures (:func:`tuner.design.claim.claimed`'s blocks)."""
    out = []
    interior = claims.get("interior")
    if interior and not interior.get("pass", True):
        where = interior.get("binding", {})
        name = _NAMES.get(where.get("requirement", ""), where.get("requirement", ""))
        value = f"{interior['failures']} of {interior['plants']} random plants inside the box fail, the worst its {name}"
        out.append(Failure("interior", float(interior["margin"]), f"interior {where.get('plant', '')}", value, ""))
    noise = claims.get("command_noise")
    if noise and not noise.get("pass", True):
        unstable = noise.get("unstable_with_the_filter") or []
        value = (f"unstable with the complementary filter on {len(unstable)} scenario{'s' if len(unstable) > 1 else ''}"
                 if unstable else _shown(float(noise["worst"]), "PWM RMS"))  # fmt: skip
        bound = f"at most {req.command_noise:g} PWM RMS" if math.isfinite(req.command_noise) else "a stable loop"
        out.append(Failure("command_noise", float(noise["margin"]), str(noise["scenario"]), value, bound))
    return out


def failures_text(found: Sequence[Failure]) -> str:
    """The failures in one line: ``fails N requirements: a; b; c`` (``fails settling time ...`` for one)."""
    if not found:
        return "fails nothing"
    head = "fails " if len(found) == 1 else f"fails {len(found)} requirements: "
    return head + "; ".join(f.sentence() for f in found)
