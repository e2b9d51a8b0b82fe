"""Spec files (TOML): the requirements per axis (paper §4.0) and the uncertainty set to meet them on."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from plant.errors import InputError
from plant.rig import AXES, MAX_DELAY
from plant.uncertainty import Robustness
from tuner.metrics import FINAL_WINDOW

__all__ = ["Requirements", "Spec", "load_spec", "spec_from_text"]


@dataclass(frozen=True)
class Requirements:
    """What one axis's step response must meet (see the default spec file for the reasons)."""

    rise_time: float  #: s, 10-90 %, strict upper bound
    settling_time: float  #: s, strict upper bound, into ±settling_band of the reference
    settling_band: float  #: fraction of the reference, e.g. 0.05
    overshoot: float  #: % of the reference, at most
    steady_state_error: float  #: % of the reference at the end of the horizon, at most
    u_max: float  #: PWM, peak |u| demand, at most
    step: float  #: reference step [rad] (yaw: [rad/s])
    horizon: float  #: simulated time [s]


@dataclass(frozen=True)
class Spec:
    """Requirements per axis and the robustness set; ``source`` names the file."""

    axes: dict[str, Requirements]
    robustness: Robustness
    source: str = "paper"

    def requirements(self, axis: str) -> Requirements:
        """Requirements of one axis, or an InputError naming the missing table."""
        if axis not in self.axes:
            raise InputError(self.source, axis, None, f"a [{axis}] table of requirements")
        return self.axes[axis]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (recorded in gain files)."""
        return {
            "source": self.source,
            "axes": {a: vars(r).copy() for a, r in self.axes.items()},
            "robustness": {f.name: getattr(self.robustness, f.name) for f in fields(Robustness)},
        }


def load_spec(path: str | Path | None = None) -> Spec:
    """Load a spec file, or the embedded paper spec when ``path`` is None."""
    if path is None:
        return spec_from_text((resources.files("tuner") / "specs" / "paper.toml").read_text(), "paper")
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise InputError(str(path), "(file)", str(path), f"a readable spec file ({exc.strerror})") from None
    return spec_from_text(text, str(path))


def spec_from_text(text: str, source: str) -> Spec:
    """Parse and validate spec text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, "(syntax)", str(exc), "valid TOML") from None
    for key in data:
        if key not in (*AXES, "robustness"):
            raise InputError(source, key, key, "an axis table (" + ", ".join(AXES) + ") or [robustness]")
    axes = {axis: _requirements(data[axis], source, axis) for axis in AXES if axis in data}
    if not axes:
        raise InputError(source, "(tables)", None, "at least one of [pitch], [roll], [yaw]")
    return Spec(axes, _robustness(data.get("robustness", {}), source), source)


def _positive(table: dict[str, Any], key: str, source: str, field: str, *, allow_inf: bool = False) -> float:
    value = table.get(key)
    ok = not isinstance(value, bool) and isinstance(value, int | float) and value > 0
    if ok and not allow_inf and not math.isfinite(value):  # type: ignore[arg-type]
        ok = False
    if not ok:
        raise InputError(source, field, value, "a positive number" + (" (inf allowed)" if allow_inf else ""))
    return float(value)  # type: ignore[arg-type]


def _requirements(table: object, source: str, axis: str) -> Requirements:
    if not isinstance(table, dict):
        raise InputError(source, axis, table, "a table of requirements")
    names = [f.name for f in fields(Requirements)]
    for key in table:
        if key not in names:
            raise InputError(source, f"{axis}.{key}", table[key], "one of " + ", ".join(names))
    limits = {"rise_time", "settling_time", "overshoot", "steady_state_error", "u_max"}
    values = {n: _positive(table, n, source, f"{axis}.{n}", allow_inf=n in limits) for n in names}
    if values["settling_band"] >= 1.0:
        raise InputError(source, f"{axis}.settling_band", values["settling_band"], "a fraction below 1 (0.05 is ±5 %)")
    settling = values["settling_time"]
    if math.isfinite(settling) and values["horizon"] < settling + FINAL_WINDOW:
        raise InputError(
            source, f"{axis}.horizon", values["horizon"],
            f"at least settling_time + {FINAL_WINDOW:g} = {settling + FINAL_WINDOW:g} s: a response must be simulated "
            f"past the settling limit, and the steady-state error is judged over the horizon's last {FINAL_WINDOW:g} s",
        )  # fmt: skip
    return Requirements(**values)


def _robustness(table: object, source: str) -> Robustness:
    if not isinstance(table, dict):
        raise InputError(source, "robustness", table, "a table")
    default = Robustness()
    names = [f.name for f in fields(Robustness)]
    out: dict[str, Any] = {}
    for key, value in table.items():
        field = f"robustness.{key}"
        if key not in names:
            raise InputError(source, field, value, "one of " + ", ".join(names))
        if key == "models":
            if not isinstance(value, list) or not value or any(v not in ("identified", "first-principles") for v in value):
                raise InputError(source, field, value, 'a list of "identified" and/or "first-principles"')
            out[key] = tuple(value)
        elif key == "nominal":
            if not isinstance(value, bool):
                raise InputError(source, field, value, "true or false")
            out[key] = value
        elif key == "actuator_tau":
            if (
                not isinstance(value, list)
                or not value
                or any(isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v < math.inf for v in value)
            ):
                raise InputError(source, field, value, "a non-empty list of positive time constants [s]")
            out[key] = tuple(float(v) for v in value)
        elif key == "delay":
            if (
                not isinstance(value, list)
                or not value
                or any(isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_DELAY for v in value)
            ):
                raise InputError(source, field, value, f"a non-empty list of integer delays in 0..{MAX_DELAY} samples")
            out[key] = tuple(value)
        else:
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < 1:
                raise InputError(source, field, value, "a relative spread in [0, 1)")
            out[key] = float(value)
    return Robustness(**{n: out.get(n, getattr(default, n)) for n in names})
