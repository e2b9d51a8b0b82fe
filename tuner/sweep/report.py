"""What a sweep says about one design: yield, yield per requirement, metric quantiles and the worst cases.

A :class:`Tally` is updated chunk by chunk in scenario order and keeps a fixed amount of state
(counts, one :class:`~tuner.sweep.histogram.LogHistogram` per metric, the worst scenario so far),
so a sweep of 10⁶ scenarios needs no more memory than one of 10³.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rich.console import Group
from rich.table import Table
from rich.text import Text

from tuner.judge.metrics import METRICS
from tuner.judge.report import REQUIREMENTS
from tuner.judge.spec import Requirements
from tuner.judge.verdict import STRICT, limits, margins
from tuner.sweep.histogram import LogHistogram
from tuner.sweep.plan import Design
from tuner.sweep.robustness import RobustJudge, draws_of
from tuner.sweep.sampling import PARAMETERS

__all__ = ["QUANTILES", "Tally", "Worst", "meets", "summary_table"]

QUANTILES = (0.01, 0.05, 0.5, 0.95, 0.99)
"""Quantile levels reported for every metric."""


def meets(metrics: NDArray[np.float64], req: Requirements) -> NDArray[np.bool_]:
    """Whether each metric meets its requirement, shape as ``metrics`` (rise and settling strictly)."""
    m = margins(metrics, req)
    return np.asarray(np.where(STRICT, m > 0, m >= 0))


@dataclass
class Worst:
    """The worst scenario of a sweep for one criterion: its number, drawn parameters and metrics.

    ``score`` is what was compared: the smallest relative margin over the requirements (overall),
    or the metric's value (per requirement).
    """

    score: float
    scenario: int = -1
    params: NDArray[np.float64] = field(default_factory=lambda: np.full(len(PARAMETERS), np.nan))
    metrics: NDArray[np.float64] = field(default_factory=lambda: np.full(len(METRICS), np.nan))
    binding: str = ""
    robust: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  #: the robustness values (RobustJudge.names)


def _json_number(v: float) -> float | None:
    """JSON has no inf or nan: they become null (a response that never rose or settled)."""
    return float(v) if math.isfinite(v) else None


class Tally:
    """Running yield, quantiles and worst cases of one design over the scenarios seen so far.

    robust: the design's robustness requirements (:mod:`tuner.sweep.robustness`), judged on every
    scenario beside the step's, or None for the step's alone. ``failing_by`` counts each failing
    scenario once, under the requirement that binds there (its smallest relative margin).
    """

    def __init__(self, design: Design, robust: RobustJudge | None = None) -> None:
        self.design = design
        self.robust = robust
        self.names = (*METRICS, *(robust.names if robust else ()))
        self.samples = 0
        self.passed = 0
        self.passed_each = np.zeros(len(self.names), dtype=np.int64)
        self.passed_robust = 0  #: scenarios meeting every robustness requirement
        self.failing_by = np.zeros(len(self.names), dtype=np.int64)
        self.histograms = [LogHistogram() for _ in METRICS]
        self.worst = Worst(math.inf)
        self.worst_each = [Worst(-math.inf) for _ in METRICS]

    @property
    def yield_(self) -> float:
        """Fraction of the scenarios that meet every requirement."""
        return self.passed / self.samples if self.samples else math.nan

    def update(
        self,
        start: int,
        params: NDArray[np.float64],
        metrics: NDArray[np.float64],
        robust: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> NDArray[np.bool_]:
        """Count scenarios ``start ..`` (params (n, 7), metrics (n, 5)); returns the per-requirement flags (n, 5 + k),
        the step's five then the robustness requirements' (:attr:`names`). ``robust``: the robustness values and
        relative margins (n, k) if the chunk judged them already (:class:`tuner.sweep.simulate.ChunkResult`)."""
        req = self.design.requirements
        # A nan metric (never reached 10 %) is as bad as never: margin -inf, value inf.
        mar = np.nan_to_num(margins(metrics, req), nan=-math.inf)
        ok = meets(metrics, req)
        values = np.zeros((metrics.shape[0], 0))
        if self.robust is not None:
            if robust is None:
                values, rel, strict = self.robust.judge(draws_of(params, start), self.design.space)
            else:
                (values, rel), strict = robust, np.zeros(len(self.robust.names), dtype=bool)
            rel = np.nan_to_num(rel, nan=-math.inf)
            mar = np.concatenate((mar, rel), axis=1)
            ok = np.concatenate((ok, np.where(strict, rel > 0, rel >= 0)), axis=1)
        every = ok.all(axis=1)
        self.samples += metrics.shape[0]
        self.passed += int(np.count_nonzero(every))
        self.passed_each += ok.sum(axis=0)
        self.passed_robust += int(np.count_nonzero(ok[:, len(METRICS) :].all(axis=1)))
        np.add.at(self.failing_by, np.argmin(mar[~every], axis=1), 1)
        for j, h in enumerate(self.histograms):
            h.add(metrics[:, j])
        row = mar.min(axis=1)
        k = int(np.argmin(row))
        if row[k] < self.worst.score:  # strict: the earliest scenario wins a tie, whatever the chunking
            self.worst = Worst(
                float(row[k]), start + k, params[k].copy(), metrics[k].copy(), self.names[int(np.argmin(mar[k]))],
                values[k].copy(),
            )  # fmt: skip
        values = np.nan_to_num(metrics, nan=math.inf, posinf=math.inf)  # inf stays inf (not the largest float)
        for j in range(len(METRICS)):
            k = int(np.argmax(values[:, j]))
            if values[k, j] > self.worst_each[j].score:
                self.worst_each[j] = Worst(float(values[k, j]), start + k, params[k].copy(), metrics[k].copy(), METRICS[j])
        return ok

    def _limits(self) -> list[float]:
        """Each requirement's bound in :attr:`names` order: the step's limits, then the robustness floors and limits."""
        req = self.design.requirements
        return [*(float(v) for v in limits(req)), *(float(getattr(req, n)) for n in self.names[len(METRICS) :])]

    def _parameters(self, params: NDArray[np.float64]) -> dict[str, float]:
        names = list(PARAMETERS)
        if self.design.space.plant.order == 1:
            names[1], names[2] = "(unused)", "pole"
        return {n: float(v) for n, v in zip(names, params, strict=True) if n != "(unused)"}

    def _worst_json(self, w: Worst) -> dict[str, Any]:
        out = {
            "scenario": w.scenario,
            "binding": w.binding,
            "margin": _json_number(w.score) if w is self.worst else None,
            "parameters": self._parameters(w.params),
            "metrics": {m: _json_number(float(v)) for m, v in zip(METRICS, w.metrics, strict=True)},
        }
        if w is self.worst and self.robust is not None and w.robust.size:
            out["robustness"] = {n: _json_number(float(v)) for n, v in zip(self.robust.names, w.robust, strict=True)}
        return out

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (inf and nan as null)."""
        d = self.design
        quantiles: dict[str, dict[str, float | None]] = {}
        for m, h in zip(METRICS, self.histograms, strict=True):
            q = {
                "min": _json_number(h.low),
                **{f"p{round(level * 100):02d}": _json_number(h.quantile(level)) for level in QUANTILES},
            }
            q["max"] = _json_number(h.high)
            quantiles[m] = {**q, "never": h.infinite} if m in ("rise_time", "settling_time") else q
        return {
            "file": d.label,
            "path": d.path,
            "axis": d.axis,
            "controller": d.controller,
            "samples": self.samples,
            "spread": d.space.spread,
            "distribution": d.space.distribution,
            "yield": self.yield_,
            "yield_per_requirement": {m: float(c) / self.samples for m, c in zip(self.names, self.passed_each, strict=True)},
            "yield_robustness": self.passed_robust / self.samples if self.robust is not None else None,
            "failures": self.samples - self.passed,
            "failures_by_binding": {m: int(c) for m, c in zip(self.names, self.failing_by, strict=True) if c},
            "requirements": {m: _json_number(float(v)) for m, v in zip(self.names, self._limits(), strict=True)},
            "quantiles": quantiles,
            "worst": self._worst_json(self.worst),
            "worst_per_requirement": {m: self._worst_json(w) for m, w in zip(METRICS, self.worst_each, strict=True)},
        }


def _percent(v: float | None) -> str:
    return "-" if v is None else f"{v * 100:.2f}"


def _share(v: float) -> str:
    """A yield in percent, five characters at most: ``100`` only when every scenario passed."""
    return "100" if v == 1.0 else f"{min(v * 100, 99.99):.2f}"


def summary_table(summary: dict[str, Any]) -> Group:
    """The sweep for the terminal: per file the yield and the yield per step requirement [%], and of the robustness
    requirements together (``margins``: the stability-margin floors and command noise; each one's in a note where it
    is below 100), then each file's worst case and, where scenarios fail, how many fail on each requirement (the one
    that binds there)."""
    spread = summary["spread"]
    title = (
        f"{summary['mode']} sweep of {summary['samples']} scenarios ({summary['distribution']}, "
        f"spread {'auto' if spread == 'auto' else f'±{spread:g}'}, seed {summary['seed']}"
        f"{', IMU noise' if summary['noise'] else ''}) on rig {summary['rig']['name']}: yield [%], overall and per requirement"
    )
    table = Table(title=title, title_justify="left", box=None, padding=(0, 1), pad_edge=False, header_style="bold underline")
    robust = any(d.get("yield_robustness") is not None for d in summary["designs"])
    for head in ("file", "axis", "spread", "yield", *(_SHORT[m] for m in METRICS), *(("margins",) if robust else ())):
        table.add_column(head, justify="left" if head in ("file", "axis") else "right", no_wrap=head == "file")
    notes = []
    for d in summary["designs"]:
        w = d["worst"]
        spread_text = f"{d['spread']:.3g}" + ("*" if "margin" in d else "")
        each = d["yield_per_requirement"]
        ry = d.get("yield_robustness")
        table.add_row(
            d["file"], d["axis"], spread_text, _share(d["yield"]), *(_share(each[m]) for m in METRICS),
            *((_share(ry) if ry is not None else "-",) if robust else ()),
        )  # fmt: skip
        if ry is not None and ry < 1.0:
            shares = ", ".join(f"{_WORDS.get(m, m)} {_share(v)}" for m, v in each.items() if m not in METRICS and v < 1.0)
            notes.append(f"{d['file']}: yield per robustness requirement [%]: {shares}")
        verb = "fails" if d["failures"] else "binds"
        binds = _WORDS.get(w["binding"], w["binding"])
        notes.append(f"{d['file']}: worst case {binds} {verb} (margin {_percent(w['margin'])} %) on {w['label']}")
        by = d.get("failures_by_binding", {})
        if by:
            counts = ", ".join(
                f"{_WORDS.get(m, m)} {c:,} ({_required(m, d.get('requirements', {}).get(m))})"
                for m, c in sorted(by.items(), key=lambda kv: -kv[1])
            )
            notes.append(f"{d['file']}: {d['failures']:,} of {d['samples']:,} scenarios fail; binding there: {counts}")
        floor = d.get("sensor_floor")
        if floor is not None and by.get("steady_state_error"):
            notes.append(
                f"{d['file']}: the IMU noise alone moves the final window's mean by {floor['steady_state_error']:.2g} % "
                f"of the step (1 sigma; the limit is {floor['limit']:g} %): its steady-state-error failures measure the "
                "sensor as much as the design"
            )
    if any("margin" in d for d in summary["designs"]):
        notes.insert(0, f"* the robustness margin: the largest spread with a yield of at least {summary['threshold']:.1%}")
    return Group(table, *(Text(n) for n in notes))  # Text, not markup: a [bracketed] name stays on screen


def _required(name: str, limit: float | None) -> str:
    """A requirement's bound in words: ``at least 6 dB``, ``below 2 s``."""
    if limit is None:
        return "no limit"
    word = "at least" if name in _FLOORS else "below" if name in ("rise_time", "settling_time") else "at most"
    unit = _UNITS.get(name, "")
    return f"{word} {limit:g}{' ' + unit if unit else ''}"


_SHORT = {
    "rise_time": "rise", "settling_time": "settle", "overshoot": "OS", "steady_state_error": "sse", "peak_u": "|u|",
    "gain_margin_db": "GM", "phase_margin_deg": "PM", "delay_margin_ms": "DM", "disk_margin": "disk",
    "command_noise": "noise",
}  # fmt: skip
_WORDS = {**REQUIREMENTS, "command_noise": "command noise"}
_FLOORS = ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")
_UNITS = {
    "rise_time": "s", "settling_time": "s", "overshoot": "%", "steady_state_error": "%", "peak_u": "PWM",
    "gain_margin_db": "dB", "phase_margin_deg": "deg", "delay_margin_ms": "ms", "command_noise": "PWM RMS",
}  # fmt: skip
