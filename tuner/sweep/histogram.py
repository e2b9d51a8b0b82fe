"""A fixed-size, log-binned histogram: quantiles and pictures of millions of metric values in constant memory."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["RELATIVE_RESOLUTION", "LogHistogram"]

_LOW, _HIGH = -9, 9  # decades covered: 1e-9 .. 1e9 in the metric's unit (s, %, PWM)
_PER_DECADE = 500
_BINS = (_HIGH - _LOW) * _PER_DECADE
RELATIVE_RESOLUTION = 10.0 ** (1.0 / _PER_DECADE) - 1.0
"""Relative width of one bin (0.46 %): a quantile is exact to within this."""


class LogHistogram:
    """Counts of non-negative values in log-spaced bins, plus exact zero, overflow and ``inf`` counts.

    ``nan`` (a response that never reached 10 % has no rise time) counts as ``inf``. The exact
    smallest and largest finite values are kept, so quantiles at the ends are exact.
    """

    def __init__(self) -> None:
        # [0]: below 1e-9 (zero), [1 .. _BINS]: log bins, [_BINS + 1]: finite above 1e9, [_BINS + 2]: inf
        self.counts = np.zeros(_BINS + 3, dtype=np.int64)
        self.low = math.inf
        self.high = -math.inf

    @property
    def total(self) -> int:
        """Values counted."""
        return int(self.counts.sum())

    def add(self, values: NDArray[np.float64]) -> None:
        """Count ``values`` (any shape)."""
        v = np.asarray(values, dtype=np.float64).ravel()
        finite = np.isfinite(v)
        self.counts[_BINS + 2] += int(np.count_nonzero(~finite))
        f = v[finite]
        if f.size == 0:
            return
        self.low = min(self.low, float(f.min()))
        self.high = max(self.high, float(f.max()))
        with np.errstate(divide="ignore"):
            pos = np.floor((np.log10(np.maximum(f, 0.0)) - _LOW) * _PER_DECADE)
        idx = np.where(f < 10.0**_LOW, 0, np.minimum(pos + 1, _BINS + 1)).astype(np.int64)
        self.counts += np.bincount(idx, minlength=_BINS + 3)

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (the smallest value with a share ``q`` at or below it), to :data:`RELATIVE_RESOLUTION`."""
        total = self.total
        if total == 0:
            return math.nan
        target = max(q * total, 1e-12)
        cum = np.cumsum(self.counts)
        b = int(np.searchsorted(cum, target - 1e-9))
        if b == _BINS + 2:
            return math.inf
        if b == 0 or b == _BINS + 1:
            return self.low if b == 0 else self.high
        before = cum[b - 1]
        frac = (target - before) / self.counts[b]
        lo = 10.0 ** (_LOW + (b - 1) / _PER_DECADE)
        value = lo * 10.0 ** (frac / _PER_DECADE)
        return float(min(max(value, self.low), self.high))

    def rebinned(self, edges: NDArray[np.float64]) -> NDArray[np.int64]:
        """Counts in the linear ``edges`` (for a picture), each log bin placed at its centre; outside values dropped."""
        centres = np.concatenate([[0.0], 10.0 ** (_LOW + (np.arange(_BINS) + 0.5) / _PER_DECADE)])
        counts = self.counts[: _BINS + 1]
        out, _ = np.histogram(np.clip(centres, self.low, self.high), bins=edges, weights=counts)
        return out.astype(np.int64)

    @property
    def infinite(self) -> int:
        """How many values were ``inf`` or ``nan`` (never rose, never settled)."""
        return int(self.counts[_BINS + 2])
