"""Rig files (TOML): the rig's parameters (Table 1), actuators (Eq. 22-23) and axis models, as frozen dataclasses."""

from __future__ import annotations

import hashlib
import math
import sys
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from plant.errors import InputError, finite, shown
from plant.models import TransferFunction, discretise, first_principles_pitch

__all__ = [
    "AXES",
    "MAX_DELAY",
    "MAX_SAMPLE_TIME",
    "MIN_SAMPLE_TIME",
    "Actuator",
    "Imu",
    "Params",
    "Rig",
    "load_rig",
    "rig_file_data",
    "rig_from_text",
]

AXES = ("pitch", "roll", "yaw")
"""Axis names; pitch and roll are angle loops [rad], yaw is a rate loop [rad/s] (paper §3.2)."""

MAX_DELAY = 4
"""Largest computational delay [samples] the evaluator supports."""

MIN_SAMPLE_TIME = 1e-4
"""Shortest control loop period [s] a rig file may give: a 10 kHz loop. Faster is no attitude rig's loop, and a
tiny period makes every simulated horizon an absurd number of samples (1e-300 s: "Maximum allowed size exceeded")."""

MAX_SAMPLE_TIME = 1.0
"""Longest control loop period [s] a rig file may give: a 1 Hz loop. Slower cannot hold an attitude, and a huge
period leaves a horizon less than one sample long (1e6 s: a dimension error in the designer)."""

_TOP_LEVEL_KEYS = ("name", "sample_time", "u_max", "delay")
"""The top-level scalar keys a rig file has; an unknown one (a misspelling) is warned about, not refused."""


@dataclass(frozen=True)
class Params:
    """Physical parameters of the rig, SI (paper Table 1)."""

    inertia: float  #: I_y = I_x [kg m^2]
    damping: float  #: b_theta [N m s]
    mass: float  #: m [kg]
    cg_offset: float  #: r [m], CG below the pivot > 0, above (inverted rig) < 0
    arm: float  #: R, moment arm [m]
    arm_angle: float  #: alpha [rad]
    gravity: float  #: g [m/s^2]


@dataclass(frozen=True)
class Actuator:
    """First-order motor/propeller model ``gain / (tau s + 1)`` (Eq. 21): PWM -> N (thrust) or N m (torque)."""

    gain: float
    tau: float  #: time constant [s]


@dataclass(frozen=True)
class Imu:
    """The IMU's white noise and the complementary filter the loop runs on it (Eq. 1-2): a rig file's ``[imu]`` table.

    Each key is optional; the defaults are the figures quadtune has always judged with: 0.2 m/s^2 on each
    accelerometer axis (about 0.02 g, what an MPU-class accelerometer shows on a frame with spinning
    propellers), 0.005 rad/s (0.3 deg/s) on the gyro, standard deviations per sample, and the filter's
    t_c = 0.5 s. The command-noise claim of a design (``predicted.command_noise``) and ``tune sweep --noise``
    use them.
    """

    accel_noise: float = 0.2  #: accelerometer white noise, per axis and sample [m/s^2]
    gyro_noise: float = 0.005  #: gyro white noise per sample [rad/s]
    filter_time_constant: float = 0.5  #: complementary filter t_c (Eq. 2) [s]


@dataclass(frozen=True)
class Rig:
    """One rig: what :func:`load_rig` makes of a rig file.

    ``models[axis]`` maps a model name (``"identified"``, ``"first-principles"``) to the transfer
    function from actuator output to the axis output; the first entry is the nominal model.
    """

    name: str
    sample_time: float  #: control loop period [s]
    u_max: float  #: per-axis command limit [PWM]
    delay: int  #: nominal computational delay [samples]
    params: Params
    thrust: Actuator
    torque: Actuator
    models: dict[str, dict[str, TransferFunction]] = field(hash=False)
    source: str = "paper"
    sha256: str = ""
    uncertainty: dict[str, dict[str, float]] = field(default_factory=dict, hash=False)
    """Per axis, relative coefficient spreads identified from data (``[uncertainty.<axis>]``, written
    by ``tune identify``), exactly the tables the file has; see :func:`plant.uncertainty.robustness_for`."""
    imu: Imu = field(default_factory=Imu)  #: ``[imu]``: noise figures and the filter constant (defaults if absent)
    yaw_rate_ceiling: float | None = None
    """Largest yaw rate the rig may turn at [rad/s] (``[safety] yaw_rate_ceiling``: its slip ring, its cables),
    or None when the file states none: the PC's default then holds (:attr:`runtime.safety.SafetyLimits.yaw_rate_ceiling`)."""

    def actuator(self, axis: str) -> Actuator:
        """Thrust actuator for pitch and roll, torque actuator for yaw."""
        return self.torque if axis == "yaw" else self.thrust

    def axis_models(self, axis: str) -> dict[str, TransferFunction]:
        """The axis's models, nominal first; an :class:`InputError` if the rig has none."""
        if axis not in AXES:
            raise InputError("option", "axis", axis, "one of " + ", ".join(AXES))
        if not self.models.get(axis):
            raise InputError(self.source, f"models.{axis}", None, f"a model for the {axis} axis")
        return self.models[axis]

    def nominal_model(self, axis: str) -> tuple[str, TransferFunction]:
        """Name and transfer function of the nominal model of ``axis``."""
        name, tf = next(iter(self.axis_models(axis).items()))
        return name, tf


_ACTUATOR_KEYS = ("thrust", "torque")
_ACTUATOR_FIELDS = tuple(f.name for f in fields(Actuator))
_PARAMS_FIELDS = tuple(f.name for f in fields(Params))
_IMU_FIELDS = tuple(f.name for f in fields(Imu))


def load_rig(name_or_path: str | Path = "paper") -> Rig:
    """Load an embedded rig by name (``"paper"``) or a rig file by path."""
    text_path = Path(name_or_path)
    if text_path.suffix != ".toml" and not text_path.exists():
        embedded = resources.files("plant") / "rigs" / f"{name_or_path}.toml"
        if not embedded.is_file():
            raise InputError("option", "rig", str(name_or_path), "an embedded rig name (paper) or a path to a rig file")
        return rig_from_text(embedded.read_text(encoding="utf-8"), str(name_or_path))
    return rig_from_text(_read_text(text_path, str(text_path)), str(text_path))


def _read_text(path: Path, source: str) -> str:
    """The rig file's text; a file that cannot be read or is not UTF-8 (TOML is UTF-8) is an :class:`InputError`."""
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(source, "(file)", (exc.strerror or "unreadable").lower(), "a readable rig file (TOML)") from None
    except UnicodeDecodeError as exc:
        raise InputError(
            source, "(file)", f"byte 0x{exc.object[exc.start]:02x} at offset {exc.start}", "UTF-8 text (a rig file is TOML)"
        ) from None


def rig_file_data(rig: Rig) -> dict[str, Any]:
    """The parsed TOML of the file ``rig`` was loaded from, with the tables a rig file may add.

    A rig file may add keys to the format (docs/reference.md §13), for example the ``[uncertainty.<axis>]``
    ranges that ``tune identify`` writes; :func:`load_rig` keeps only what it knows, and this reads
    the rest back. The text must still hash to ``rig.sha256``, so the extra tables belong to the same
    file as the models; a file edited since it was loaded is an :class:`InputError`. A rig made in
    code (``sha256`` empty) has no file and gives ``{}``.
    """
    if not rig.sha256:
        return {}
    path = Path(rig.source)
    if path.suffix != ".toml" and not path.exists():  # an embedded rig, resolved as load_rig does
        text = (resources.files("plant") / "rigs" / f"{rig.source}.toml").read_text(encoding="utf-8")
    else:
        text = _read_text(path, rig.source)
    if hashlib.sha256(text.encode()).hexdigest() != rig.sha256:
        raise InputError(rig.source, "(file)", "changed since it was loaded", f"the rig file with sha256 {rig.sha256[:12]}...")
    return tomllib.loads(text)


def rig_from_text(text: str, source: str) -> Rig:
    """Parse and validate rig-file text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, "(syntax)", str(exc), "valid TOML") from None
    except ValueError as exc:  # an integer of more than sys.get_int_max_str_digits() digits
        raise InputError(source, "(syntax)", str(exc).split(":")[0], "valid TOML with numbers of a sensible size") from None
    except RecursionError:
        raise InputError(source, "(syntax)", "arrays or tables nested too deeply", "valid TOML of a sensible depth") from None
    _warn_unknown_keys(data, source)
    r = _Reader(data, source)
    params_table = r.table("params")
    params = Params(
        inertia=r.number(params_table, "params.inertia", positive=True),
        damping=r.number(params_table, "params.damping", nonnegative=True),
        mass=r.number(params_table, "params.mass", positive=True),
        cg_offset=r.number(params_table, "params.cg_offset"),
        arm=r.number(params_table, "params.arm", positive=True),
        arm_angle=r.number(params_table, "params.arm_angle"),
        gravity=r.number(params_table, "params.gravity", positive=True),
    )
    if not 0.0 < params.arm_angle < math.pi / 2:
        raise InputError(
            source, "params.arm_angle", params.arm_angle,
            "an angle in (0, pi/2) rad: thrust makes pitch torque through cos(alpha) and roll torque through sin(alpha), "
            "so both must be positive",
        )  # fmt: skip
    act = r.table("actuator")
    thrust = r.actuator(act, "thrust")
    torque = r.actuator(act, "torque")
    delay = data.get("delay", 1)
    if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= MAX_DELAY:
        raise InputError(source, "delay", shown(delay), f"an integer number of samples in 0..{MAX_DELAY}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise InputError(source, "name", name, "a non-empty string")
    sample_time = r.number(data, "sample_time", positive=True)
    if not MIN_SAMPLE_TIME <= sample_time <= MAX_SAMPLE_TIME:
        raise InputError(
            source, "sample_time", sample_time,
            f"a loop period in [{MIN_SAMPLE_TIME:g}, {MAX_SAMPLE_TIME:g}] s (a control loop between 1 Hz and 10 kHz)",
        )  # fmt: skip
    models = _models(data, params, source)
    _check_sampled(models, thrust, torque, sample_time, source)
    uncertainty = _uncertainty(data, source)
    imu = _imu(data, source)
    ceiling = None
    if "safety" in data:
        safety = r.table("safety")
        if "yaw_rate_ceiling" in safety:
            ceiling = r.number(safety, "safety.yaw_rate_ceiling", positive=True)
    return Rig(
        name=name,
        sample_time=sample_time,
        u_max=r.number(data, "u_max", positive=True),
        delay=delay,
        params=params,
        thrust=thrust,
        torque=torque,
        models=models,
        source=source,
        sha256=hashlib.sha256(text.encode()).hexdigest(),
        uncertainty=uncertainty,
        imu=imu,
        yaw_rate_ceiling=ceiling,
    )


def _imu(data: dict[str, Any], source: str) -> Imu:
    """The ``[imu]`` table, each key defaulting to :class:`Imu`'s."""
    table = data.get("imu", {})
    if not isinstance(table, dict):
        raise InputError(source, "imu", table, "an [imu] table")
    r = _Reader(data, source)
    default = Imu()
    values = {
        f.name: r.number(table, f"imu.{f.name}", nonnegative=True) if f.name in table else getattr(default, f.name)
        for f in fields(Imu)
    }
    return Imu(**values)


def _warn_unknown_keys(data: dict[str, Any], source: str) -> None:
    """One warning line on stderr per key a rig file misspells, which would otherwise leave the default in force.

    A rig file may add tables and keys to the format (docs/reference.md §13; ``tune identify`` adds ``[identification]``),
    so an unknown key is not refused: only unknown top-level scalars and unknown keys inside the tables whose
    every key is known (``[params]``, ``[actuator]``, ``[actuator.<name>]``) are reported, once per file and key in a process.
    """
    checks: list[tuple[str, dict[str, Any], tuple[str, ...]]] = []
    unknown_top = [k for k, v in data.items() if k not in _TOP_LEVEL_KEYS and not _is_table(v)]
    for key in unknown_top:
        _warn(source, key, _TOP_LEVEL_KEYS)
    params = data.get("params")
    if isinstance(params, dict):
        checks.append(("params.", params, _PARAMS_FIELDS))
    actuators = data.get("actuator")
    if isinstance(actuators, dict):
        checks.append(("actuator.", actuators, _ACTUATOR_KEYS))
        for name in _ACTUATOR_KEYS:
            if isinstance(actuators.get(name), dict):
                checks.append((f"actuator.{name}.", actuators[name], _ACTUATOR_FIELDS))
    imu = data.get("imu")
    if isinstance(imu, dict):
        checks.append(("imu.", imu, _IMU_FIELDS))
    for prefix, table, known in checks:
        for key in table:
            if key not in known:
                _warn(source, prefix + key, known)


def _is_table(value: object) -> bool:
    """A TOML table or array of tables: what a rig file may add."""
    return isinstance(value, dict) or (isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value))


_WARNED: set[tuple[str, str]] = set()
"""(file, key) pairs already warned about: a command loads its rig more than once, the user needs telling once."""


def _warn(source: str, key: str, known: tuple[str, ...]) -> None:
    if (source, key) in _WARNED:
        return
    _WARNED.add((source, key))
    print(f"tune: warning: {source}: unknown key {key!r} (ignored; known: {', '.join(known)})", file=sys.stderr)


def _uncertainty(data: dict[str, Any], source: str) -> dict[str, dict[str, float]]:
    """The ``[uncertainty.<axis>]`` tables, validated, as the file has them (roll's use of pitch's: ``plant.uncertainty``)."""
    tables = data.get("uncertainty", {})
    if not isinstance(tables, dict):
        raise InputError(source, "uncertainty", tables, "a table of [uncertainty.<axis>] tables")
    out: dict[str, dict[str, float]] = {}
    for axis in AXES:
        table = tables.get(axis)
        if table is None:
            continue
        if not isinstance(table, dict):
            raise InputError(source, f"uncertainty.{axis}", table, "a table of relative spreads")
        allowed = ("gain", "pole") if axis == "yaw" else ("gain", "damping", "stiffness")
        spreads: dict[str, float] = {}
        for name, value in table.items():
            field_name = f"uncertainty.{axis}.{name}"
            if name not in allowed:
                raise InputError(source, field_name, value, "one of " + ", ".join(allowed))
            if not (finite(value) and 0 <= value < 1):
                raise InputError(source, field_name, shown(value), "a relative spread in [0, 1) (wider: identify from more data)")
            spreads[name] = float(value)
        out[axis] = spreads
    for key in tables:
        if key not in AXES:
            raise InputError(source, f"uncertainty.{key}", key, "an axis: " + ", ".join(AXES))
    return out


def _models(data: dict[str, Any], params: Params, source: str) -> dict[str, dict[str, TransferFunction]]:
    tables = data.get("models", {})
    if not isinstance(tables, dict):
        raise InputError(source, "models", tables, "a table of [models.<axis>] tables")
    for axis in tables:
        if axis not in AXES:
            raise InputError(source, f"models.{axis}", axis, "an axis: " + ", ".join(AXES))
    first_principles = first_principles_pitch(**vars(params))
    models: dict[str, dict[str, TransferFunction]] = {}
    for axis in AXES:
        table = tables.get(axis, tables.get("pitch") if axis == "roll" else None) or {}
        if not isinstance(table, dict):
            raise InputError(source, f"models.{axis}", table, "a table")
        found: dict[str, TransferFunction] = {}
        for kind, tf in table.items():
            field_name = f"models.{axis}.{kind}"
            if kind != "identified":
                raise InputError(source, field_name, kind, "'identified' (the first-principles model comes from [params])")
            if not isinstance(tf, dict) or set(tf) != {"num", "den"}:
                raise InputError(source, field_name, tf, "{ num = [...], den = [...] }")
            for part in ("num", "den"):  # TransferFunction.checked would take an int too large for a float to an OverflowError
                if isinstance(tf[part], list) and not all(finite(c) for c in tf[part]):
                    raise InputError(source, f"{field_name}.{part}", shown(tf[part]), "a list of finite numbers")
            model = TransferFunction.checked(tf["num"], tf["den"], source, field_name)
            want = 1 if axis == "yaw" else 2
            if model.order != want:
                raise InputError(source, f"{field_name}.den", list(tf["den"]), f"a model of order {want} for {axis}")
            found[kind] = model
        if axis != "yaw":
            found["first-principles"] = first_principles
        models[axis] = found
    return models


def _check_sampled(
    models: dict[str, dict[str, TransferFunction]], thrust: Actuator, torque: Actuator, sample_time: float, source: str
) -> None:
    """Every model, with its actuator, must have finite coefficients and a finite ZOH form at ``sample_time``.

    Parameters that are each valid can still make Eq. 13 overflow (a tiny inertia divides them all),
    and a mode far faster than the loop overflows the matrix exponential of the sampled model.
    """
    for axis, table in models.items():
        actuator = torque if axis == "yaw" else thrust
        for kind, tf in table.items():
            field_name = "params" if kind == "first-principles" else f"models.{axis}.{kind}"
            finite = all(math.isfinite(c) for c in (*tf.num, *tf.den))
            if finite:
                with np.errstate(all="ignore"):  # the overflow is reported below, as the rig file's mistake
                    plant = discretise(tf, actuator.gain, actuator.tau, sample_time, delay=0)  # the delay is not in Phi, Gamma
                finite = bool(np.isfinite(plant.phi).all() and np.isfinite(plant.gamma).all())
            if not finite:
                den = ["s^2" if tf.order == 2 else "s", *(f"{c:.3g} s" for c in tf.den[1:-1]), f"{tf.den[-1]:.3g}"]
                what = "parameters (Table 1) whose Eq. 13 model has" if kind == "first-principles" else "a model with"
                raise InputError(
                    source, field_name, f"{tf.num[-1]:.3g} / ({' + '.join(den)})",
                    f"{what} finite coefficients and a finite ZOH form at the {sample_time:g} s sample time "
                    "(no mode far faster than the loop)",
                )  # fmt: skip


class _Reader:
    """Typed field access that names the file and field on failure."""

    def __init__(self, data: dict[str, Any], source: str) -> None:
        self.data = data
        self.source = source

    def table(self, key: str) -> dict[str, Any]:
        value = self.data.get(key)
        if not isinstance(value, dict):
            raise InputError(self.source, key, value, f"a [{key}] table")
        return value

    def number(self, table: dict[str, Any], dotted: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        key = dotted.rsplit(".", 1)[-1]
        value = table.get(key)
        if not finite(value):
            raise InputError(self.source, dotted, shown(value), "a finite number")
        if positive and value <= 0:
            raise InputError(self.source, dotted, value, "a positive number")
        if nonnegative and value < 0:
            raise InputError(self.source, dotted, value, "a number >= 0")
        return float(value)

    def actuator(self, table: dict[str, Any], key: str) -> Actuator:
        value = table.get(key)
        if not isinstance(value, dict):
            raise InputError(self.source, f"actuator.{key}", value, "{ gain = ..., tau = ... }")
        return Actuator(
            gain=self.number(value, f"actuator.{key}.gain", positive=True),
            tau=self.number(value, f"actuator.{key}.tau", positive=True),
        )
