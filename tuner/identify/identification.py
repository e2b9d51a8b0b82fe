"""System identification from run logs: the logged records and the identified model of one axis (paper §3.1.1, §3.2.1).

The workflow the paper ran in MATLAB, as `tune excite` and `tune identify` run it:

1. :func:`tuner.identify.excitation_profile.excitation_profile`: a PRBS, chirp or multistep command for one axis,
   as a profile file (:mod:`runtime.profile`, columns ``t, u_<axis>``) that ``tune deploy --profile`` plays.
2. :func:`read_record`: the run log's time, command and output columns (the rows of the ``run``
   phase when the log has phases; :mod:`runtime.runlog` names them).
3. :func:`identify_logs`: the command ``u`` [PWM] is turned into the actuator's output (thrust F [N]
   for pitch and roll, torque [N m] for yaw) through the rig's known actuator model (Eq. 21-23,
   :func:`actuator_output`), and ``y/F`` is identified as the rig file holds it: ``b0/(s^2 + a1 s + a0)``
   (Eq. 15) or ``b0/(s + a0)`` (Eq. 20), by :func:`plant.identify.identify`, with the rig's
   computational delay. The fit on a second log is MATLAB's ``compare`` fit.
4. :func:`tuner.identify.identified_rig.identified_rig_text`: the base rig file with the identified model in ``[models.<axis>]``,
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

import csv
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from plant.errors import InputError
from plant.identify import Identified, coloured_noise_std, fit_percent, identify, relative_uncertainty, simulate
from plant.identify_closed_loop import NoiseFree
from plant.rig import AXES, Actuator, Rig
from tuner.gainfile import GainFile

__all__ = [
    "DEFAULT_K_SIGMA",
    "DEFAULT_MIN_SPREAD",
    "OUTPUT_COLUMNS",
    "Comparison",
    "Identification",
    "Record",
    "actuator_output",
    "check_spread_options",
    "closed_loop_comparison",
    "identify_logs",
    "model_text",
    "read_record",
]

FloatArray = NDArray[np.float64]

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
    lines: tuple[int, ...] = ()  #: the file's line number of each sample, for messages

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
    twice = sorted({h for h in header if header.count(h) > 1})
    if twice:
        raise InputError(source, "(header)", ",".join(header), f"each column named once (twice: {', '.join(twice)})")
    for name, option in (("t", None), (ucol, "--input"), (ycol, "--output")):
        if name not in header:
            hint = f" (pick another with {option})" if option else ""
            raise InputError(source, name, None, f"a column named {name}{hint}; the log has {', '.join(header)}")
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
    return Record(source, t, np.array(columns[ucol]), np.array(columns[ycol]), ucol, ycol, tuple(kept))


def check_spread_options(k_sigma: float, min_spread: float) -> None:
    """``--k-sigma`` and ``--min-spread`` of :func:`identify` (``tune serve`` checks them before it queues a job)."""
    if not (math.isfinite(k_sigma) and k_sigma > 0.0):
        raise InputError("option", "--k-sigma", k_sigma, "a finite number of standard deviations > 0")
    if not (math.isfinite(min_spread) and 0.0 <= min_spread < 1.0):
        raise InputError("option", "--min-spread", min_spread, "a fraction in [0, 1) (0.05 is ±5 %)")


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
    closed_loop: str | None = None  #: the gain file of the law the log ran under (closed-loop IV), None: open loop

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
    closed_loop: str | Path | None = None,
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
    closed_loop : the gain file of the law ``log`` (and ``validate``) ran under: identified by closed-loop
        instrumental variables (:mod:`tuner.identify.closed_loop`), predictions are the noise-free closed loop's
    """
    check_spread_options(k_sigma, min_spread)
    record = read_record(log, axis, input_column=input_column, output_column=output_column)
    lag = rig.delay if delay is None else delay
    if closed_loop is not None:
        return _identify_closed_loop(record, closed_loop, axis, rig, order, lag, validate, input_column, output_column,
                                     k_sigma, min_spread)  # fmt: skip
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
            if np.ptp(other.command) == 0.0:  # the fit's denominator is then the noise alone: -2.6e16 % says nothing
                quiet = f"a validation log that excites {axis} (this one carries no excitation on that axis)"
                raise InputError(other.source, "u", f"constant {other.command[0]:g}", quiet)
            f_other = actuator_output(other.command, rig.actuator(axis), _sample_time(other))
            predicted = simulate(model, other.t, f_other, source=other.source)
            validation = Comparison(other, f_other, predicted, fit_percent(other.output, predicted))
    return Identification(axis, rig, model, estimation, validation, k_sigma, min_spread)


def _identify_closed_loop(
    record: Record,
    gain_file: str | Path,
    axis: str,
    rig: Rig,
    order: int | None,
    lag: int,
    validate: str | Path | None,
    input_column: str | None,
    output_column: str | None,
    k_sigma: float,
    min_spread: float,
) -> Identification:
    """:func:`identify_logs` of a log taken under the law of ``gain_file`` (:mod:`tuner.identify.closed_loop`)."""
    from tuner.identify.closed_loop import closed_loop_gain_file, identify_closed_loop_record

    gf = closed_loop_gain_file(gain_file, axis, rig)
    rec, force, loop = _closed_loop_record(record, gf, axis, rig, output_column)
    with _about(rec):
        n = (1 if axis == "yaw" else 2) if order is None else order
        model = identify_closed_loop_record(rec.t, force, rec.output, n, loop, rig, axis, delay=lag, source=rec.source)
    estimation = closed_loop_comparison(model, record, gf, rig, output_column=output_column)
    validation = None
    if validate is not None:
        other = read_record(validate, axis, input_column=input_column, output_column=output_column)
        validation = closed_loop_comparison(model, other, gf, rig, output_column=output_column)
    return Identification(axis, rig, model, estimation, validation, k_sigma, min_spread, str(gain_file))


def _closed_loop_record(
    record: Record, gf: GainFile, axis: str, rig: Rig, output_column: str | None
) -> tuple[Record, FloatArray, NoiseFree]:
    """The record with the filter's half-sample lead removed from its angle, the actuator's output, the noise-free loop."""
    from tuner.identify.closed_loop import centred_attitude, loop_record, noise_free_loop, on_ticks

    record = on_ticks(record, rig)
    with _about(record):
        loop = noise_free_loop(gf, rig, axis, loop_record(record.source, axis, gf, rig))
        force = actuator_output(record.command, rig.actuator(axis), _sample_time(record))
        if axis != "yaw" and output_column is None:
            record = replace(record, output=centred_attitude(record.source, axis, rig, record.output))
    return record, force, loop


def closed_loop_comparison(
    model: Identified, record: Record, gf: GainFile, rig: Rig, *, output_column: str | None = None
) -> Comparison:
    """``model`` closed in ``gf``'s law and driven by ``record``'s reference and excitation, beside the record.

    The record must come from a run of that law (its log's ``ref_<axis>`` and ``demand_<axis>`` columns);
    `tune autotune` sets the new design's verification flight beside the identified model's prediction so.
    """
    from tuner.identify.closed_loop import closed_loop_fit

    rec, force, loop = _closed_loop_record(record, gf, gf.axis, rig, output_column)
    predicted, fit = closed_loop_fit(model, loop, rec.output)
    return Comparison(rec, force, predicted, fit)


def model_text(axis: str, model: Identified) -> str:
    """The model as the paper prints it: ``theta(s)/F(s) = 60 / (s^2 + 3.3 s + 13.6)`` (Eq. 15, 20)."""
    den = model.den
    terms = ["s^2" if model.order == 2 else "s", *(f"{c:.4g} s" for c in den[1:-1]), f"{den[-1]:.4g}"]
    ratio = "r(s)/tau(s)" if axis == "yaw" else f"{'theta' if axis == 'pitch' else 'phi'}(s)/F(s)"
    return f"{ratio} = {model.num[0]:.4g} / ({' + '.join(terms)})"


def _sample_time(record: Record) -> float:
    return float((record.t[-1] - record.t[0]) / max(record.t.size - 1, 1))
