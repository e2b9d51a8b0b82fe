"""Deploying gain files: validate them against the target rig, run the 100 Hz loop, and judge each step against the prediction.

What `tune deploy` does, callable from Python. Gain files are checked before anything is armed
(sample time, rig hash, ``"pass": true``) and judged afresh on the target rig's uncertainty set
(:mod:`tuner.deploy.validate`: a file whose claim does not hold is refused); the step profile is
played on the simulator (lock-step) or on a serial rig (real time); the run log is scored step by
step with :func:`tuner.judge.metrics.step_metrics`, and each step's measured metrics are set beside
the nominal metrics of that fresh judgement (for a file as `tune design` wrote it, its own
prediction).

Agreement: a measured metric agrees with its prediction when it is within 10 % of it, or within a
floor for metrics whose prediction is near zero: one sample period for times (the resolution of the
sampled loop), 0.5 percentage points for overshoot and steady-state error (the default spec's
"zero") or 10 % of the requirement's limit if that is larger (1 point of a 10 % overshoot limit;
docs/decisions.md, issue 10: a 2-DOF predicted at 0.0 % overshoots 0.8 % through the
complementary filter), 0.5 PWM for peak |u|. ``peak_u`` is measured as the largest change of the law's demand
from its value just before the step (the prediction is a step from rest; before a later step the
integrator holds the trim against gravity), and a prediction is scaled to the step's size.

What is refused before anything is opened (an :class:`InputError`, exit 2 from the CLI):

- a gain file whose ``"pass": true`` does not hold when it is judged afresh on the target rig's
  uncertainty set (:mod:`tuner.deploy.validate`; the line names the failing requirement, its
  value and the limit), or that makes no such claim; ``force`` overrides these as it does the
  sample time and rig hash checks;
- a gain file whose ``u_max`` exceeds the rig's (the law's clamp would not protect the rig); with
  the other validation checks, ``force`` overrides it with a warning, and the law then clamps at
  the rig's ``u_max`` all the same (a check can be overridden, the rig's limit cannot);
- a ``spec`` block (the step profile and the prediction are made from it) with a step that is zero
  or not finite, a pitch or roll step whose multistep levels ``±step`` reach the safety envelope
  (a yaw step: the gyro's full scale), or a horizon or settling band that is not positive and finite;
- a profile file whose references reach the envelope (yaw: the gyro's full scale), or whose
  excitations ``u_<axis>`` exceed the rig's ``u_max``;
- a run longer than :data:`MAX_RUN` (``--duration``, a profile file or the step profile), and a
  sensor-silence timeout not in ``0 < silence <= MAX_SILENCE``.

A serial port is opened before the log is touched, so a missing or busy port leaves every file as
it was. The run log is written as ``<log>.partial`` and takes its name when the run ends, completed
or stopped safely (a fault, Ctrl-C, SIGTERM); an existing log replaced with ``overwrite`` is kept
until then, and kept for good if the run never started (:class:`runtime.runlog.RunLog`). A process
killed outright leaves ``<log>.partial``, the run up to the kill, which no later run overwrites.
An interrupted session (Ctrl-C, SIGTERM) ends the deploy: the sessions after it are not run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from plant.errors import InputError, shown
from plant.rig import AXES, Rig
from runtime.backends import Backend, PortError, RigRefused
from runtime.clock import WARM_LEAD, Clock, LockstepClock, RealtimeClock
from runtime.loop import Loop, LoopConfig, Summary
from runtime.profile import Profile, ProfileError, Step, multistep, read_profile
from runtime.realtime import frozen_heap, raised_priority
from runtime.runaway import RunawayWatch
from runtime.runlog import RunLog, partial_path, read_log
from runtime.safety import SafetyLimits
from tuner import outputs
from tuner.deploy.prediction import spin_check as make_spin_check
from tuner.deploy.prediction import tubes
from tuner.deploy.validate import law_for, validate
from tuner.gainfile import GainFile, load_gain_file
from tuner.judge.metrics import METRICS, step_metrics
from tuner.judge.spec import load_spec

__all__ = [
    "AGREEMENT",
    "MAX_RUN",
    "MAX_SILENCE",
    "DeployResult",
    "SessionResult",
    "StepResult",
    "agrees",
    "deploy",
    "measure_steps",
    "session_table",
    "summary_lines",
    "validate",
    "verdict_lines",
]

AGREEMENT = 0.10
"""Relative tolerance of measured against predicted metrics."""

MAX_RUN = 3600.0
"""Longest run `tune deploy` plays [s]: one hour. A run logs some 0.5 MB/s, so an hour is about 1.8 GB
of log; a longer --duration, profile file or step profile is refused rather than left to run unattended."""

MAX_SILENCE = 1.0
"""Longest sensor-silence timeout accepted [s]: a rig left without a watchdog for longer is not safe."""

_OUTPUT_COLUMN = {"pitch": "pitch", "roll": "roll", "yaw": "yaw_rate"}


@dataclass(frozen=True)
class StepResult:
    """One step of the profile: measured metrics, the prediction, and which agree."""

    axis: str
    start: float  #: [s from the start of the profile]
    before: float  #: reference before the step [rad, yaw rad/s]
    after: float  #: reference after it
    measured: dict[str, float]
    predicted: dict[str, float] | None  #: the gain file's nominal prediction scaled to this step, if it has one
    agree: dict[str, bool] | None
    note: str = ""  #: why there is no comparison, if there is none
    saturated: bool = False  #: the law's demand reached its clamp (u_max) during the step: the linear prediction is void
    u_limit: float = math.inf  #: the clamp [PWM] the demand was judged against

    @property
    def disagrees(self) -> bool:
        """Whether a measured metric disagrees with its prediction (False when there is none to compare)."""
        return self.agree is not None and not all(self.agree.values())


@dataclass(frozen=True)
class SessionResult:
    """One run: the gain file of each axis, the loop's summary, and the steps it completed."""

    files: dict[str, str]
    summary: Summary
    steps: list[StepResult]
    spin_check: str = ""  #: the spin check's outcome in words (empty: the run never reached it)

    @property
    def disagreeing(self) -> list[StepResult]:
        """The steps whose measurement disagrees with the prediction (:func:`agrees`): exit 1 from `tune deploy`."""
        return [st for st in self.steps if st.disagrees]


@dataclass(frozen=True)
class DeployResult:
    """Every session, the validation warnings that ``force`` overrode, and what each file's digest said."""

    sessions: list[SessionResult]
    warnings: list[str]
    notes: list[str] = dataclasses.field(default_factory=list)
    interrupted: bool = False  #: a session was stopped by Ctrl-C or SIGTERM, and the ones after it not run


# ---------------------------------------------------------------------- sessions


def _sessions(files: Sequence[GainFile]) -> list[dict[str, GainFile]]:
    """Session k takes the k-th gain file of each axis (in the order given)."""
    per_axis: dict[str, list[GainFile]] = {a: [gf for gf in files if gf.axis == a] for a in AXES}
    count = max(len(v) for v in per_axis.values())
    return [{a: v[k] for a, v in per_axis.items() if k < len(v)} for k in range(count)]


# ---------------------------------------------------------------------- profile and prediction


def _limits(gf: GainFile) -> dict[str, float]:
    """The overshoot and steady-state-error limits [%] the prediction was judged by: the gain file's spec, else the default."""
    spec = gf.extra.get("spec")
    axes = spec.get("axes") if isinstance(spec, dict) else None
    recorded = axes.get(gf.axis) if isinstance(axes, dict) else None
    req = load_spec(None).requirements(gf.axis)
    out = {}
    for k in ("overshoot", "steady_state_error"):
        value = recorded.get(k) if isinstance(recorded, dict) else None
        out[k] = float(value) if isinstance(value, int | float) and not isinstance(value, bool) else float(getattr(req, k))
    return out


def _step_spec(gf: GainFile) -> tuple[float, float, float]:
    """(step, horizon, settling band) the prediction was made for: the gain file's spec, else the default."""
    spec = gf.extra.get("spec")
    axes = spec.get("axes") if isinstance(spec, dict) else None
    recorded = axes.get(gf.axis) if isinstance(axes, dict) else None
    names = ("step", "horizon", "settling_band")
    if isinstance(recorded, dict) and all(isinstance(recorded.get(k), int | float) for k in names):
        values = []
        for k in names:
            try:
                values.append(float(recorded[k]))
            except OverflowError:  # an integer too large for a float
                raise InputError(gf.source, f"spec.axes.{gf.axis}.{k}", shown(recorded[k]), "a finite number") from None
        return values[0], values[1], values[2]
    req = load_spec(None).requirements(gf.axis)
    return req.step, req.horizon, req.settling_band


def _check_spec(gf: GainFile, limits: SafetyLimits, *, steps: bool) -> None:
    """Refuse a gain file's ``spec`` block that would command nonsense or leave the envelope.

    The step and horizon recorded in it make the prediction's scale and, for the ``steps`` profile,
    the references played: the multistep goes ``+step, 0, -step, 0``, each level held a horizon.
    """
    spec = gf.extra.get("spec")
    axes = spec.get("axes") if isinstance(spec, dict) else None
    if not isinstance(axes, dict) or not isinstance(axes.get(gf.axis), dict):
        return  # no spec recorded: the default spec's (checked when it is loaded)
    size, horizon, band = _step_spec(gf)
    field = f"spec.axes.{gf.axis}"
    if not (math.isfinite(size) and size != 0.0):
        raise InputError(gf.source, f"{field}.step", size, "a finite, nonzero step (rad; yaw rad/s)")
    if steps and gf.axis != "yaw" and abs(size) >= limits.envelope:
        levels, envelope = math.degrees(abs(size)), math.degrees(limits.envelope)
        expected = f"a step (rad) whose multistep levels ±{levels:g} deg stay inside the ±{envelope:g} deg safety envelope"
        raise InputError(gf.source, f"{field}.step", size, expected)
    if steps and gf.axis == "yaw" and abs(size) >= min(limits.max_rate, limits.yaw_rate_ceiling):
        levels, scale = math.degrees(abs(size)), math.degrees(min(limits.max_rate, limits.yaw_rate_ceiling))
        expected = (f"a yaw-rate step (rad/s) whose levels ±{levels:g} deg/s stay inside the rig's ±{scale:g} deg/s yaw-rate "
                    "ceiling (rig file [safety] yaw_rate_ceiling) and the gyro's full scale")
        raise InputError(gf.source, f"{field}.step", size, expected)
    if not (math.isfinite(horizon) and horizon > 0):
        raise InputError(gf.source, f"{field}.horizon", horizon, "a positive, finite horizon in s")
    if not (math.isfinite(band) and 0 < band < 1):
        raise InputError(gf.source, f"{field}.settling_band", band, "a fraction between 0 and 1 (0.05 is ±5 %)")


def _worst(values: Sequence[float]) -> float:
    return max(values, key=abs)


def _profile(choice: str | Path, session: dict[str, GainFile], duration: float | None, rig: Rig, limits: SafetyLimits) -> Profile:
    steps = str(choice) == "steps"
    for gf in session.values():
        _check_spec(gf, limits, steps=steps)
    if steps:
        profile = multistep({a: _step_spec(gf)[:2] for a, gf in session.items()})
    else:
        try:
            profile = read_profile(choice)
        except ProfileError as exc:
            raise InputError(exc.source, exc.field, exc.value, exc.expected) from None
        for axis, values in profile.references.items():
            if axis not in session and any(v != 0.0 for v in values):
                raise InputError(str(choice), axis, axis, f"references only for axes with a gain file ({', '.join(session)})")
            worst = _worst(values)
            if axis != "yaw" and abs(worst) >= limits.envelope:
                raise InputError(str(choice), axis, f"{math.degrees(worst):g} deg",
                                 f"|{axis}| below the ±{math.degrees(limits.envelope):g} deg safety envelope")  # fmt: skip
            ceiling = min(limits.max_rate, limits.yaw_rate_ceiling)
            if axis == "yaw" and abs(worst) >= ceiling:
                raise InputError(str(choice), axis, f"{math.degrees(worst):g} deg/s",
                                 f"|yaw| below the rig's ±{math.degrees(ceiling):g} deg/s yaw-rate ceiling "
                                 "(rig file [safety] yaw_rate_ceiling) and the gyro's full scale")  # fmt: skip
        for axis, values in profile.excitations.items():
            if axis not in session and any(v != 0.0 for v in values):
                from tuner.identify.excitation_profile import refuse_unstable

                refuse_unstable(rig, axis)  # open loop, an unstable axis leaves the envelope by itself
            worst = _worst(values)
            if abs(worst) > rig.u_max:
                raise InputError(
                    str(choice), f"u_{axis}", worst, f"|u_{axis}| at most the u_max {rig.u_max:g} PWM of rig {rig.name!r}"
                )
    if duration is not None:
        profile = profile.until(duration)
    if profile.end > MAX_RUN:
        if steps:
            longest = max(session.values(), key=lambda gf: _step_spec(gf)[1])
            raise InputError(longest.source, f"spec.axes.{longest.axis}.horizon", _step_spec(longest)[1],
                             f"a horizon for which the step profile ({profile.end:g} s: 1 s, then 4 horizons per axis) is at "
                             f"most {MAX_RUN:g} s (one hour), or --duration")  # fmt: skip
        raise InputError(str(choice), "t", profile.end, f"a profile at most {MAX_RUN:g} s long (one hour), or --duration")
    return profile


def _predicted(gf: GainFile, nominal: dict[str, float], step: Step, sample_time: float) -> tuple[dict[str, float] | None, str]:
    """The nominal prediction (judged afresh before arming) scaled to ``step``, or None and the reason."""
    size, horizon, _ = _step_spec(gf)
    if step.stop - step.start < horizon - sample_time / 2:
        return None, f"window {step.stop - step.start:g} s < predicted horizon {horizon:g} s"
    out = {m: float(nominal[m]) for m in METRICS}
    out["peak_u"] *= abs(step.after - step.before) / size  # the loop is linear in the step size
    return out, ""


def agrees(metric: str, measured: float, predicted: float, sample_time: float, limit: float = math.inf) -> bool:
    """Whether one measured metric agrees with its prediction (module docstring); ``limit``: its requirement's bound."""
    if math.isinf(measured) or math.isinf(predicted):
        return measured == predicted
    floor = {"rise_time": sample_time, "settling_time": sample_time, "peak_u": 0.5}.get(metric, 0.5)
    if metric in ("overshoot", "steady_state_error") and math.isfinite(limit):
        floor = max(floor, AGREEMENT * limit)
    return abs(measured - predicted) <= max(AGREEMENT * abs(predicted), floor)


# ---------------------------------------------------------------------- measuring


def measure_steps(
    log_path: str | Path, profile: Profile, run_start: float, bands: dict[str, float]
) -> list[tuple[Step, dict[str, float]]]:
    """Metrics of every step the run completed, from its log.

    Each step is judged from its instant to the next change of any input (the profile's window),
    on the estimated angle (pitch, roll) or the gyro rate (yaw) that the laws used. Beside the metrics,
    ``peak_demand`` is the largest |demand| [PWM] of the law in the window (trim included): at the clamp, saturated.
    """
    log = read_log(log_path)
    phase = log["phase"]
    t = np.asarray(log["t"], dtype=np.float64) - run_start
    out = []
    for step in profile.steps():
        window = np.nonzero((t >= step.start - 1e-9) & (t <= step.stop + 1e-9))[0]
        if window.size < 2 or not np.all(phase[window[:-1]] == "run") or t[window[-1]] < step.stop - 1e-9:
            continue  # the run stopped before this step was over
        y = np.asarray(log[_OUTPUT_COLUMN[step.axis]], dtype=np.float64)[window] - step.before
        demand = np.asarray(log[f"demand_{step.axis}"], dtype=np.float64)
        # the last sample's command already answers the next step: y to the end, u up to it
        before = demand[window[0] - 1]
        u = demand[window[:-1]] - (before if math.isfinite(before) else 0.0)
        m = step_metrics(t[window] - step.start, y, u, step.after - step.before, bands[step.axis])
        peak = demand[window[:-1]]
        out.append((step, {**m.as_dict(), "peak_demand": float(np.max(np.abs(peak))) if peak.size else math.nan}))
    return out


# ---------------------------------------------------------------------- running


def _log_paths(log: Path | None, count: int, overwrite: bool) -> list[Path]:
    base = log or Path("runs") / f"deploy-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}.csv"
    paths = [base] if count == 1 else [base.with_name(f"{base.stem}-{k + 1}{base.suffix}") for k in range(count)]
    for p in paths:
        if p.is_dir():
            raise InputError(str(p), "(file)", str(p), "a log file path, not a directory")
        in_the_way = next(a for a in p.absolute().parents if a.exists())
        if not in_the_way.is_dir():
            raise InputError(str(p), "(file)", str(in_the_way), "a log path whose parent is a directory (or does not exist yet)")
        if p.exists() and not overwrite:
            raise InputError(str(p), "(file)", str(p), "a log path that does not exist yet (pass --overwrite to replace it)")
        partial = partial_path(p)
        if os.path.lexists(partial):  # the log of a run that was killed: data, never replaced, not even with --overwrite
            raise InputError(
                str(partial), "(file)", str(partial),
                "no partial log of an earlier run that was killed beside the log (rename it to keep it, or remove it)",
            )  # fmt: skip
    return paths


def _backend(rig: Rig, port: str | None, clock: Clock, noise: bool, baudrate: int) -> Backend:
    if port is None:
        from plant.simulator import MPU6050_NOISE
        from runtime.backends.sim_rig import SimRig

        assert isinstance(clock, LockstepClock)
        return SimRig(rig, clock, noise=MPU6050_NOISE if noise else None, send_attitude=True)
    from runtime.backends.serial_rig import SerialRig

    return SerialRig(port, baudrate)


def _check_hello(backend: Backend, rig: Rig, port: str, limits: SafetyLimits, hover: float,
                 notify: Callable[[str, str], None] | None) -> SafetyLimits:
    """Say which rig answered (a version-1 rig, or a silent one), and adopt the constants of its HELLO or refuse it.

    The limits returned are those the run uses (:func:`runtime.rig_constants.adopt`).
    """
    from runtime.backends.serial_rig import CONNECT_WAIT
    from runtime.rig_constants import Refused, adopt, described

    hello = getattr(backend, "hello", None)
    if hello is None and not getattr(backend, "heard", True):
        line = (f"the rig on {port} sent nothing within {CONNECT_WAIT:g} s of opening the port: it is silent "
                "(is it powered, is this its port, its baud rate?)")  # fmt: skip
    elif hello is None:
        line = f"the rig on {port} did not answer HELLO: served as protocol version 1 with the constants of docs/protocol.md §7"
    else:
        try:
            limits = adopt(hello, limits, rig.sample_time, hover)
        except Refused as exc:
            backend.close()
            raise InputError("option", "--port", port, f"a rig whose HELLO this PC can work with: its {exc} "
                             f"(rig {rig.name!r}; docs/protocol.md §7)") from None  # fmt: skip
        line = f"the rig on {port}: {described(hello, limits)}"
    if notify is not None:
        notify("note", line)
    return limits


def deploy(
    gain_paths: Sequence[str | Path],
    rig: Rig,
    *,
    port: str | None = None,
    profile: str | Path = "steps",
    duration: float | None = None,
    log: Path | None = None,
    force: bool = False,
    overwrite: bool = False,
    noise: bool = False,
    baudrate: int = 115200,
    limits: SafetyLimits | None = None,
    config: LoopConfig | None = None,
    notify: Callable[[str, str], None] | None = None,
    realtime: bool = True,
    spin_check: bool = True,
    simulated: Rig | None = None,
) -> DeployResult:
    """Validate, run and judge: the library function behind `tune deploy`.

    Parameters
    ----------
    gain_paths : gain files; session k runs the k-th file of each axis together; none plays an
        open-loop profile (``u_<axis>`` excitations only, as ``tune excite`` writes) with no law
    rig : the target rig (its hash must match the gain files')
    port : a serial port or pyserial URL; None runs the simulator in lock-step
    profile : ``"steps"`` (the multistep of Figs. 14, 16, 18 at each gain file's spec step) or a profile file
    duration : cut (or extend) the profile to this many seconds, at most :data:`MAX_RUN`
    log : the run log (CSV); default ``runs/deploy-<UTC time>.csv``, ``-<k>`` per session when several
    force : run despite validation mismatches (returned as warnings)
    overwrite : replace an existing log (``force`` does not: overriding a refusal is not consent to lose a log)
    noise : IMU noise on the simulator (an MPU-6050's)
    baudrate : serial line speed [baud]
    limits, config : safety limits and loop pacing (defaults: the issue's 50 ms, ±35°; 100 Hz from the rig);
        ``limits.silence`` at most :data:`MAX_SILENCE`
    realtime : on a serial rig, ask for real-time scheduling (:func:`runtime.realtime.raise_priority`, said in a
        note) and warm each tick up (:data:`runtime.clock.WARM_LEAD`); False runs the loop as any process
    notify : called as ``notify(kind, line)`` with each digest note (``"note"``) and each warning that
        ``force`` overrode (``"warning"``) once every file is validated, before anything is opened,
        so that they are read before the rig arms
    spin_check : fly the spin check's doublets between the ramp and the run (:mod:`runtime.spin_check`); a wrong
        response refuses the run (an :class:`InputError` after the safe stop, the log written). False skips it
        (`--skip-spin-check`); the run is watched for a runaway (:mod:`runtime.runaway`) either way
    simulated : without ``port``, the rig the simulator plays (default ``rig``): `tune autotune --sim` verifies a design
        made for the identified rig file on the rig it was identified from
    """
    if baudrate <= 0:
        raise InputError("option", "--baud", baudrate, "a positive baud rate, e.g. 115200")
    limits = limits or SafetyLimits()
    if rig.yaw_rate_ceiling is not None:  # the rig file states its own
        limits = dataclasses.replace(limits, yaw_rate_ceiling=rig.yaw_rate_ceiling)
    if not (math.isfinite(limits.silence) and 0 < limits.silence <= MAX_SILENCE):
        raise InputError("option", "--silence", limits.silence, f"a sensor-silence timeout 0 < s <= {MAX_SILENCE:g} "
                         "(a rig left without a watchdog for longer is not safe)")  # fmt: skip
    if duration is not None and not (math.isfinite(duration) and 0 < duration <= MAX_RUN):
        raise InputError("option", "--duration", duration, f"a positive number of seconds, at most {MAX_RUN:g} (one hour)")
    files = [load_gain_file(p) for p in gain_paths]
    if not files and str(profile) == "steps":
        raise InputError("option", "GAIN_FILE", [], "at least one gain file, or an open-loop --profile FILE (tune excite)")
    validation = validate(files, rig, force=force)
    if notify is not None:
        for line in validation.notes:
            notify("note", line)
        for line in validation.warnings:
            notify("warning", line)
    # the fresh judgement's nominal metrics, not the file's: what this law does on this rig
    nominal = {id(j.file): j.assessment.nominal for j in validation.judged}
    judged = {id(j.file): j for j in validation.judged}
    config = config or LoopConfig(sample_time=rig.sample_time, time_constant=rig.imu.filter_time_constant)
    sessions = _sessions(files) if files else [{}]  # no gain file: one open-loop session of the profile's excitations
    plans = [(s, _profile(profile, s, duration, rig, limits)) for s in sessions]
    base_limits = limits
    paths = _log_paths(log, len(sessions), overwrite)
    results: list[SessionResult] = []
    interrupted = False
    for (session, prof), path in zip(plans, paths, strict=True):
        clock: Clock = LockstepClock() if port is None else RealtimeClock(lead=WARM_LEAD if realtime else 0.0)
        # made before the port opens: once it is open the rig's frames pile up unread (a loaded machine: dropped frames)
        watch = RunawayWatch(tubes({a: judged[id(gf)] for a, gf in session.items()}, prof, rig.sample_time))
        check = make_spin_check(rig, list(session)) if spin_check and session else None
        if notify is not None:
            notify("note", _plan_line(len(results) + 1, prof, check, config, port is None, _no_check(spin_check, session)))
        laws = {a: law_for(gf, rig) for a, gf in session.items()}
        backend = _backend(simulated or rig, port, clock, noise, baudrate)
        if port is not None:  # open the port (the loop's open is then a no-op) before touching the log
            try:
                backend.open()
            except PortError as exc:
                raise InputError(
                    "option", "--port", exc.port, f"an existing serial port that no other program holds ({exc.reason})"
                ) from None
            except RigRefused as exc:
                raise InputError("option", "--port", exc.port, f"a rig this PC serves: {exc.reason}") from None
            limits = _check_hello(backend, rig, port, base_limits, config.hover, notify)
        try:
            entry = outputs.declare(path)  # what an interrupted deploy reports
            run_log = RunLog(path, overwrite=overwrite)  # the last thing before the run: nothing between them can fail
            loop = Loop(backend, clock, laws, prof, log=run_log, config=config, limits=limits, watch=watch, spin_check=check)
        except BaseException:
            backend.close()
            raise
        try:
            with contextlib.ExitStack() as stack:
                if port is not None:
                    stack.enter_context(frozen_heap())
                if port is not None and realtime:
                    got = stack.enter_context(raised_priority())
                    if notify is not None:
                        notify("note", f"the loop runs with {got}")
                summary = loop.run()
        finally:  # whatever ends the run, an interrupted deploy reports the log as it is
            entry.written = run_log.written
        if not run_log.written:  # the run never started: the existing log was kept, this run's rows dropped
            summary = dataclasses.replace(summary, log=None)
        interrupted = any(f.kind == "interrupt" for f in summary.faults)
        if summary.refusal is not None:
            refusal = summary.refusal
            kept = f" (log: {summary.log})" if summary.log else " (the existing log was kept: a refused run replaces none)"
            raise InputError(port or "simulator", f"spin check {refusal.axis} (response / predicted)", round(refusal.gain, 2),
                             refusal.expected + kept)  # fmt: skip
        bands = {a: _step_spec(gf)[2] for a, gf in session.items()}
        steps = []
        if summary.log is not None and not math.isnan(summary.run_start):
            for step, measured in measure_steps(path, prof, summary.run_start, bands):
                gf = session[step.axis]
                predicted, note = _predicted(gf, nominal[id(gf)], step, rig.sample_time)
                limit = _limits(gf)
                agree = (
                    {m: agrees(m, measured[m], predicted[m], rig.sample_time, limit.get(m, math.inf)) for m in METRICS}
                    if predicted
                    else None
                )
                clamp = _clamp(laws[step.axis])
                saturated = measured.pop("peak_demand") >= clamp * (1 - 1e-9)
                steps.append(StepResult(step.axis, step.start, step.before, step.after, measured, predicted, agree, note,
                                        saturated, clamp))  # fmt: skip
        spun = check is not None and summary.refusal is None and not math.isnan(summary.run_start)
        outcome = _spin_outcome(check, _no_check(spin_check, session), spun)
        results.append(SessionResult({a: gf.source for a, gf in session.items()}, summary, steps, outcome))
        if interrupted:
            outputs.note(f"run {len(results)} was stopped safely (motors to idle, then off)")
            if len(results) < len(plans):
                outputs.note(f"runs {len(results) + 1}-{len(plans)} not started")
            break
    return DeployResult(results, validation.warnings, validation.notes, interrupted)


def _clamp(law: object) -> float:
    """The clamp [PWM] a law's demand is limited to (a model-following law's is its feedback's)."""
    inner = getattr(law, "feedback", law)
    return float(getattr(inner, "u_max", math.inf))


def _no_check(asked: bool, session: Mapping[str, object]) -> str:
    """Why no spin check is flown before anything is known of the pulses, or "" (L1 of issue 20's hostile trial)."""
    if not asked:
        return "--skip-spin-check"
    return "" if session else "no gain file: an open-loop profile has no law whose sign could be checked"


def _plan_line(k: int, profile: Profile, check: object, config: LoopConfig, sim: bool, skipped: str) -> str:
    """What run ``k`` will fly and for how long, said before the motors spin (issue 23)."""
    from runtime.spin_check import SpinCheck

    ramp = config.ramp
    if isinstance(check, SpinCheck) and check.pulses:
        spin = check.ticks * config.sample_time
        axes = ", ".join(p.axis for p in check.pulses)
        first = (f"the spin check ({axes}: a doublet each, {spin:.1f} s; the run is refused if a motor turns the rig "
                 "the wrong way)")  # fmt: skip
    else:
        spin = 0.0
        first = f"no spin check ({skipped or 'no axis that is stable open loop'})"
    total = config.preflight + ramp + spin + profile.end
    clock = "simulated time, lock-step" if sim else "real time"
    return (f"run {k}: {ramp:g} s spin-up, then {first}, then the profile: {profile.end:.1f} s; "
            f"{total:.1f} s in all ({clock})")  # fmt: skip


def _spin_outcome(check: object, skipped: str, passed: bool) -> str:
    """The spin check's outcome in one line (a refusal is an error instead: :func:`deploy`); ``skipped``: :func:`_no_check`."""
    from runtime.spin_check import SpinCheck

    if skipped:
        return f"spin check: skipped ({skipped}); the runaway check watched the run"
    if not isinstance(check, SpinCheck) or not check.pulses:
        return "spin check: none flown (no axis is stable open loop); the runaway check watched the run"
    axes = ", ".join(p.axis for p in check.pulses)
    if passed:
        return f"spin check: {axes} OK (each turned the rig the model's way)"
    return f"spin check: {axes} not finished (the run stopped before it ended)"


# ---------------------------------------------------------------------- reporting


def _fmt(v: float, digits: int = 2) -> str:
    return "never" if math.isinf(v) else f"{v:.{digits}f}"


def session_table(session: SessionResult, title: str) -> RenderableType:
    """Each step's measured metrics, with the prediction on the line below; for 80 columns, no box lines.

    What disagrees, and a step without a prediction, is said in a note below the table rather than
    in a column, so that the table keeps its width whatever the note says.
    """
    table = Table(title=title, title_justify="left", box=None, padding=(0, 1, 0, 0), header_style="bold underline")
    for head in ("axis", "t s", "step", "", "rise s", "settle s", "OS %", "sse %", "|Δu| PWM", "agrees"):
        table.add_column(head, justify="left" if head in ("axis", "step", "", "agrees") else "right", no_wrap=True)
    digits = {"overshoot": 1, "peak_u": 1}
    notes: dict[str, list[str]] = {}  # what is said -> the steps it is said of (once for all of them)
    for st in session.steps:
        unit = "deg/s" if st.axis == "yaw" else "deg"
        measured = [_fmt(st.measured[m], digits.get(m, 2)) for m in METRICS]
        step = f"{math.degrees(st.before):g} → {math.degrees(st.after):g} {unit}"
        where = f"{st.axis} at {st.start:.1f} s"
        if st.agree is None:
            verdict = "-"
            notes.setdefault(st.note, []).append(where)
        else:
            off = [m for m in METRICS if not st.agree[m]]
            verdict = "[green]yes[/green]" if not off else "[red]NO[/red]"
            if off:
                differ = f"measured and predicted differ by more than 10 % in {', '.join(off).replace('_', ' ')}"
                notes.setdefault(differ, []).append(where)
        if st.saturated:
            verdict += " [red]SATURATED[/red]"
            said = (f"the law's demand reached its ±{st.u_limit:g} PWM clamp (saturated): the command was limited, so "
                    "the response no longer scales with the step size")  # fmt: skip
            notes.setdefault(said, []).append(where)
        table.add_row(st.axis, f"{st.start:.1f}", step, "measured", *measured, verdict)
        if st.predicted is not None:
            table.add_row("", "", "", "predicted", *(_fmt(st.predicted[m], digits.get(m, 2)) for m in METRICS), "")
    legend = Text("OS overshoot, sse steady-state error, |Δu| peak change of the demand from its value just before the step.")
    return Group(table, legend, *(Text(f"{'; '.join(steps)}: {note}") for note, steps in notes.items()),
                 *(Text(line) for line in verdict_lines(session)))  # fmt: skip


def verdict_lines(session: SessionResult) -> list[str]:
    """The run's verdict on its steps: the spin check, how many disagree or saturated, and what it makes the exit code."""
    lines = [session.spin_check] if session.spin_check else []
    compared = [st for st in session.steps if st.agree is not None]
    saturated = [st for st in session.steps if st.saturated]
    if saturated:
        where = ", ".join(f"{st.axis} at {st.start:.1f} s" for st in saturated)
        lines.append(f"SATURATED: {len(saturated)} of {len(session.steps)} steps drove the demand to the clamp ({where})")
    bad = session.disagreeing
    if bad:
        lines.append(f"DISAGREES: {len(bad)} of {len(compared)} compared steps differ from the prediction by more than "
                     "10 %: the rig is not the loop the gain file's claims describe there (exit 1)")  # fmt: skip
    elif compared:
        lines.append(f"all {len(compared)} compared steps agree with the prediction")
    return lines


def summary_lines(summary: Summary, *, real_time: bool = True) -> list[str]:
    """The run summary in words: timing, link and faults.

    ``real_time=False`` (the lock-step simulator) leaves out the period, jitter and overruns: its
    clock advances by exactly one sample per tick, so they would only describe the simulated clock.
    The compute time per tick is measured on the host either way.
    """
    p, j, c = summary.period, summary.jitter, summary.compute
    timing = (
        f"period p50 {p.p50 * 1e3:.3f} ms, p99 {p.p99 * 1e3:.3f} ms, max {p.max * 1e3:.3f} ms; "
        f"jitter p50 {j.p50 * 1e6:.0f} us, p99 {j.p99 * 1e6:.0f} us, max {j.max * 1e6:.0f} us; {summary.overruns} overruns"
        if real_time
        else "lock-step: the clock advances one sample per tick, so no real-time timing to report"
    )
    lines = [
        f"{summary.ticks} ticks in {summary.duration:.2f} s{'' if real_time else ' of simulated time'}; {timing}",
        f"compute per tick p50 {c.p50 * 1e6:.0f} us, p99 {c.p99 * 1e6:.0f} us, max {c.max * 1e6:.0f} us; "
        f"link: {summary.crc_errors} CRC errors, {summary.dropped_frames} dropped frames",
    ]
    for axis, use in summary.solver.items():
        counts = ", ".join(f"{n} {name}" for name, n in use.fallbacks.items())
        solve = use.solve
        times = (
            f"OSQP solve p50 {solve.p50 * 1e6:.0f} us, p99 {solve.p99 * 1e6:.0f} us, max {solve.max * 1e6:.0f} us"
            if math.isfinite(solve.max) else "OSQP never called"
        )  # fmt: skip
        lines.append(f"mpc {axis}: {counts}; {use.time_limits} time limits hit; {times}")
    for f in summary.faults:
        lines.append(f"FAULT {f.kind} at tick {f.tick} ({f.time:.2f} s): {f.detail}")
    lines.append("completed the profile" if summary.completed else "stopped before the end of the profile")
    lines.append(f"log: {summary.log}" if summary.log else "log: none written (the run did not start; an existing log was kept)")
    return lines
