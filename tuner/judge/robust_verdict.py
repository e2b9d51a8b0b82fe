"""Judging the robustness requirements (issue 11): stability margins and disturbance rejection, as relative margins.

Each active requirement becomes one more column of relative margins per scenario, beside the step's
five (:func:`tuner.judge.verdict.margins`), so the same rule finds what binds and where: a floor
(a margin at least ``f``) gives ``(value - f) / f``, a limit (at most ``l``) ``(l - value) / l``.
A floor of 0 or a limit of inf is no requirement and adds no column.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from tuner.judge.disturbance import DisturbanceResponse
from tuner.judge.margins import LoopMargins
from tuner.judge.spec import Requirements

__all__ = ["ROBUST_REQUIREMENTS", "ROBUST_UNITS", "robust_bound", "robust_margins"]

ROBUST_REQUIREMENTS = {
    "gain_margin_db": "gain margin",
    "phase_margin_deg": "phase margin",
    "delay_margin_ms": "delay margin",
    "disk_margin": "disk margin",
    "disturbance_peak_deg": "disturbance peak",
    "disturbance_recovery": "disturbance recovery",
}
"""Each robustness requirement as a sentence names it."""

ROBUST_UNITS = {
    "gain_margin_db": "dB", "phase_margin_deg": "deg", "delay_margin_ms": "ms", "disk_margin": "",
    "disturbance_peak_deg": "deg", "disturbance_recovery": "s",
}  # fmt: skip
"""The unit each robustness requirement is stated in (yaw's peak is in deg/s)."""


def robust_bound(
    name: str, req: Requirements, margins: LoopMargins, disturbance: DisturbanceResponse | None, scenario: int
) -> tuple[float, str]:
    """The value of requirement ``name`` on one scenario and its bound in words (``at least 0.2``, ``below 4 s``)."""
    unit = ROBUST_UNITS[name]
    limit = float(getattr(req, name))
    if name in ("disturbance_peak_deg", "disturbance_recovery"):
        if disturbance is None:
            raise ValueError(f"{name} binds, but no disturbance response was simulated")
        value = float(
            np.degrees(disturbance.peak[scenario]) if name == "disturbance_peak_deg" else disturbance.recovery[scenario]
        )
        word = "at most" if name == "disturbance_peak_deg" else "below"
    else:
        value = float(margins.value(name)[scenario])
        word = "at least"
    return value, f"{word} {limit:g}{' ' + unit if unit else ''}"


def robust_margins(
    req: Requirements, margins: LoopMargins, disturbance: DisturbanceResponse | None
) -> tuple[list[str], NDArray[np.float64], NDArray[np.bool_]]:
    """The active requirements' names, their relative margins (S, k) and whether each is strict (k,).

    Margin floors are met at equality; the recovery time must be strictly below its limit, as the
    step's settling time is.
    """
    names: list[str] = []
    cols: list[NDArray[np.float64]] = []
    strict: list[bool] = []
    for name in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin"):
        floor = getattr(req, name)
        if floor > 0:
            names.append(name)
            cols.append((margins.value(name) - floor) / floor)
            strict.append(False)
    if disturbance is not None:
        for name, value, is_strict in (
            ("disturbance_peak_deg", np.degrees(disturbance.peak), False),
            ("disturbance_recovery", disturbance.recovery, True),
        ):
            limit = getattr(req, name)
            if math.isfinite(limit):
                names.append(name)
                with np.errstate(invalid="ignore"):
                    col = (limit - value) / limit
                cols.append(np.where(np.isfinite(value), col, -np.inf))
                strict.append(is_strict)
    s = margins.stable.shape[0]
    array = np.stack(cols, axis=1) if cols else np.zeros((s, 0))
    return names, array, np.array(strict, dtype=bool)
