"""Spec files (TOML): the requirements per axis (paper §4.0) and the uncertainty set to meet them on.

One unit convention (:data:`UNITS`): a field is in SI units (s, rad, rad/s, N m) or a fraction (``settling_band``,
the ``[robustness]`` spreads) unless its name ends in its unit (``_deg``, ``_db``, ``_ms``); the two step metrics
``overshoot`` and ``steady_state_error`` are in percent of the reference, as the gain files' metrics are. The step
may be given either way: ``step`` [rad] (yaw: [rad/s]) or ``step_deg`` [deg] (yaw: [deg/s]), not both.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from plant.errors import InputError, shown
from plant.rig import AXES, MAX_DELAY
from plant.uncertainty import Robustness
from tuner.judge.metrics import FINAL_WINDOW
from tuner.unit_slip import slip_reading

__all__ = [
    "MAX_ACTUATOR_TAU",
    "MAX_HORIZON",
    "MAX_STEP",
    "MAX_TIME",
    "MAX_TORQUE",
    "MIN_ACTUATOR_TAU",
    "ROBUSTNESS_FIELDS",
    "RULE_CAPS",
    "UNITS",
    "Requirements",
    "Spec",
    "inherited_note",
    "load_spec",
    "spec_from_record",
    "spec_from_text",
]

MAX_HORIZON = 600.0
"""Longest simulated horizon [s]: ten minutes, 120 x the paper's 5 s. Every scenario of a design is simulated
over the horizon at the rig's sample time, so a longer one only costs memory and time (1e9 s asks for hundreds of
GiB, 1e6 s makes a design run for hours)."""

MAX_STEP = 10.0
"""Largest reference step [rad, yaw rad/s]: an attitude rig swings within a fraction of a turn and spins at a few
rad/s; a larger step is a mistake (a step in degrees), and a huge one overflows the plotted responses to inf."""

MAX_TORQUE = 10.0
"""Largest disturbance torque [N m]: ten times what the paper's rig makes at full differential thrust (4 R cos(alpha)
x 0.03 N/PWM x 50 PWM = 0.95 N m); a larger one is a unit mistake."""

MAX_TIME = 60.0
"""Longest plausible rise time, settling time or disturbance recovery a spec file may ask [s]: the paper asks 1.5-8 s of
an attitude rig; a larger number is most likely milliseconds (``settling_time = 800`` meant as 0.8 s), refused as a
unit slip before any check that derives from it (``inf``, no requirement, stays allowed)."""

TIME_FIELDS = ("rise_time", "settling_time", "disturbance_recovery")
"""The spec fields in seconds that :data:`MAX_TIME` bounds (the horizon is bounded by :data:`MAX_HORIZON`)."""

MIN_ACTUATOR_TAU = 1e-3
"""Shortest actuator time constant [s] in the robustness set: a 1 ms motor is already far faster than any loop
the rig runs; a tinier one makes the augmented plant singular (1e-300 s: LinAlgError in design, nan in evaluate)."""

MAX_ACTUATOR_TAU = 10.0
"""Longest actuator time constant [s] in the robustness set: 100 x the paper's 0.1 s (Eq. 22-23); slower is no
propeller, and no attitude loop could be tuned around it."""

MAX_LIST = 16
"""Most entries of a robustness list (``actuator_tau``, ``delay``): every entry multiplies the scenarios a design is
judged on (5000 lags made 160,002 scenarios and hours of a worker); the paper's set has two of each."""


UNITS = (
    "SI (s, rad, rad/s, N m) or a fraction unless the name ends in its unit (_deg, _db, _ms); overshoot and "
    "steady_state_error in percent of the reference"
)
"""The spec files' unit convention, in words (module docstring)."""

_ALIASES = {"step_deg": ("step", math.radians), "step_rad": ("step", float)}
"""Spec-file fields that name their unit, as (the field they give, its conversion to SI)."""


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
    command_noise: float = math.inf  #: PWM, RMS of the demand caused by IMU noise, at most (inf: not required)
    # robustness (issue 11), optional: a floor of 0, a torque of 0 or a limit of inf is no requirement
    gain_margin_db: float = 0.0  #: dB, smaller of the upper and lower gain margins, at least
    phase_margin_deg: float = 0.0  #: deg, at least
    delay_margin_ms: float = 0.0  #: ms, at least
    disk_margin: float = 0.0  #: balanced disk margin alpha (skew 0), at least; below 2
    nominal_gain_margin_db: float = 0.0  #: dB, smaller of the gain margins on the nominal scenario only, at least
    nominal_phase_margin_deg: float = 0.0  #: deg, phase margin on the nominal scenario only, at least
    disturbance_torque: float = 0.0  #: N m, step torque at the plant input; 0 is no disturbance test
    disturbance_peak_deg: float = math.inf  #: deg (yaw: deg/s), peak |deviation| after the torque step, at most
    disturbance_recovery: float = math.inf  #: s, back into ±disturbance_band_deg for good, strictly less than
    disturbance_band_deg: float = 0.0  #: deg (yaw: deg/s); 0 is the step's own band, settling_band x step
    # the recommendation rule's caps where the axis states no limit (issue 19); not requirements: a design above a cap
    # still passes, but is not the rule's first choice, and the searches aim below it (tuner.design.recommend)
    overshoot_cap: float = 20.0  #: %, the rule's overshoot cap where ``overshoot`` is inf
    peak_u_cap: float = 50.0  #: PWM, the rule's peak |u| cap where ``u_max`` is inf

    def capped(self) -> Requirements:
        """These requirements with the rule's caps standing in for the limits the axis does not state: what a search
        aims to meet (a design the rule would pass over is not a search's answer), never what a verdict judges."""
        return dataclasses.replace(
            self, overshoot=self.overshoot_cap if math.isinf(self.overshoot) else self.overshoot,
            u_max=self.peak_u_cap if math.isinf(self.u_max) else self.u_max,
        )  # fmt: skip


@dataclass(frozen=True)
class Spec:
    """Requirements per axis and the robustness set; ``source`` names the file."""

    axes: dict[str, Requirements]
    robustness: Robustness
    source: str = "paper"
    inherited: tuple[str, ...] = ()  #: what the file left out and the paper spec gave (``[roll]``, ``pitch.horizon``)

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
            "inherited": list(self.inherited),
        }


PAPER_SPEC = "tuner/specs/paper.toml"
"""Where the paper's spec lives in the source tree (named in the inherited-fields note)."""


def _paper_text() -> str:
    return (resources.files("tuner") / "specs" / "paper.toml").read_text(encoding="utf-8")


def load_spec(path: str | Path | None = None) -> Spec:
    """Load a spec file, or the embedded paper spec when ``path`` is None.

    A spec file states what it changes: every field and table it leaves out is the paper spec's
    (:data:`PAPER_SPEC`), and :attr:`Spec.inherited` names them (:func:`inherited_note` says so in one line).
    """
    if path is None:
        return spec_from_text(_paper_text(), "paper")
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(str(path), "(file)", (exc.strerror or "unreadable").lower(), "a readable spec file (TOML)") from None
    except UnicodeDecodeError as exc:
        raise InputError(
            str(path), "(file)", f"byte 0x{exc.object[exc.start]:02x} at offset {exc.start}", "UTF-8 text (a spec file is TOML)"
        ) from None
    return spec_from_text(text, str(path))


def spec_from_text(text: str, source: str, *, inherit: bool = True) -> Spec:
    """Parse and validate spec text; ``source`` names it in error messages.

    With ``inherit`` (a spec file), each field or table the text leaves out is the paper spec's (:func:`load_spec`).
    """
    data = _toml(text, source)
    if not inherit or source == "paper":
        return _spec(data, source)
    if not data:
        raise InputError(source, "(tables)", None, "at least one of [pitch], [roll], [yaw], [robustness] (an empty spec file)")
    merged, inherited = _inherit(data, tomllib.loads(_paper_text()))
    return _spec(merged, source, inherited)


def _toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, "(syntax)", str(exc), "valid TOML") from None
    except ValueError as exc:  # an integer of more than sys.get_int_max_str_digits() digits
        raise InputError(source, "(syntax)", str(exc).split(":")[0], "valid TOML with numbers of a sensible size") from None
    except RecursionError:
        raise InputError(source, "(syntax)", "arrays or tables nested too deeply", "valid TOML of a sensible depth") from None


def _inherit(data: dict[str, Any], paper: dict[str, Any]) -> tuple[dict[str, Any], tuple[str, ...]]:
    """``data`` with what it leaves out taken from ``paper``, and the names of what was taken (``[roll]``, ``pitch.horizon``).

    A table that is not a table, or a key that is no field, is left for :func:`_spec` to refuse; a step given as
    ``step_deg`` or ``step_rad`` is the step (the paper's ``step`` is not added beside it).
    """
    merged: dict[str, Any] = dict(data)
    inherited: list[str] = []
    for table in (*AXES, "robustness"):
        given = data.get(table)
        if given is None:
            merged[table] = paper[table]
            inherited.append(f"[{table}]")
            continue
        if not isinstance(given, dict):
            continue
        out = dict(given)
        for key, value in paper[table].items():
            if key in given or (key == "step" and any(a in given for a in _ALIASES)):
                continue
            out[key] = value
            inherited.append(f"{table}.{key}")
        merged[table] = out
    return merged, tuple(inherited)


def inherited_note(spec: Spec) -> str | None:
    """One line saying what ``spec``'s file left out and took from the paper spec, or None when it states everything."""
    if not spec.inherited:
        return None
    whole = [name for name in spec.inherited if name.startswith("[")]
    parts = [", ".join(whole) + " whole"] if whole else []
    for table in (*AXES, "robustness"):
        keys = [n.split(".", 1)[1] for n in spec.inherited if n.startswith(f"{table}.")]
        if keys:
            parts.append(f"{table}.{{{', '.join(keys)}}}")
    return (f"{spec.source}: the fields it does not set are the paper spec's ({PAPER_SPEC}): " + "; ".join(parts)
            + " (the gain files record the full spec)")  # fmt: skip


def spec_from_record(record: object, source: str) -> Spec:
    """The spec a gain file records (:meth:`Spec.as_dict`), validated as a spec file is.

    ``source`` names the gain file; a bad value is an :class:`InputError` naming its field in the
    gain file (``spec.axes.pitch.overshoot``). A limit written as ``null`` is ``inf`` (JSON has no inf).
    """
    if not isinstance(record, dict) or not isinstance(record.get("axes"), dict):
        raise InputError(source, "spec", shown(record), "an object with the requirements per axis under 'axes' (Spec.as_dict)")
    axes = record["axes"]
    data: dict[str, Any] = {
        a: {k: math.inf if v is None else v for k, v in t.items()} if isinstance(t, dict) else t for a, t in axes.items()
    }
    if "robustness" in record:
        data["robustness"] = record["robustness"]
    try:
        spec = _spec(data, source)  # a gain file's spec is whole (Spec.as_dict): nothing is inherited, never re-read
    except InputError as exc:
        where = exc.field if exc.field.startswith("robustness") else f"axes.{exc.field}"
        raise InputError(source, f"spec.{where}", exc.value, exc.expected) from None
    inherited = record.get("inherited", [])
    inherited = tuple(str(n) for n in inherited) if isinstance(inherited, list) else ()
    return dataclasses.replace(spec, source=str(record.get("source", source)), inherited=inherited)


def _did_you_mean(key: str, known: list[str]) -> str:
    """``did you mean X?`` for the known name nearest ``key`` (difflib), else the list of every known name."""
    near = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    return f"a known field (did you mean {near[0]}?)" if near else "one of " + ", ".join(known)


def _spec(data: dict[str, Any], source: str, inherited: tuple[str, ...] = ()) -> Spec:
    for key in data:
        if key not in (*AXES, "robustness"):
            near = difflib.get_close_matches(key, [*AXES, "robustness"], n=1, cutoff=0.6)
            hint = f" (did you mean [{near[0]}]?)" if near else ""
            raise InputError(source, key, key, "an axis table (" + ", ".join(AXES) + ") or [robustness]" + hint)
    axes = {axis: _requirements(data[axis], source, axis, inherited) for axis in AXES if axis in data}
    if not axes:
        raise InputError(source, "(tables)", None, "at least one of [pitch], [roll], [yaw]")
    return Spec(axes, _robustness(data.get("robustness", {}), source), source, inherited)


def _number(value: object) -> float | None:
    """``value`` as a float, or None if it is no number (a bool, text) or an integer too large for a float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        return float(value)
    except OverflowError:
        return None


def _positive(table: dict[str, Any], key: str, source: str, field: str, *, allow_inf: bool = False) -> float:
    value = table.get(key)
    number = _number(value)
    if number is None or not number > 0 or (not allow_inf and not math.isfinite(number)):
        raise InputError(source, field, shown(value), "a positive number" + (" (inf allowed)" if allow_inf else ""))
    return number


def _check_unit_slip(table: dict[str, Any], source: str, axis: str) -> None:
    """Refuse a time field in ms (``settling_time = 800``): before any check derived from it (the horizon's)."""
    bounds = {**dict.fromkeys(TIME_FIELDS, MAX_TIME), "horizon": MAX_HORIZON}
    for key, high in bounds.items():
        value = _number(table.get(key))
        if value is None or not math.isfinite(value) or value <= high:
            continue
        reading = slip_reading(value, 0.0, high)
        if reading:  # a value read in ms falls inside the range; else the field's own check refuses it
            raise InputError(source, f"{axis}.{key}", value, f"a time in seconds, at most {high:g} s (a unit slip? {reading})")


def _requirements(table: object, source: str, axis: str, inherited: tuple[str, ...] = ()) -> Requirements:
    if not isinstance(table, dict):
        raise InputError(source, axis, table, "a table of requirements")
    every = [f.name for f in fields(Requirements)]
    for key in table:
        if key not in every and key not in _ALIASES:
            raise InputError(source, f"{axis}.{key}", table[key], _did_you_mean(key, [*every, *_ALIASES]))
    _check_unit_slip(table, source, axis)
    table = _in_si(table, source, axis)
    names = [n for n in every if n not in ROBUSTNESS_FIELDS and n not in RULE_CAPS]
    limits = {"rise_time", "settling_time", "overshoot", "steady_state_error", "u_max", "command_noise"}
    optional = {"command_noise"}  # a spec file (or an older gain file's spec) without it does not require it
    values: dict[str, float] = {
        n: _positive(table, n, source, f"{axis}.{n}", allow_inf=n in limits) for n in names if n not in optional or n in table
    }
    if values["settling_band"] >= 1.0:
        raise InputError(source, f"{axis}.settling_band", values["settling_band"], "a fraction below 1 (0.05 is ±5 %)")
    if values["horizon"] > MAX_HORIZON:
        raise InputError(
            source, f"{axis}.horizon", values["horizon"],
            f"at most {MAX_HORIZON:g} s: every scenario is simulated over the horizon, so a longer one only costs "
            "memory and time",
        )  # fmt: skip
    if values["step"] > MAX_STEP:
        raise InputError(
            source, f"{axis}.step", values["step"],
            f"a step of at most {MAX_STEP:g} {'rad/s' if axis == 'yaw' else 'rad'}: an attitude rig's reference "
            "(a step in degrees is a mistake: write it as step_deg)",
        )  # fmt: skip
    settling = values["settling_time"]
    if math.isfinite(settling) and values["horizon"] < settling + FINAL_WINDOW:
        paper = f" (the paper spec's: set {axis}.horizon in the file)" if f"{axis}.horizon" in inherited else ""
        raise InputError(
            source, f"{axis}.horizon", values["horizon"],
            f"at least settling_time + {FINAL_WINDOW:g} = {settling + FINAL_WINDOW:g} s{paper}: a response must be "
            f"simulated past the settling limit, and the steady-state error is judged over the horizon's last "
            f"{FINAL_WINDOW:g} s",
        )  # fmt: skip
    values.update(_robustness_requirements(table, source, axis))
    for key in RULE_CAPS:
        if key in table:
            values[key] = _positive(table, key, source, f"{axis}.{key}")
    return Requirements(**values)


def _in_si(table: dict[str, Any], source: str, axis: str) -> dict[str, Any]:
    """``table`` with each unit-suffixed alias (``step_deg``) replaced by its SI field (``step`` [rad]); one of each."""
    out = dict(table)
    for alias, (name, to_si) in _ALIASES.items():
        if alias not in table:
            continue
        given = [k for k in (name, *(a for a, (n, _) in _ALIASES.items() if n == name)) if k in table]
        if len(given) > 1:
            raise InputError(source, f"{axis}.{alias}", shown(table[alias]), f"only one of {', '.join(given)} (the same step)")
        value = _number(table[alias])
        if value is None or not math.isfinite(value):
            raise InputError(source, f"{axis}.{alias}", shown(table[alias]), "a positive finite number")
        out[name] = to_si(value)
        del out[alias]
    return out


ROBUSTNESS_FIELDS = {
    "gain_margin_db": "a gain margin floor of at least 0 dB (0: none; 6 dB is the textbook floor)",
    "phase_margin_deg": "a phase margin floor in [0, 180) deg (0: none; 30-45 deg is the textbook floor)",
    "delay_margin_ms": "a delay margin floor of at least 0 ms (0: none)",
    "disk_margin": "a disk margin floor in [0, 2) (0: none; alpha is at most 2 at skew 0, 0.3-0.5 is the usual floor)",
    "nominal_gain_margin_db": "a gain margin floor on the nominal scenario of at least 0 dB (0: none; MIL-F-9490D: 6 dB)",
    "nominal_phase_margin_deg": "a phase margin floor on the nominal scenario in [0, 180) deg (0: none; MIL-F-9490D: 45 deg)",
    "disturbance_torque": f"a step torque of at least 0 N m, at most {MAX_TORQUE:g} N m (0: no disturbance test)",
    "disturbance_peak_deg": "a positive peak deviation [deg] (inf: no limit)",
    "disturbance_recovery": "a positive recovery time [s] (inf: no limit; judged within the horizon)",
    "disturbance_band_deg": "a band of at least 0 deg (0: the step's band, settling_band x step)",
}
"""The optional robustness requirements (issue 11) and, for a bad value, what was expected."""

RULE_CAPS = ("overshoot_cap", "peak_u_cap")
"""The recommendation rule's optional caps (issue 19; :attr:`Requirements.overshoot_cap`), positive numbers."""


def _valid_robustness(key: str, value: float) -> bool:
    """Whether ``value`` is a valid ``key`` of :data:`ROBUSTNESS_FIELDS` (NaN is never valid)."""
    if key in ("disturbance_peak_deg", "disturbance_recovery"):
        return value > 0
    upper = {"phase_margin_deg": 180.0, "nominal_phase_margin_deg": 180.0, "disk_margin": 2.0,
             "disturbance_torque": MAX_TORQUE}.get(key, math.inf)  # fmt: skip
    return 0 <= value < upper if upper != MAX_TORQUE else 0 <= value <= upper


def _robustness_requirements(table: dict[str, Any], source: str, axis: str) -> dict[str, float]:
    """The optional robustness requirements of an axis table, validated; missing ones keep their defaults."""
    out: dict[str, float] = {}
    for key, expected in ROBUSTNESS_FIELDS.items():
        if key not in table:
            continue
        value = _number(table[key])
        if value is None or math.isnan(value) or not _valid_robustness(key, value):
            raise InputError(source, f"{axis}.{key}", shown(table[key]), expected)
        out[key] = value
    return out


def _robustness(table: object, source: str) -> Robustness:
    if not isinstance(table, dict):
        raise InputError(source, "robustness", table, "a table")
    default = Robustness()
    names = [f.name for f in fields(Robustness)]
    out: dict[str, Any] = {}
    for key, value in table.items():
        field = f"robustness.{key}"
        if key not in names:
            raise InputError(source, field, value, _did_you_mean(key, names))
        if key == "models":
            if not isinstance(value, list) or not value or any(v not in ("identified", "first-principles") for v in value):
                raise InputError(source, field, value, 'a list of "identified" and/or "first-principles"')
            out[key] = tuple(value)
        elif key == "nominal":
            if not isinstance(value, bool):
                raise InputError(source, field, value, "true or false")
            out[key] = value
        elif key in ("actuator_tau", "delay") and isinstance(value, list) and len(value) > MAX_LIST:
            raise InputError(source, field, f"a list of {len(value)} values", f"a list of at most {MAX_LIST} values "
                             "(each one multiplies the scenarios a design is judged on)")  # fmt: skip
        elif key == "actuator_tau":
            taus = [_number(v) for v in value] if isinstance(value, list) else []
            if not taus or any(t is None or not MIN_ACTUATOR_TAU <= t <= MAX_ACTUATOR_TAU for t in taus):
                raise InputError(
                    source, field, shown(value),
                    f"a non-empty list of actuator time constants in [{MIN_ACTUATOR_TAU:g}, {MAX_ACTUATOR_TAU:g}] s "
                    "(faster makes the augmented plant singular, slower is no propeller)",
                )  # fmt: skip
            out[key] = tuple(t for t in taus if t is not None)
        elif key == "delay":
            if (
                not isinstance(value, list)
                or not value
                or any(isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_DELAY for v in value)
            ):
                raise InputError(source, field, shown(value), f"a non-empty list of integer delays in 0..{MAX_DELAY} samples")
            out[key] = tuple(value)
        else:
            spread = _number(value)
            if spread is None or not 0 <= spread < 1:
                raise InputError(source, field, shown(value), "a relative spread in [0, 1)")
            out[key] = spread
    return Robustness(**{n: out.get(n, getattr(default, n)) for n in names})
