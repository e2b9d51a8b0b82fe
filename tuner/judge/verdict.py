"""Judging metrics against requirements: relative margins, pass/fail, and which requirement binds."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tuner.judge.metrics import METRICS
from tuner.judge.spec import Requirements

__all__ = ["STRICT", "limits", "margins", "passes"]

STRICT = np.array([True, True, False, False, False])
"""Rise and settling times must be strictly below their limit; the others at most equal."""


def limits(req: Requirements) -> NDArray[np.float64]:
    """Limits in :data:`tuner.judge.metrics.METRICS` order."""
    return np.array([req.rise_time, req.settling_time, req.overshoot, req.steady_state_error, req.u_max])


def margins(metrics: NDArray[np.float64], req: Requirements) -> NDArray[np.float64]:
    """Relative margin of each metric, ``(limit - value) / limit``, shape as ``metrics``.

    Positive is inside the requirement, ``-inf`` for a response that never rises or settles or
    diverges (NaN metrics), and ``1`` for a requirement without limit (``inf``). Overshoot and steady-state error limits of
    zero are not allowed by the spec, so the division is safe.
    """
    lim = limits(req)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = (lim - metrics) / lim
    m = np.where(np.isinf(lim), 1.0, m)
    # never rises or settles, or diverged (NaN metrics of an unstable loop): no margin at all
    return np.where((np.isinf(metrics) | np.isnan(metrics)) & ~np.isinf(lim), -np.inf, m)


def passes(metrics: NDArray[np.float64], req: Requirements) -> NDArray[np.bool_]:
    """Whether each response (the last axis holds the five metrics) meets every requirement."""
    m = margins(metrics, req)
    ok = np.where(STRICT, m > 0, m >= 0)
    return np.asarray(np.all(ok, axis=-1))


def metric_index(name: str) -> int:
    """Position of a metric name in :data:`tuner.judge.metrics.METRICS`."""
    return METRICS.index(name)
