"""System identification from run logs: excitation profiles, logged records, the identified rig file (paper §3.1.1, §3.2.1).

The workflow the paper ran in MATLAB, as `tune excite` and `tune identify` run it:

1. :func:`excitation_profile`: a PRBS, chirp or multistep command for one axis, as a profile file
   (:mod:`runtime.profile`, columns ``t, u_<axis>``) that ``tune deploy --profile`` plays.
2. :func:`read_record`: the run log's time, command and output columns (the rows of the ``run``
   phase when the log has phases; :mod:`runtime.runlog` names them).
3. :func:`identify_logs`: the command ``u`` [PWM] is turned into the actuator's output (thrust F [N]
   for pitch and roll, torque [N m] for yaw) through the rig's known actuator model (Eq. 21-23,
   :func:`actuator_output`), and ``y/F`` is identified as the rig file holds it: ``b0/(s^2 + a1 s + a0)``
   (Eq. 15) or ``b0/(s + a0)`` (Eq. 20), by :func:`plant.identify.identify`, with the rig's
   computational delay. The fit on a second log is MATLAB's ``compare`` fit.
4. :func:`identified_rig_text`: the base rig file with the identified model in ``[models.<axis>]``,
   its uncertainty range in ``[uncertainty.<axis>]`` (read back by
   :func:`plant.uncertainty.robustness_for`) and the provenance in ``[identification.<axis>]``.

Why the actuator is taken as known rather than identified with the plant (a third-order ``y/u``):
it is what the paper does (Eq. 15 is θ/F; the actuator comes from a load cell, Eq. 22), it keeps the
rig file's meaning (models are "actuator output -> axis output" and the tuner adds the actuator and
its uncertain lag itself), and a 0.1 s actuator pole beside 3.7 rad/s plant modes is poorly
identifiable from attitude data alone: three free denominator coefficients would trade the
actuator's lag against the plant's damping.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import json
import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from plant import excitation
from plant.errors import InputError
from plant.identify import Identified, coloured_noise_std, fit_percent, identify, relative_uncertainty, simulate
from plant.models import discretise
from plant.rig import AXES, Actuator, Rig, rig_file_data, rig_from_text
from runtime.profile import Profile
from runtime.safety import SafetyLimits

__all__ = [
    "DEFAULT_K_SIGMA",
    "DEFAULT_MIN_SPREAD",
    "OUTPUT_COLUMNS",
    "SIGNALS",
    "Comparison",
    "Identification",
    "Record",
    "actuator_output",
    "excitation_profile",
    "identified_rig_text",
    "identify_logs",
    "model_text",
    "predicted_peak",
    "read_record",
    "rig_excitation",
    "write_identified_rig",
]

FloatArray = NDArray[np.float64]

SIGNALS = ("prbs", "chirp", "multistep")
"""Excitation signals `tune excite` writes (:mod:`plant.excitation`)."""

OUTPUT_COLUMNS = {"pitch": "pitch", "roll": "roll", "yaw": "yaw_rate"}
"""The run-log column each axis's model outputs: the estimated angle [rad], the yaw gyro rate [rad/s]."""

DEFAULT_K_SIGMA = 3.0
"""Standard deviations each side of the estimate that the written uncertainty range spans."""

DEFAULT_MIN_SPREAD = 0.05
"""Smallest relative half-range of a coefficient in the written uncertainty range (±5 %).

The standard deviations measure how much the noise moves the estimate, not how wrong the model
is. In four 60 s PRBS runs of the paper's pitch model with IMU noise and gyro bias through the
complementary filter (Eq. 1-2), the stiffness a0 came out 0.9-1.6 % high every time while its
±3 std was ±0.5-0.9 %: the filter's lag and bias are a systematic error the noise statistics do not
see. The actuator model that turns the command into thrust (Eq. 22-23) is itself identified, and a
rig drifts with battery voltage and temperature. A robust set narrower than this floor would let
the tuner buy speed with a margin the rig does not have.
"""

QUIET = 1.0
"""Time at rest [s] before an excitation starts: the record begins at rest, as identification assumes."""

DEFAULT_PEAK = 2.0 / 3.0
"""Largest predicted |pitch| or |roll| of a default-amplitude excitation, as a fraction of the safety envelope."""

# Defaults per axis, for the paper's rig (Eq. 15, 20 with Eq. 22-23): a 2 PWM step settles at 15 deg
# of pitch, 10 PWM at 1.5 rad/s of yaw rate. The PRBS clock is about a third of the rise time of the
# axis (pitch 0.3 s, yaw rate 1.8 s), the multistep holds a few time constants, and the chirp spans
# the modes (pitch 0.59 Hz, yaw pole 0.19 Hz) by a decade below and several times above.
_AMPLITUDE = {"pitch": 2.0, "roll": 2.0, "yaw": 10.0}  # PWM
_PRBS_HOLD = {"pitch": 0.1, "roll": 0.1, "yaw": 0.5}  # s
_MULTISTEP_HOLD = {"pitch": 1.0, "roll": 1.0, "yaw": 2.0}  # s, shortest; the longest is 4 times it
_CHIRP_BAND = {"pitch": (0.05, 2.0), "roll": (0.05, 2.0), "yaw": (0.02, 1.0)}  # Hz


# ---------------------------------------------------------------------- excitation


def excitation_profile(
    axis: str,
    signal: str,
    sample_time: float,
    *,
    amplitude: float | None = None,
    duration: float = 60.0,
    hold: float | None = None,
    seed: int = 0,
) -> Profile:
    """An open-loop excitation of ``axis`` [PWM around hover], at rest for :data:`QUIET` s first.

    Parameters
    ----------
    axis : pitch, roll or yaw
    signal : prbs, chirp or multistep (:mod:`plant.excitation`)
    sample_time : the loop's period [s]; the signal changes only on its ticks
    amplitude : PRBS level, chirp peak or largest multistep level [PWM]; default 2 (pitch, roll), 10 (yaw)
    duration : length of the excitation [s]
    hold : PRBS clock period or shortest multistep hold [s] (the longest is 4 times it);
        default 0.1 s (pitch, roll) or 0.5 s (yaw) for a PRBS, 1 s or 2 s for a multistep
    seed : seed of the PRBS or multistep

    Returns
    -------
    Profile
        Breakpoints only where the command changes; the last value holds until the end.
    """
    if axis not in AXES:
        raise InputError("option", "--axis", axis, "one of " + ", ".join(AXES))
    amp = _AMPLITUDE[axis] if amplitude is None else amplitude
    if signal == "prbs":
        t, u = excitation.prbs(duration, sample_time, amp, seed=seed, min_hold=_PRBS_HOLD[axis] if hold is None else hold)
    elif signal == "multistep":
        shortest = _MULTISTEP_HOLD[axis] if hold is None else hold
        t, u = excitation.multistep(duration, sample_time, amp, seed=seed, hold=(shortest, 4.0 * shortest))
    elif signal == "chirp":
        if hold is not None:
            raise InputError("option", "--hold", hold, "no hold for a chirp (it sweeps its band continuously)")
        t, u = excitation.chirp(duration, sample_time, amp, *_CHIRP_BAND[axis])
    else:
        raise InputError("option", "--signal", signal, "one of " + ", ".join(SIGNALS))
    t, u = t[:-1], u[:-1]  # the last sample is the end of the profile, not a value to hold
    changes = np.flatnonzero(np.r_[True, np.diff(u) != 0.0])
    times = (0.0, *(QUIET + float(t[i]) for i in changes))
    values = (0.0, *(float(u[i]) for i in changes))
    return Profile(times, QUIET + duration, excitations={axis: values})


def predicted_peak(rig: Rig, axis: str, profile: Profile) -> float | None:
    """Largest |output| [rad, yaw rad/s] the rig's nominal model predicts for ``profile``'s excitation of ``axis``.

    None when the nominal model is open-loop unstable (the profile must then be played under a
    stabilising design, and this prediction would mean nothing).
    """
    _, model = rig.nominal_model(axis)
    if np.any(np.real(model.poles()) >= 0.0):
        return None
    ts = rig.sample_time
    act = rig.actuator(axis)
    plant = discretise(model, act.gain, act.tau, ts, rig.delay)
    k = np.arange(round(profile.end / ts))
    u = np.array([profile.excitation(axis, profile.index(float(kk) * ts)) for kk in k])
    u = np.r_[np.zeros(rig.delay), u][: u.size]
    num, den = scipy.signal.ss2tf(plant.phi, plant.gamma[:, None], plant.cy[None, :], np.zeros((1, 1)))
    y = scipy.signal.lfilter(np.ravel(num), np.ravel(den), u)
    return float(np.max(np.abs(y)))


def rig_excitation(
    rig: Rig,
    axis: str,
    signal: str,
    *,
    amplitude: float | None = None,
    duration: float = 60.0,
    hold: float | None = None,
    seed: int = 0,
    limits: SafetyLimits | None = None,
) -> tuple[Profile, float | None]:
    """:func:`excitation_profile` at the rig's sample time, kept inside the safety envelope; and its predicted peak.

    For pitch and roll the rig's nominal model predicts the response (:func:`predicted_peak`). The
    default amplitude is scaled down, if need be, so that the prediction stays within
    :data:`DEFAULT_PEAK` of the envelope (the model is linear: the peak scales with the amplitude);
    an ``amplitude`` given whose prediction reaches the envelope is an :class:`InputError`. The peak
    is None for an open-loop unstable axis, which must be excited under a stabilising design.
    """
    envelope = (limits or SafetyLimits()).envelope
    profile = excitation_profile(axis, signal, rig.sample_time, amplitude=amplitude, duration=duration, hold=hold, seed=seed)
    peak = predicted_peak(rig, axis, profile)
    if peak is None or axis == "yaw" or peak < (envelope if amplitude is not None else DEFAULT_PEAK * envelope):
        return profile, peak
    if amplitude is not None:
        raise InputError(
            "option", "--amplitude", amplitude,
            f"a level whose response stays inside the ±{math.degrees(envelope):g} deg safety envelope "
            f"(the rig's nominal model predicts {math.degrees(peak):.1f} deg)",
        )  # fmt: skip
    scaled = _AMPLITUDE[axis] * DEFAULT_PEAK * envelope / peak
    profile = excitation_profile(axis, signal, rig.sample_time, amplitude=scaled, duration=duration, hold=hold, seed=seed)
    return profile, predicted_peak(rig, axis, profile)


# ---------------------------------------------------------------------- records


@dataclass(frozen=True)
class Record:
    """One logged input/output record of an axis."""

    source: str  #: the log file
    t: FloatArray  #: sample times [s]
    command: FloatArray  #: per-axis command u [PWM around hover]
    output: FloatArray  #: measured output [rad, yaw rate rad/s]
    input_column: str
    output_column: str

    def column(self, field: str) -> str:
        """The log column an error about ``t``, ``u`` or ``y`` concerns."""
        return {"t": "t", "u": self.input_column, "y": self.output_column}.get(field, field)


def read_record(path: str | Path, axis: str, *, input_column: str | None = None, output_column: str | None = None) -> Record:
    """Read the time, command and output columns of ``axis`` from a run log (CSV with a header row).

    The defaults are the run log's (:mod:`runtime.runlog`): ``t``, ``u_<axis>`` and ``pitch``,
    ``roll`` or ``yaw_rate``. When the log has a ``phase`` column only the ``run`` rows are kept
    (preflight, arming and the spin-up are not part of the experiment). A last line without its
    newline, the row a crash interrupted, is dropped as :func:`runtime.runlog.read_log` drops it.
    Every problem is an :class:`InputError` naming the file, the column and the line.
    """
    source = str(path)
    if axis not in AXES:
        raise InputError("option", "--axis", axis, "one of " + ", ".join(AXES))
    ucol = input_column or f"u_{axis}"
    ycol = output_column or OUTPUT_COLUMNS[axis]
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "(file)", source, f"a readable run log (CSV): {exc}") from None
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = [(n, row) for n, row in enumerate(csv.reader(text.splitlines()), start=1) if row]
    if not rows:
        raise InputError(source, "(header)", "", "a header row naming the columns (t, u_<axis>, ...)")
    header = [h.strip() for h in rows[0][1]]
    for name, option in (("t", None), (ucol, "--input"), (ycol, "--output")):
        if name not in header:
            hint = f" (pick another with {option})" if option else ""
            raise InputError(source, name, "(missing)", f"a column named {name}{hint}; the log has {', '.join(header)}")
    where = {name: header.index(name) for name in ("t", ucol, ycol)}
    phase = header.index("phase") if "phase" in header else None
    columns: dict[str, list[float]] = {name: [] for name in where}
    kept: list[int] = []  # line numbers of the rows kept
    for n, cells in rows[1:]:
        if len(cells) != len(header):
            raise InputError(source, f"line {n}", ",".join(cells), f"{len(header)} comma-separated values, one per column")
        if phase is not None and cells[phase].strip() != "run":
            continue
        for name, i in where.items():
            try:
                value = float(cells[i])
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise InputError(source, name, cells[i].strip(), f"a finite number (line {n})")
            columns[name].append(value)
        kept.append(n)
    if not columns["t"]:
        expected = "rows of the run phase (the profile playing)" if phase is not None else "data rows below the header"
        raise InputError(source, "phase" if phase is not None else "t", "no rows", expected)
    t = np.array(columns["t"])
    back = np.flatnonzero(np.diff(t) <= 0.0)
    if back.size:
        i = int(back[0]) + 1
        raise InputError(source, "t", float(t[i]), f"strictly increasing times (line {kept[i]} is not after line {kept[i - 1]})")
    return Record(source, t, np.array(columns[ucol]), np.array(columns[ycol]), ucol, ycol)


@contextmanager
def _about(record: Record) -> Iterator[None]:
    """Re-raise an error about the arrays ``t``, ``u``, ``y`` as one about the record's file and columns."""
    try:
        yield
    except InputError as exc:
        if exc.source not in (record.source, "data"):
            raise
        raise InputError(record.source, record.column(exc.field), exc.value, exc.expected) from None


def actuator_output(command: FloatArray, actuator: Actuator, sample_time: float) -> FloatArray:
    """Actuator output [N or N m] that drives the plant, from the held command [PWM] (Eq. 21-23).

    ``gain/(tau s + 1)`` is simulated exactly under the zero-order hold of the command, from rest,
    and each sample is its *mean* over the interval the command is held:
    ``F̄_k = g u_k + (F_k - g u_k) (tau/Ts) (1 - e^(-Ts/tau))``. Holding that mean reproduces the
    plant's response to the continuous F to second order in Ts; holding the sampled ``F_k`` instead
    would lag it by half a sample, which biases Eq. 15's coefficients by 1-2 %.
    """
    g, tau = actuator.gain, actuator.tau
    a = math.exp(-sample_time / tau)
    start = scipy.signal.lfilter([0.0, (1.0 - a) * g], [1.0, -a], command)  # F_k, the state when u_k starts
    return np.asarray(g * command + (start - g * command) * (tau / sample_time) * (1.0 - a), dtype=np.float64)


# ---------------------------------------------------------------------- identification


@dataclass(frozen=True)
class Comparison:
    """A record set beside the identified model's prediction of it (Figs. 6, 8, 10)."""

    record: Record
    actuator: FloatArray  #: actuator output the model was driven with [N or N m]
    predicted: FloatArray  #: the model's output [rad, yaw rate rad/s]
    fit: float  #: ``100 (1 - ||y - ŷ|| / ||y - mean(y)||)`` [%], MATLAB's compare


@dataclass(frozen=True)
class Identification:
    """The identified model of one axis, with what it was identified from and how well it predicts."""

    axis: str
    rig: Rig  #: the base rig: actuator model, delay and everything the written rig file keeps
    model: Identified  #: ``std`` allows for coloured noise (:func:`plant.identify.coloured_noise_std`)
    estimation: Comparison
    validation: Comparison | None
    k_sigma: float
    min_spread: float = DEFAULT_MIN_SPREAD  #: floor of every relative half-range, see :data:`DEFAULT_MIN_SPREAD`

    @property
    def spreads(self) -> dict[str, float]:
        """Relative half-ranges ``max(k_sigma std / |value|, min_spread)``, the ``[uncertainty.<axis>]`` table."""
        return {k: max(v, self.min_spread) for k, v in relative_uncertainty(self.model, self.k_sigma).items()}


def identify_logs(
    log: str | Path,
    axis: str,
    rig: Rig,
    *,
    order: int | None = None,
    input_column: str | None = None,
    output_column: str | None = None,
    validate: str | Path | None = None,
    delay: int | None = None,
    k_sigma: float = DEFAULT_K_SIGMA,
    min_spread: float = DEFAULT_MIN_SPREAD,
) -> Identification:
    """Identify ``axis`` from the run log ``log`` and, if given, cross-validate on the log ``validate``.

    Parameters
    ----------
    log, validate : run logs (CSV); see :func:`read_record` for the columns
    axis : pitch, roll or yaw
    rig : the rig whose actuator model (Eq. 22-23) turns the command into F or torque
    order : 2 (pitch, roll: Eq. 15) or 1 (yaw rate: Eq. 20), the default for the axis
    input_column, output_column : other columns than ``u_<axis>`` and the axis's output
    delay : input delay [samples]; default the rig's computational delay, the runtime's (the
        command logged on a tick drives the motors ``delay`` ticks later)
    k_sigma : standard deviations each side of the estimate in :attr:`Identification.spreads`
    min_spread : smallest relative half-range in :attr:`Identification.spreads` (0.05 is ±5 %)
    """
    if not (math.isfinite(k_sigma) and k_sigma > 0.0):
        raise InputError("option", "--k-sigma", k_sigma, "a finite number of standard deviations > 0")
    if not (math.isfinite(min_spread) and 0.0 <= min_spread < 1.0):
        raise InputError("option", "--min-spread", min_spread, "a fraction in [0, 1) (0.05 is ±5 %)")
    record = read_record(log, axis, input_column=input_column, output_column=output_column)
    lag = rig.delay if delay is None else delay
    with _about(record):
        if np.ptp(record.command) == 0.0:
            raise InputError(record.source, "u", f"constant {record.command[0]:g}", "a varying excitation (tune excite)")
        force = actuator_output(record.command, rig.actuator(axis), _sample_time(record))
        raw = identify(record.t, force, record.output, (1 if axis == "yaw" else 2) if order is None else order,
                       delay=lag, source=record.source)  # fmt: skip
        std = coloured_noise_std(raw, record.t, force, record.output, source=record.source)
    model = replace(raw, std=std)
    estimation = Comparison(record, force, simulate(model, record.t, force, source=record.source), raw.fit_estimation)
    validation = None
    if validate is not None:
        other = read_record(validate, axis, input_column=input_column, output_column=output_column)
        with _about(other):
            f_other = actuator_output(other.command, rig.actuator(axis), _sample_time(other))
            predicted = simulate(model, other.t, f_other, source=other.source)
            validation = Comparison(other, f_other, predicted, fit_percent(other.output, predicted))
    return Identification(axis, rig, model, estimation, validation, k_sigma, min_spread)


def model_text(axis: str, model: Identified) -> str:
    """The model as the paper prints it: ``theta(s)/F(s) = 60 / (s^2 + 3.3 s + 13.6)`` (Eq. 15, 20)."""
    den = model.den
    terms = ["s^2" if model.order == 2 else "s", *(f"{c:.4g} s" for c in den[1:-1]), f"{den[-1]:.4g}"]
    ratio = "r(s)/tau(s)" if axis == "yaw" else f"{'theta' if axis == 'pitch' else 'phi'}(s)/F(s)"
    return f"{ratio} = {model.num[0]:.4g} / ({' + '.join(terms)})"


def _sample_time(record: Record) -> float:
    return float((record.t[-1] - record.t[0]) / max(record.t.size - 1, 1))


# ---------------------------------------------------------------------- the rig file


def identified_rig_text(ident: Identification, destination: str = "rig file") -> str:
    """The base rig file with ``ident``'s model, uncertainty range and provenance for its axis.

    Everything else of the base file is kept, including tables it adds to the format; its comments
    are not (the file is written anew from its data). The rig is renamed ``<base>-identified``.
    When pitch is identified and the base gives roll no model of its own, roll keeps following
    pitch (the paper's pitch/roll model, Eq. 15). ``destination`` names the text in errors. A log
    at another sample time than the rig's is an :class:`InputError`.
    """
    base = copy.deepcopy(rig_file_data(ident.rig))
    if not base:
        raise InputError("option", "--rig", ident.rig.name, "a rig loaded from a rig file or the embedded paper rig")
    logged = float(np.median(np.diff(ident.estimation.record.t)))  # the median: a few ticks lost to overruns do not count
    if not math.isclose(logged, ident.rig.sample_time, rel_tol=1e-3):
        # the rig file's delay and the tuner's discretisation are in the rig's samples; a model from a log at
        # another rate belongs in a rig file of that rate
        raise InputError(
            ident.estimation.record.source, "t", f"{logged:g} s sample time",
            f"the {ident.rig.sample_time:g} s of rig {ident.rig.name!r} to write a rig file from it "
            f"(or a --rig whose sample_time is {logged:g} s)",
        )  # fmt: skip
    axis, m = ident.axis, ident.model
    base["name"] = ident.rig.name if ident.rig.name.endswith("-identified") else f"{ident.rig.name}-identified"
    base.setdefault("models", {})[axis] = {"identified": {"num": list(m.num), "den": list(m.den)}}
    base.setdefault("uncertainty", {})[axis] = ident.spreads
    base.setdefault("identification", {})[axis] = _provenance(ident)
    act = ident.rig.actuator(axis)
    header = [
        f"# Written by `tune identify` from {ident.estimation.record.source}, on rig {ident.rig.name!r} ({ident.rig.source}).",
        f"# [models.{axis}] identified: the {axis} output over the actuator's output, the logged command turned into",
        f"# {'torque' if axis == 'yaw' else 'thrust'} by the rig's actuator {act.gain:g}/({act.tau:g} s + 1) (Eq. 21-23).",
        f"# [uncertainty.{axis}]: ±{ident.k_sigma:g} std of each coefficient, relative, at least ±{100 * ident.min_spread:g} %",
        "# (for what the noise does not show: model structure, the actuator model, drift); plant.uncertainty.robustness_for.",
    ]
    text = "\n".join(header) + "\n" + _toml(base)
    rig_from_text(text, destination)  # the file must load as a rig before it is written
    return text


def write_identified_rig(path: str | Path, ident: Identification, *, force: bool = False) -> Path:
    """Write :func:`identified_rig_text` to ``path``; an existing file only with ``force``."""
    p = Path(path)
    if p.exists() and not force:
        raise InputError(str(p), "(file)", str(p), "a path that does not exist yet (pass --force to overwrite)")
    text = identified_rig_text(ident, str(p))
    p.write_text(text)
    return p


def _provenance(ident: Identification) -> dict[str, Any]:
    m, est, val = ident.model, ident.estimation, ident.validation
    out: dict[str, Any] = {
        "log": est.record.source,
        "log_sha256": _sha256(est.record.source),
        "columns": [est.record.input_column, est.record.output_column],
        "samples": int(est.record.t.size),
        "sample_time": m.sample_time,
        "delay": m.delay,
        "fit_estimation": round(est.fit, 3),
        "offset": m.offset,
        "std": dict(zip(m.parameter_names, m.std, strict=True)),
        "k_sigma": ident.k_sigma,
        "min_spread": ident.min_spread,
        "created": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    if val is not None:
        source = val.record.source
        out |= {"validation": source, "validation_sha256": _sha256(source), "fit_validation": round(val.fit, 3)}
    return out


def _sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml(data: dict[str, Any]) -> str:
    """TOML text of ``data``: tables at the first two levels as ``[a.b]`` headers, deeper ones inline.

    That is the layout of a rig file (``[params]``, ``[models.pitch]`` with ``identified = {...}``);
    ``tomllib.loads`` gives ``data`` back.
    """
    lines: list[str] = []

    def table(path: tuple[str, ...], value: dict[str, Any]) -> None:
        nested = {k: v for k, v in value.items() if isinstance(v, dict) and len(path) < 2}
        flat = {k: v for k, v in value.items() if k not in nested}
        if path and (flat or not nested):
            lines.extend(("", "[" + ".".join(_key(p) for p in path) + "]"))
        lines.extend(f"{_key(k)} = {_value(v)}" for k, v in flat.items())
        for k, v in nested.items():
            table((*path, k), v)

    table((), data)
    return "\n".join(lines) + "\n"


def _key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    return str(value.isoformat())  # TOML dates and times, as tomllib gives them
