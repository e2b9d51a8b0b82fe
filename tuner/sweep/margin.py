"""The robustness margin: yield against spread, and by bisection the largest spread that keeps the yield at a threshold.

The same scenario numbers (the same uniforms) are drawn at every spread, so yield against spread is
a smooth, nearly monotone curve of the design alone, and its bisection compares like with like.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tuner.sweep.engine import Engine
from tuner.sweep.plan import Plan
from tuner.sweep.report import Tally
from tuner.sweep.robustness import robust_judge
from tuner.sweep.sampling import Draws, Space, draw
from tuner.sweep.simulate import score

__all__ = ["MAX_SPREAD", "TOLERANCE", "Margin", "bisection_steps", "curve", "find_margin", "yields"]

MAX_SPREAD = 0.95
"""Largest spread searched: factors stay at 0.05 or above, so every plant stays a plant."""

TOLERANCE = 0.005
"""Bisection stops when the bracket is this narrow (half a percent of spread)."""


@dataclass(frozen=True)
class Margin:
    """Result of :func:`find_margin`.

    spread: the largest spread found with yield >= threshold (0 if even the nominal spread fails,
    :data:`MAX_SPREAD` if that still holds: ``bounded`` is then False); yield_at: the yield there;
    trace: every ``(spread, yield)`` evaluated, in order.
    """

    spread: float
    threshold: float
    yield_at: float
    trace: tuple[tuple[float, float], ...]
    bounded: bool


def yields(plan: Plan, engine: Engine, on_chunk: Callable[[int], None] | None = None) -> NDArray[np.float64]:
    """Fraction of the plan's scenarios on which each design meets every requirement (the robustness ones too,
    :mod:`tuner.sweep.robustness`)."""
    tallies = [Tally(d, robust_judge(d, plan)) for d in plan.designs]
    for chunk in engine.map(plan, plan.chunks()):
        for i, t in enumerate(tallies):
            t.update(chunk.start, chunk.params[i], chunk.metrics[i], None if chunk.robust is None else chunk.robust[i])
        if on_chunk is not None:
            on_chunk(chunk.stop - chunk.start)
    return np.array([t.passed for t in tallies], dtype=np.float64) / plan.samples


def find_margin(plan: Plan, index: int, threshold: float, engine: Engine, on_step: Callable[[int], None] | None = None) -> Margin:
    """Bisect the spread of design ``index`` for the largest one whose yield is at least ``threshold``.

    Every step is a sweep of ``plan.samples`` scenarios; ``on_step`` is called with the scenarios done.
    """
    trace: list[tuple[float, float]] = []

    def at(spread: float) -> float:
        y = float(yields(plan.only(index, spread=spread), engine, on_step)[0])
        trace.append((spread, y))
        return y

    lo_yield = at(0.0)
    if lo_yield < threshold:
        return Margin(0.0, threshold, lo_yield, tuple(trace), True)
    hi_yield = at(MAX_SPREAD)
    if hi_yield >= threshold:
        return Margin(MAX_SPREAD, threshold, hi_yield, tuple(trace), False)
    lo, hi = 0.0, MAX_SPREAD
    while hi - lo > TOLERANCE:
        mid = 0.5 * (lo + hi)
        y = at(mid)
        if y >= threshold:
            lo, lo_yield = mid, y
        else:
            hi = mid
    return Margin(lo, threshold, lo_yield, tuple(trace), True)


def bisection_steps() -> int:
    """Sweeps :func:`find_margin` runs at most (for a progress bar)."""
    return 2 + int(np.ceil(np.log2(MAX_SPREAD / TOLERANCE)))


def curve(plan: Plan, spreads: NDArray[np.float64], samples: int) -> NDArray[np.float64]:
    """Yield of every design (columns) at each spread (rows), on the first ``samples`` scenarios.

    The scenarios of every spread are simulated as one batch per axis in this process: a small,
    fixed amount of work, which a batch makes cheap on the nonlinear path too.
    """
    out = np.empty((len(spreads), len(plan.designs)))
    groups: dict[Space, list[int]] = {}
    for i, d in enumerate(plan.designs):
        groups.setdefault(dataclasses.replace(d.space, spread=0.0), []).append(i)
    for space, members in groups.items():
        draws = Draws.joined([draw(dataclasses.replace(space, spread=float(s)), plan.seed, 0, samples) for s in spreads])
        metrics = score(plan, [plan.designs[i] for i in members], draws).metrics
        table = draws.table()
        for c, i in enumerate(members):
            ok = Tally(plan.designs[i], robust_judge(plan.designs[i], plan)).update(0, table, metrics[c]).all(axis=1)
            out[:, i] = ok.reshape(len(spreads), samples).mean(axis=1)
    return out
