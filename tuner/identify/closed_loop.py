"""Closed-loop identification from a run log taken under a known law: the record, the noise-free loop, the estimate.

A run log of `tune deploy GAIN_FILE --profile ...` (or of `tune autotune`'s excitation stage) holds
what the law saw and sent: the reference ``ref_<axis>``, the command ``u_<axis>`` (the law's output
plus any excitation added after it) and the law's demand ``demand_<axis>`` before its clamp. The
excitation added at the plant input is ``u - clamp(demand)``; with the reference it is everything
external that drove the loop. :func:`noise_free_loop` closes the gain file's own law (the one the
runtime runs: :func:`tuner.deploy.validate.law_for`) around a candidate model, ZOH-discretised with
the rig's actuator and delay (:func:`plant.models.discretise`), and drives it with those external
signals alone: the instruments of :func:`plant.identify_closed_loop.identify_closed_loop`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from plant.errors import InputError
from plant.identify import Identified, fit_percent
from plant.identify_closed_loop import NoiseFree, identify_closed_loop
from plant.models import TransferFunction, discretise
from plant.rig import Rig
from runtime.loop import _runnable as runnable
from runtime.runlog import read_log
from tuner.deploy.validate import law_for
from tuner.gainfile import GainFile, load_gain_file

__all__ = [
    "LoopRecord",
    "centred_attitude",
    "closed_loop_fit",
    "closed_loop_gain_file",
    "identify_closed_loop_record",
    "loop_record",
    "noise_free_loop",
    "on_ticks",
]

if TYPE_CHECKING:
    from tuner.identify.identification import Record

FloatArray = NDArray[np.float64]

DIVERGED = 10.0
"""A noise-free loop whose |output| passes this [rad, rad/s] diverged (the law does not hold the candidate)."""


@dataclass(frozen=True)
class LoopRecord:
    """The external signals of a closed-loop run of one axis, per sample."""

    reference: FloatArray  #: the law's reference [rad, yaw rad/s]
    excitation: FloatArray  #: added to the law's command [PWM]


def loop_record(path: str | Path, axis: str, gf: GainFile, rig: Rig) -> LoopRecord:
    """The reference and the excitation added after the law, on the run rows of the log (those identification reads)."""
    from tuner.identify.identification import read_record

    try:
        logged = read_record(path, axis, input_column=f"ref_{axis}", output_column=f"demand_{axis}")
    except InputError as exc:
        if exc.field != f"demand_{axis}" or exc.value != "nan":
            raise
        expected = f"the law's demand on every run row: a log of a run under {gf.source} (this one ran {axis} without a law)"
        raise InputError(exc.source, exc.field, exc.value, expected) from None
    refs = on_ticks(logged, rig, hold=True)
    commands = on_ticks(read_record(path, axis), rig)
    u_max = min(gf.u_max, rig.u_max)
    law_output = np.clip(refs.output, -u_max, u_max)
    return LoopRecord(refs.command, commands.command - law_output)


def centred_attitude(path: str | Path, axis: str, rig: Rig, logged: FloatArray) -> FloatArray:
    """The complementary filter's angle of the run rows re-run with the gyro integrated by the trapezoid rule [rad].

    The runtime's filter (Eq. 1-2, :func:`runtime.estimator.blend`) integrates the rate sampled at the end of
    each interval (``theta_(n-1) + w_n dt``), so above its crossover ``1/t_c`` its angle leads the rig's by half
    a sample, ``dt/2 theta_dot``. Between the sampled loop's one-sample delay and that lead, a model fitted to
    the filter's angle sees half a sample too little delay: its damping ``a1`` came out 4 % high on the
    simulator (10 % on the inverted rig) with no noise at all, and within 0.05 % on the rig's true angle.
    Integrating ``(w_(n-1) + w_n)/2`` instead removes the lead; the accelerometer term (the filter's low
    band) is the same. The logged rate and accelerometer are what the law saw, so this is the same data.
    """
    from runtime.estimator import accel_attitude

    log = read_log(path)
    run = log["phase"] == "run"
    t = np.asarray(log["t"], dtype=float)[run]
    if t.size < 2:
        return logged
    k = np.round((t - t[0]) / rig.sample_time)
    grid = np.arange(k[-1] + 1)  # the ticks on_ticks fills: a missed one's rate and accelerometer interpolated
    rate = np.interp(grid, k, np.asarray(log[f"{axis}_rate"], dtype=float)[run])
    accel = np.column_stack([np.interp(grid, k, np.asarray(log[f"accel_{c}"], dtype=float)[run]) for c in "xyz"])
    if rate.size != logged.size or not (np.all(np.isfinite(rate)) and np.all(np.isfinite(accel))):
        return logged
    measured = np.array([getattr(accel_attitude((float(a[0]), float(a[1]), float(a[2]))), axis) for a in accel])
    dt = rig.sample_time
    a = rig.imu.filter_time_constant / (rig.imu.filter_time_constant + dt)
    out = np.empty_like(logged)
    out[0] = logged[0]
    for k in range(1, out.size):
        out[k] = a * (out[k - 1] + 0.5 * (rate[k - 1] + rate[k]) * dt) + (1.0 - a) * measured[k]
    return out


MISSED = 0.01
"""Largest share of a run's ticks the loop may have missed (overruns) for the run to be identified."""

LONGEST_GAP = 5
"""Most consecutive ticks a run may have missed for it to be identified."""


def on_ticks(record: Record, rig: Rig, *, hold: bool = False) -> Record:
    """``record`` on every tick from its first to its last: a tick the loop missed (an overrun) filled in.

    A real-time loop held up past a deadline skips that tick: no row is logged, no command is sent, and the rig
    holds its last one. So the command of a missed tick is the previous tick's (zero-order hold, what the
    rig did); the output is interpolated between its neighbours (``hold``: held too, for a reference or a
    demand). A run with more than :data:`MISSED` of its ticks missed, or :data:`LONGEST_GAP` in a row, is
    refused: it measured the machine more than the rig.
    """
    ts = rig.sample_time
    k = np.round((record.t - record.t[0]) / ts).astype(int)
    ticks = int(k[-1]) + 1
    if ticks == k.size:
        return record
    gaps = np.diff(k)
    missed = ticks - k.size
    if missed > MISSED * ticks or np.any(gaps > LONGEST_GAP + 1) or np.any(gaps < 1):
        raise InputError(
            record.source, "t", f"{missed} of {ticks} ticks missed (the longest gap {int(gaps.max()) - 1})",
            f"a run whose loop kept its deadlines: at most {100 * MISSED:g} % of the ticks missed, {LONGEST_GAP} in a row "
            "(a machine busy enough to miss more holds up the rig's loop too: fly it again on a quieter one)",
        )  # fmt: skip
    grid = np.arange(ticks)
    before = np.searchsorted(k, grid, side="right") - 1
    output = record.output[before] if hold else np.interp(grid, k, record.output)
    lines = tuple(record.lines[i] for i in before) if record.lines else ()
    return replace(record, t=record.t[0] + grid * ts, command=record.command[before], output=output, lines=lines)


def closed_loop_gain_file(path: str | Path, axis: str, rig: Rig) -> GainFile:
    """The gain file a closed-loop log was taken under: its axis and sample time must be the log's and the rig's."""
    gf = load_gain_file(path)
    if gf.axis != axis:
        raise InputError(str(path), "axis", gf.axis, f"the gain file of the {axis} law the log ran (--closed-loop)")
    if not math.isclose(gf.sample_time, rig.sample_time, rel_tol=1e-9):
        raise InputError(str(path), "sample_time", gf.sample_time, f"the rig's {rig.sample_time:g} s")
    return gf


def noise_free_loop(gf: GainFile, rig: Rig, axis: str, signals: LoopRecord) -> NoiseFree:
    """The loop of ``gf``'s law around a candidate ``num/den`` (with the output offset the law sees), noise-free.

    Timing is the runtime's: on tick ``k`` the law reads ``y[k]``, its command plus the excitation goes
    out and drives the actuator from tick ``k + delay`` on (the evaluator's convention). Returns the
    actuator's input command ``u`` [PWM] and the measured output [rad, rad/s] per tick.
    """
    act = rig.actuator(axis)
    ts = rig.sample_time
    gains = law_for(gf, rig)

    def loop(num: tuple[float, ...], den: tuple[float, ...], offset: float) -> tuple[FloatArray, FloatArray] | None:
        d = discretise(TransferFunction(num, den), act.gain, act.tau, ts, rig.delay)
        law = runnable(gains, ts)
        law.reset()
        n = signals.reference.size
        u = np.zeros(n)
        y = np.zeros(n)
        x = np.zeros(d.phi.shape[0])
        for k in range(n):
            y[k] = float(d.cy @ x) + offset
            if not abs(y[k]) < DIVERGED:
                return None
            out = law.step(y[k], float(d.cd @ x), float(signals.reference[k]))
            u[k] = out.u + signals.excitation[k]
            applied = u[k - d.delay] if k >= d.delay else 0.0
            x = d.phi @ x + d.gamma * applied
        return u, y

    return loop


def identify_closed_loop_record(
    t: FloatArray,
    force: FloatArray,
    output: FloatArray,
    order: int,
    loop: NoiseFree,
    rig: Rig,
    axis: str,
    *,
    delay: int,
    source: str,
) -> Identified:
    """:func:`plant.identify_closed_loop.identify_closed_loop` on the actuator's output, from the rig's nominal model."""
    from tuner.identify.identification import actuator_output

    act = rig.actuator(axis)
    ts = rig.sample_time

    def on_force(num: tuple[float, ...], den: tuple[float, ...], offset: float) -> tuple[FloatArray, FloatArray] | None:
        made = loop(num, den, offset)
        if made is None:
            return None
        u, y = made
        return actuator_output(u, act, ts), y

    _, nominal = rig.nominal_model(axis)
    start = (tuple(float(c) for c in nominal.num), tuple(float(c) for c in nominal.den))
    if len(start[1]) - 1 != order:
        start = ((1.0,), tuple(float(c) for c in np.poly(np.full(order, -1.0))))
    return identify_closed_loop(t, force, output, order, on_force, start, delay=delay, source=source)


def closed_loop_fit(model: Identified, loop: NoiseFree, output: FloatArray) -> tuple[FloatArray, float]:
    """The noise-free loop's output with ``model`` and its fit to the measured ``output`` [%] (MATLAB's compare)."""
    made = loop(model.num, model.den, model.offset)
    if made is None:
        predicted = np.full(output.size, np.nan)
        return predicted, -math.inf
    return made[1], fit_percent(output, made[1])
