"""The tuner's objective: the largest worst-case spec margin, then the fastest worst-case settling.

``score = min over scenarios and requirements of the relative margin (limit - value)/limit
- 1e-3 * worst settling time / settling limit``. A design passes only if every requirement holds on
every scenario (:func:`tuner.judge.verdict.passes`); the score ranks passing and failing designs alike,
so that a failing search still returns the design that misses by the least. For ranking only,
a response that never settles or never rises gets a finite margin below -1 that still orders
designs by how far from the reference they end.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from tuner.judge.spec import Requirements
from tuner.judge.verdict import margins

__all__ = ["OBJECTIVE", "OVERSHOOT_FLOOR", "SPEED_OBJECTIVE", "score", "speed_score"]

OBJECTIVE = "max-min relative spec margin over requirements and scenarios, then min worst-case settling time (weight 1e-3)"


def score(metrics: NDArray[np.float64], req: Requirements) -> NDArray[np.float64]:
    """Scores (C,) of metrics (C, S, 5); higher is better, NaN (diverged) is -1e6."""
    m = margins(metrics, req)
    never = np.isinf(m)
    if never.any():
        sse = np.minimum(metrics[..., 3:4], 1e3)
        m = np.where(never, -1.0 - sse / 100.0, m)
    m = np.where(np.isnan(m), -1e6, m)
    worst = m.min(axis=(1, 2))
    settle = np.nan_to_num(metrics[..., 1], nan=1e6, posinf=1e6).max(axis=1)
    return np.asarray(worst - 1e-3 * np.minimum(settle / req.settling_time, 10.0), dtype=np.float64)


OVERSHOOT_FLOOR = 0.2
"""The speed-first objective's margin floor on overshoot: worst overshoot at most (1 - 0.2) x the limit (8 % of 10 %)."""

SPEED_OBJECTIVE = (
    "speed first: min worst-case settling time among designs meeting every requirement on every scenario with worst "
    f"overshoot <= {1 - OVERSHOOT_FLOOR:g} x its limit; otherwise max-min relative margin (overshoot against that floor)"
)


def speed_score(metrics: NDArray[np.float64], req: Requirements) -> NDArray[np.float64]:
    """Speed-first scores (C,) of metrics (C, S, 5) (:data:`SPEED_OBJECTIVE`); higher is better.

    A design that meets every requirement with the overshoot floor scores ``1 + (1 - worst settling / limit)``,
    in (1, 2]; any other scores its :func:`score` with the overshoot limit tightened to the floor, below 1.
    """
    tight = dataclasses.replace(req, overshoot=req.overshoot * (1.0 - OVERSHOOT_FLOOR))
    base = score(metrics, tight)
    settle = np.nan_to_num(metrics[..., 1], nan=1e6, posinf=1e6).max(axis=1)
    worst_margin = base + 1e-3 * np.minimum(settle / req.settling_time, 10.0)
    feasible = worst_margin > 0.0
    return np.asarray(np.where(feasible, 2.0 - settle / req.settling_time, np.minimum(worst_margin, 0.0)), dtype=np.float64)
