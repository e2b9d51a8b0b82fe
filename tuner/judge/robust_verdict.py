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

__all__ = ["NOMINAL_FLOORS", "ROBUST_REQUIREMENTS", "ROBUST_UNITS", "robust_bound", "robust_margins"]

NOMINAL_FLOORS = {"nominal_gain_margin_db": "gain_margin_db", "nominal_phase_margin_deg": "phase_margin_deg"}
"""The floors judged on the nominal scenario only (the first of a set), and the margin each is a floor of."""

ROBUST_REQUIREMENTS = {
    "gain_margin_db": "gain margin",
    "phase_margin_deg": "phase margin",
    "delay_margin_ms": "delay margin",
    "disk_margin": "disk margin",
    "nominal_gain_margin_db": "nominal gain margin",
    "nominal_phase_margin_deg": "nominal phase margin",
    "disturbance_peak_deg": "disturbance peak",
    "disturbance_recovery": "disturbance recovery",
}
"""Each robustness requirement as a sentence names it."""

ROBUST_UNITS = {
    "gain_margin_db": "dB", "phase_margin_deg": "deg", "delay_margin_ms": "ms", "disk_margin": "",
    "nominal_gain_margin_db": "dB", "nominal_phase_margin_deg": "deg",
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
        value = float(margins.value(NOMINAL_FLOORS.get(name, name))[scenario])
        word = "at least"
    return value, f"{word} {limit:g}{' ' + unit if unit else ''}"


def robust_margins(
    req: Requirements, margins: LoopMargins, disturbance: DisturbanceResponse | None, *, nominal_first: bool = True
) -> tuple[list[str], NDArray[np.float64], NDArray[np.bool_]]:
    """The active requirements' names, their relative margins (S, k) and whether each is strict (k,).

    Margin floors are met at equality; the recovery time must be strictly below its limit, as the
    step's settling time is. A nominal floor (:data:`NOMINAL_FLOORS`) is judged on the first scenario only (the
    nominal one; the others get +inf there), and only where ``nominal_first`` says the first is the nominal (not on a
    sweep's random plants).
    """
    names: list[str] = []
    cols: list[NDArray[np.float64]] = []
    strict: list[bool] = []
    nominal = tuple(NOMINAL_FLOORS) if nominal_first else ()
    for name in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin", *nominal):
        floor = getattr(req, name)
        if floor > 0:
            names.append(name)
            col = (margins.value(NOMINAL_FLOORS.get(name, name)) - floor) / floor
            if name in NOMINAL_FLOORS:  # the nominal scenario only: the set's first (plant.uncertainty.scenarios)
                col = np.where(np.arange(col.shape[0]) == 0, col, np.inf)
            cols.append(col)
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
