"""The tuner's objective: the largest worst-case spec margin, then the fastest worst-case settling.

``score = min over scenarios and requirements of the relative margin (limit - value)/limit
- 1e-3 * worst settling time / settling limit``. A design passes only if every requirement holds on
every scenario (:func:`tuner.judge.verdict.passes`); the score ranks passing and failing designs alike,
so that a failing search still returns the design that misses by the least. For ranking only,
a response that never settles or never rises gets a finite margin below -1 that still orders
designs by how far from the reference they end.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tuner.judge.spec import Requirements
from tuner.judge.verdict import margins

__all__ = ["OBJECTIVE", "score"]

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
