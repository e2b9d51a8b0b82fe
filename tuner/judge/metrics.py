"""Step metrics of a response against its reference: rise, settling, overshoot, steady-state error, peak |u|.

Metrics take data, not models, so a simulated response and a recorded rig log are scored alike.
All times are interpolated linearly between samples. The steady-state error is that of the mean
output over the last :data:`FINAL_WINDOW` seconds, so that sensor noise on a recorded or noisy
response averages out instead of deciding the requirement by one sample. Measured against the reference ``r`` (not the
final value): a response that is outside the band at its last sample never settles
(``settling_time = inf``); one that never reaches 90 % has ``rise_time = inf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FINAL_WINDOW",
    "METRICS",
    "StepMetrics",
    "crossing_at",
    "final_window_start",
    "guarded_settling",
    "metrics_into",
    "scored_into",
    "settling_after",
    "step_metrics",
    "step_metrics_batch",
]

METRICS = ("rise_time", "settling_time", "overshoot", "steady_state_error", "peak_u")
"""Metric names, in the order of the arrays: s, s, %, %, PWM."""

FINAL_WINDOW = 0.5
"""Length [s] of the end of the response whose mean output the steady-state error is taken from."""


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response."""

    rise_time: float  #: 10-90 % of the reference [s]
    settling_time: float  #: from the step until it stays within the band [s]
    overshoot: float  #: peak beyond the reference [% of r], >= 0
    steady_state_error: float  #: |r - mean y| over the last FINAL_WINDOW seconds [% of r]
    peak_u: float  #: max |u| [PWM]

    def as_dict(self) -> dict[str, float]:
        """Plain dict keyed by :data:`METRICS`."""
        return {m: float(getattr(self, m)) for m in METRICS}


@numba.njit(cache=True)
def _crossing(t: NDArray[np.float64], z: NDArray[np.float64], level: float) -> float:
    """First time z reaches ``level`` (z normalised by the reference), interpolated; inf if never."""
    for k in range(z.shape[0]):
        if z[k] >= level:
            return crossing_at(t, k, z[k - 1] if k > 0 else 0.0, z[k], level)
    return math.inf


@numba.njit(cache=True, inline="always")
def crossing_at(t: NDArray[np.float64], k: int, z_before: float, z_k: float, level: float) -> float:
    """The time z reached ``level``, interpolated between samples k - 1 and k (``z_before``, ``z_k``); t[0] if k = 0."""
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - z_before) / (z_k - z_before))


@numba.njit(cache=True)
def _settling(t: NDArray[np.float64], z: NDArray[np.float64], band: float) -> tuple[float, int]:
    """Settling time into ``1 ± band`` (interpolated; inf if outside at the end) and the last sample outside (-1: none)."""
    n = z.shape[0]
    last_out = -1
    for k in range(n - 1, -1, -1):
        if abs(z[k] - 1.0) > band:
            last_out = k
            break
    if last_out < 0 or last_out == n - 1:
        return settling_after(t, n, last_out, 0.0, 0.0, band), last_out
    return settling_after(t, n, last_out, z[last_out], z[last_out + 1], band), last_out


@numba.njit(cache=True, inline="always")
def settling_after(t: NDArray[np.float64], n: int, last_out: int, z_out: float, z_next: float, band: float) -> float:
    """Settling time [s] from the last of ``n`` samples outside ``1 ± band`` (``last_out``, -1: none) and z there and after.

    Interpolated between ``last_out`` (z = ``z_out``) and the next sample (``z_next``); inf if the last
    sample is outside, 0 if none is. The one formula of :func:`metrics_into` and the fused evaluator.
    """
    if last_out == n - 1:
        return math.inf
    if last_out < 0:
        return 0.0
    level = 1.0 + band if z_out > 1.0 else 1.0 - band
    frac = (z_out - level) / (z_out - z_next)
    return float(t[last_out] + frac * (t[last_out + 1] - t[last_out]) - t[0])


@numba.njit(cache=True)
def final_window_start(t: NDArray[np.float64]) -> int:
    """First index of the last :data:`FINAL_WINDOW` seconds of ``t`` (the samples the steady-state error averages)."""
    n: int = t.shape[0]
    k = n - 1
    while k >= 0 and not t[n - 1] - t[k] > FINAL_WINDOW:
        k -= 1
    return k + 1


@numba.njit(cache=True)
def guarded_settling(t: NDArray[np.float64], y: NDArray[np.float64], r: float, band: float, guard: float) -> float:
    """Settling time into ``r (1 ± band)``, judged into ``r (1 ± guard band)`` if it turns back toward the edge after settling.

    A response that has settled into the band and then has a turning point (a peak, a trough, a
    flat end) farther than ``guard * band`` from the reference is one whose settling time jumps by
    a whole oscillation when the plant moves a little: its settling time is taken on the narrower
    band ``guard * band`` instead, which lies after that turning point. The approach from below is
    judged on the band itself. ``guard = 1`` is the plain settling time of :func:`metrics_into`.
    """
    z = y / r
    settled, last_out = _settling(t, z, band)
    if math.isinf(settled) or guard >= 1.0:
        return settled
    for k in range(max(last_out + 1, 1), z.shape[0] - 1):
        turning = (z[k] - z[k - 1]) * (z[k + 1] - z[k]) <= 0.0
        if turning and abs(z[k] - 1.0) > guard * band:
            return _settling(t, z, guard * band)[0]
    return settled


@numba.njit(cache=True)
def metrics_into(
    t: NDArray[np.float64], y: NDArray[np.float64], u: NDArray[np.float64], r: float, band: float, out: NDArray[np.float64]
) -> None:
    """Write the five :data:`METRICS` of one response into ``out`` (the single implementation)."""
    n = y.shape[0]
    z = y / r
    t90 = _crossing(t, z, 0.9)
    out[0] = math.inf if math.isinf(t90) else t90 - _crossing(t, z, 0.1)  # never at 90 %: never rises (not inf - inf)
    out[1] = _settling(t, z, band)[0]
    peak = z[0]
    for k in range(n):
        peak = max(peak, z[k])
    out[2] = max(0.0, (peak - 1.0) * 100.0)
    total = 0.0
    count = 0
    for k in range(n - 1, -1, -1):
        if t[n - 1] - t[k] > FINAL_WINDOW:
            break
        total += z[k]
        count += 1
    out[3] = abs(1.0 - total / count) * 100.0
    peak_u = 0.0
    for k in range(u.shape[0]):
        peak_u = max(peak_u, abs(u[k]))
    out[4] = peak_u


@numba.njit(cache=True)
def scored_into(
    t: NDArray[np.float64], y: NDArray[np.float64], u: NDArray[np.float64], r: float, band: float, guard: float,
    out: NDArray[np.float64],
) -> None:  # fmt: skip
    """:func:`metrics_into`, the settling time judged by :func:`guarded_settling` when ``guard < 1`` (the search's)."""
    metrics_into(t, y, u, r, band, out)
    if guard < 1.0:
        out[1] = guarded_settling(t, y, r, band, guard)


@numba.njit(cache=True, parallel=True)
def _batch(
    t: NDArray[np.float64],
    y: NDArray[np.float64],
    u: NDArray[np.float64],
    r: NDArray[np.float64],
    band: float,
    out: NDArray[np.float64],
) -> None:
    for i in numba.prange(y.shape[0]):
        metrics_into(t, y[i], u[i], r[i], band, out[i])


@numba.njit(cache=True)
def _batch_serial(
    t: NDArray[np.float64],
    y: NDArray[np.float64],
    u: NDArray[np.float64],
    r: NDArray[np.float64],
    band: float,
    out: NDArray[np.float64],
) -> None:
    for i in range(y.shape[0]):
        metrics_into(t, y[i], u[i], r[i], band, out[i])


SERIAL_SAMPLES = 1_000_000
"""Below this many samples a batch is scored on one thread: waking numba's second thread costs more on a busy machine."""


def step_metrics(t: ArrayLike, y: ArrayLike, u: ArrayLike, reference: float, band: float = 0.05) -> StepMetrics:
    """Metrics of one response.

    Parameters
    ----------
    t : sample times [s], increasing, t[0] the instant of the step
    y : output [rad] (yaw: [rad/s])
    u : control effort [PWM]
    reference : the step size r (non-zero), same unit as y
    band : settling band as a fraction of r

    Example
    -------
    >>> import numpy as np
    >>> t = np.linspace(0, 5, 501)
    >>> m = step_metrics(t, 1 - np.exp(-t), np.zeros_like(t), 1.0)
    >>> round(m.rise_time, 3), round(m.settling_time, 3)  # ln 9, ln 20
    (2.197, 2.996)
    """
    out = step_metrics_batch(t, np.asarray(y, float)[None, :], np.asarray(u, float)[None, :], reference, band)
    return StepMetrics(*(float(v) for v in out[0]))


def step_metrics_batch(t: ArrayLike, y: ArrayLike, u: ArrayLike, reference: ArrayLike, band: float = 0.05) -> NDArray[np.float64]:
    """Metrics of many responses: ``y`` and ``u`` of shape (M, N) -> array (M, 5) in :data:`METRICS` order."""
    ta = np.ascontiguousarray(t, dtype=np.float64)
    ya = np.ascontiguousarray(y, dtype=np.float64)
    ua = np.ascontiguousarray(u, dtype=np.float64)
    if ya.ndim != 2 or ya.shape[1] != ta.shape[0] or ua.shape[0] != ya.shape[0]:
        raise ValueError(f"y must be (M, {ta.shape[0]}) and u (M, K); got {ya.shape} and {ua.shape}")
    r = np.broadcast_to(np.asarray(reference, dtype=np.float64), (ya.shape[0],)).copy()
    if np.any(r == 0.0):
        raise ValueError("reference must be non-zero")
    out = np.empty((ya.shape[0], len(METRICS)))
    (_batch_serial if ya.size < SERIAL_SAMPLES else _batch)(ta, ya, ua, r, float(band), out)
    return out
