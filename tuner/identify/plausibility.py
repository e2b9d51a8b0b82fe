"""Doubts about an identification: a logged output beyond the safe envelope, a model ten times off the base rig's.

Both are what a unit slip looks like. A log whose angle column is in degrees identifies a gain
57.3 times the true one (b0 = 3475 for the paper's 60, Eq. 15) with the true poles, and its
angles exceed the ±35 deg envelope (0.61 rad) that `tune deploy` stops the rig at, so no run the
runtime logged can contain them. `tune identify` refuses such an identification unless ``--force``
is given (then it warns), so a rig file ten times off its rig is never written without a word.
"""

from __future__ import annotations

import math

import numpy as np

from plant.errors import InputError
from runtime.safety import SafetyLimits
from tuner.identify.identification import Comparison, Identification

__all__ = ["MODEL_FACTOR", "doubts"]

MODEL_FACTOR = 10.0
"""How far (either way) an identified gain or pole speed may be from the base rig's nominal model before it is doubted.

A rig differs from the paper's by tens of per cent (the example rigs: inertia ×0.5-2, actuators
±30 %); a factor of ten is a different machine or a unit slip (degrees: 57.3, a PWM scale of 1/255
or 1000 µs: 100-1000)."""


def doubts(ident: Identification, limits: SafetyLimits | None = None) -> list[InputError]:
    """What makes ``ident`` implausible for its base rig, each as one line naming the file, the field and the value.

    - a logged output (estimation or validation) at or beyond the safety envelope, ±35 deg for pitch
      and roll, the gyro's full scale for the yaw rate: the peak |value| of the log and its line (the peak, not
      the first sample past the bound, is what tells degrees from an excursion: 20.5 in a log of a ±20 deg run);
    - the gain ``b0`` or the pole speed (``sqrt|a0|`` of Eq. 15, ``|a0|`` of Eq. 20 [1/s]) more than
      :data:`MODEL_FACTOR` times off the base rig's nominal model of the axis (of the same order).

    An empty list when nothing is doubted.
    """
    lim = limits or SafetyLimits()
    out = [e for c in (ident.estimation, ident.validation) if c is not None and (e := _outside(c, ident.axis, lim)) is not None]
    return out + _far_from_base(ident)


def _outside(c: Comparison, axis: str, limits: SafetyLimits) -> InputError | None:
    bound, unit, words = (
        (limits.max_rate, "rad/s", "the gyro's full scale")
        if axis == "yaw"
        else (limits.envelope, "rad", "the safety envelope tune deploy stops the rig at")
    )
    beyond = np.flatnonzero(np.abs(c.record.output) >= bound)
    if not beyond.size:
        return None
    i = int(np.argmax(np.abs(c.record.output)))  # the peak: a log in degrees shows its scale there, not at the first crossing
    line = f"line {c.record.lines[i]}" if c.record.lines else f"t = {c.record.t[i]:g} s"
    return InputError(
        c.record.source, c.record.output_column, float(c.record.output[i]),
        f"a {unit} log whose peak |value| is inside ±{bound:.3g} {unit} (peak at {line}, {beyond.size} samples beyond; "
        f"±{math.degrees(bound):g} {unit.replace('rad', 'deg')}, {words}): "
        "a log in degrees? pass --force to identify from it anyway",
    )  # fmt: skip


def _far_from_base(ident: Identification) -> list[InputError]:
    name, base = ident.rig.nominal_model(ident.axis)
    model = ident.model
    if model.order != base.order:  # --order other than the axis's: no like to compare with
        return []
    where = f"the {name} {ident.axis} model of rig {ident.rig.name!r}"
    speed = "sqrt|a0|" if model.order == 2 else "|a0|"
    pairs = [
        ("b0", model.num[0], abs(model.num[0]), abs(base.num[0]), "a gain b0", ""),
        ("a0", model.den[-1], _speed(model.den), _speed(base.den), f"a pole speed {speed}", " 1/s"),
    ]
    out = []
    for field, value, found, expected, what, unit in pairs:
        ratio = found / expected if expected > 0 else math.inf
        if 1.0 / MODEL_FACTOR <= ratio <= MODEL_FACTOR:
            continue
        expected_text = (
            f"{what} within {MODEL_FACTOR:g}x of {where} ({expected:.4g}{unit}); this one is {_times(ratio)} "
            "(an angle logged in degrees makes the gain 57.3x); pass --force to accept it"
        )
        out.append(InputError(ident.estimation.record.source, field, float(value), expected_text))
    return out


def _speed(den: tuple[float, ...]) -> float:
    """Geometric mean of the pole magnitudes [1/s]: ``sqrt|a0|`` (second order), ``|a0|`` (first order)."""
    return float(abs(den[-1]) ** (1.0 / (len(den) - 1)))


def _times(ratio: float) -> str:
    if not math.isfinite(ratio) or ratio == 0.0:
        return "not comparable (zero)"
    return f"{ratio:.3g}x larger" if ratio > 1 else f"{1 / ratio:.3g}x smaller"
