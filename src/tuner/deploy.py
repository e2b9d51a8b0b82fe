"""Deploying gain files: validate them against the target rig, run the 100 Hz loop, and judge each step against the prediction.

What `tune deploy` does, callable from Python. Gain files are checked before anything is armed
(sample time, rig hash, ``"pass": true``); the step profile is played on the simulator (lock-step)
or on a serial rig (real time); the run log is scored step by step with
:func:`tuner.metrics.step_metrics`, and each step's measured metrics are set beside the gain file's
predicted nominal metrics.

Agreement: a measured metric agrees with its prediction when it is within 10 % of it, or within a
floor for metrics whose prediction is near zero: one sample period for times (the resolution of the
sampled loop), 0.5 percentage points for overshoot and steady-state error (the default spec's
"zero"), 0.5 PWM for peak |u|. ``peak_u`` is measured as the largest change of the law's demand
from its value just before the step (the prediction is a step from rest; before a later step the
integrator holds the trim against gravity), and a prediction is scaled to the step's size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from rich.table import Table

from plant.errors import InputError
from plant.rig import AXES, Rig
from runtime.backends import Backend, PortError
from runtime.clock import Clock, LockstepClock, RealtimeClock
from runtime.loop import Loop, LoopConfig, Summary
from runtime.profile import Profile, ProfileError, Step, multistep, read_profile
from runtime.runlog import RunLog, read_log
from runtime.safety import SafetyLimits
from tuner.gainfile import GainFile, load_gain_file
from tuner.metrics import METRICS, step_metrics
from tuner.spec import load_spec

__all__ = [
    "AGREEMENT",
    "DeployResult",
    "SessionResult",
    "StepResult",
    "agrees",
    "deploy",
    "measure_steps",
    "session_table",
    "summary_lines",
    "validate",
]

AGREEMENT = 0.10
"""Relative tolerance of measured against predicted metrics."""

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


@dataclass(frozen=True)
class SessionResult:
    """One run: the gain file of each axis, the loop's summary, and the steps it completed."""

    files: dict[str, str]
    summary: Summary
    steps: list[StepResult]


@dataclass(frozen=True)
class DeployResult:
    """Every session, and the validation warnings that ``force`` overrode."""

    sessions: list[SessionResult]
    warnings: list[str]


# ---------------------------------------------------------------------- validation


def validate(files: Sequence[GainFile], rig: Rig, *, force: bool = False) -> list[str]:
    """Check each gain file against ``rig`` before arming; the mismatches, as warnings if ``force``.

    A gain file must have the loop's sample time, the target rig's sha256 and ``"pass": true``.
    Without ``force`` the first mismatch is an :class:`InputError` naming the file and the field.
    """
    problems: list[InputError] = []
    for gf in files:
        if abs(gf.sample_time - rig.sample_time) > 1e-12:
            problems.append(InputError(gf.source, "sample_time", gf.sample_time, f"the loop's sample time {rig.sample_time:g} s"))
        block = gf.extra.get("rig")
        made_for = block.get("sha256") if isinstance(block, dict) else None
        if made_for != rig.sha256:
            problems.append(InputError(gf.source, "rig.sha256", made_for, f"the target rig {rig.name!r} ({rig.sha256[:12]}...)"))
        if gf.passed is not True:
            problems.append(
                InputError(gf.source, "predicted.pass", gf.passed, "true (a design that met the spec on every scenario)")
            )
    if problems and not force:
        raise problems[0]
    return [str(p) for p in problems]


def _sessions(files: Sequence[GainFile]) -> list[dict[str, GainFile]]:
    """Session k takes the k-th gain file of each axis (in the order given)."""
    per_axis: dict[str, list[GainFile]] = {a: [gf for gf in files if gf.axis == a] for a in AXES}
    count = max(len(v) for v in per_axis.values())
    return [{a: v[k] for a, v in per_axis.items() if k < len(v)} for k in range(count)]


# ---------------------------------------------------------------------- profile and prediction


def _step_spec(gf: GainFile) -> tuple[float, float, float]:
    """(step, horizon, settling band) the prediction was made for: the gain file's spec, else the default."""
    spec = gf.extra.get("spec")
    axes = spec.get("axes") if isinstance(spec, dict) else None
    recorded = axes.get(gf.axis) if isinstance(axes, dict) else None
    if isinstance(recorded, dict) and all(isinstance(recorded.get(k), int | float) for k in ("step", "horizon", "settling_band")):
        return float(recorded["step"]), float(recorded["horizon"]), float(recorded["settling_band"])
    req = load_spec(None).requirements(gf.axis)
    return req.step, req.horizon, req.settling_band


def _profile(choice: str | Path, session: dict[str, GainFile], duration: float | None, limits: SafetyLimits) -> Profile:
    if str(choice) == "steps":
        profile = multistep({a: _step_spec(gf)[:2] for a, gf in session.items()})
    else:
        try:
            profile = read_profile(choice)
        except ProfileError as exc:
            raise InputError(exc.source, exc.field, exc.value, exc.expected) from None
        for axis, values in profile.references.items():
            if axis not in session and any(v != 0.0 for v in values):
                raise InputError(str(choice), axis, axis, f"references only for axes with a gain file ({', '.join(session)})")
            if axis != "yaw" and max(abs(v) for v in values) >= limits.envelope:
                worst = max(abs(v) for v in values)
                raise InputError(str(choice), axis, f"{math.degrees(worst):g} deg", f"|{axis}| below the ±35 deg envelope")
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0):
            raise InputError("option", "--duration", duration, "a positive number of seconds")
        profile = profile.until(duration)
    return profile


def _predicted(gf: GainFile, step: Step, sample_time: float) -> tuple[dict[str, float] | None, str]:
    """The nominal prediction scaled to ``step``, or None and the reason."""
    block = gf.extra.get("predicted")
    nominal = block.get("nominal") if isinstance(block, dict) else None
    if not isinstance(nominal, dict) or not all(isinstance(nominal.get(m), int | float) for m in METRICS):
        return None, "no prediction in the gain file"
    size, horizon, _ = _step_spec(gf)
    if step.stop - step.start < horizon - sample_time / 2:
        return None, f"window {step.stop - step.start:g} s < predicted horizon {horizon:g} s"
    out = {m: float(nominal[m]) for m in METRICS}
    out["peak_u"] *= abs(step.after - step.before) / size  # the loop is linear in the step size
    return out, ""


def agrees(metric: str, measured: float, predicted: float, sample_time: float) -> bool:
    """Whether one measured metric agrees with its prediction (module docstring)."""
    if math.isinf(measured) or math.isinf(predicted):
        return measured == predicted
    floor = {"rise_time": sample_time, "settling_time": sample_time, "peak_u": 0.5}.get(metric, 0.5)
    return abs(measured - predicted) <= max(AGREEMENT * abs(predicted), floor)


# ---------------------------------------------------------------------- measuring


def measure_steps(
    log_path: str | Path, profile: Profile, run_start: float, bands: dict[str, float]
) -> list[tuple[Step, dict[str, float]]]:
    """Metrics of every step the run completed, from its log.

    Each step is judged from its instant to the next change of any input (the profile's window),
    on the estimated angle (pitch, roll) or the gyro rate (yaw) that the laws used.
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
        out.append((step, m.as_dict()))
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
    return paths


def _backend(rig: Rig, port: str | None, clock: Clock, noise: bool, baudrate: int) -> Backend:
    if port is None:
        from plant.simulator import MPU6050_NOISE
        from runtime.backends.sim_rig import SimRig

        assert isinstance(clock, LockstepClock)
        return SimRig(rig, clock, noise=MPU6050_NOISE if noise else None, send_attitude=True)
    from runtime.backends.serial_rig import SerialRig

    return SerialRig(port, baudrate)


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
) -> DeployResult:
    """Validate, run and judge: the library function behind `tune deploy`.

    Parameters
    ----------
    gain_paths : gain files; session k runs the k-th file of each axis together; none plays an
        open-loop profile (``u_<axis>`` excitations only, as ``tune excite`` writes) with no law
    rig : the target rig (its hash must match the gain files')
    port : a serial port or pyserial URL; None runs the simulator in lock-step
    profile : ``"steps"`` (the multistep of Figs. 14, 16, 18 at each gain file's spec step) or a profile file
    duration : cut (or extend) the profile to this many seconds
    log : the run log (CSV); default ``runs/deploy-<UTC time>.csv``, ``-<k>`` per session when several
    force : run despite validation mismatches (returned as warnings)
    overwrite : replace an existing log (``force`` does not: overriding a refusal is not consent to lose a log)
    noise : IMU noise on the simulator (an MPU-6050's)
    baudrate : serial line speed [baud]
    limits, config : safety limits and loop pacing (defaults: the issue's 50 ms, ±35°; 100 Hz from the rig)
    """
    if baudrate <= 0:
        raise InputError("option", "--baud", baudrate, "a positive baud rate, e.g. 115200")
    files = [load_gain_file(p) for p in gain_paths]
    if not files and str(profile) == "steps":
        raise InputError("option", "GAINFILE", [], "at least one gain file, or an open-loop --profile FILE (tune excite)")
    warnings = validate(files, rig, force=force)
    limits = limits or SafetyLimits()
    config = config or LoopConfig(sample_time=rig.sample_time)
    sessions = _sessions(files) if files else [{}]  # no gain file: one open-loop session of the profile's excitations
    plans = [(s, _profile(profile, s, duration, limits)) for s in sessions]
    paths = _log_paths(log, len(sessions), overwrite)
    results = []
    for (session, prof), path in zip(plans, paths, strict=True):
        clock: Clock = LockstepClock() if port is None else RealtimeClock()
        run_log = RunLog(path, overwrite=overwrite)
        loop = Loop(_backend(rig, port, clock, noise, baudrate), clock, {a: gf.servo() for a, gf in session.items()}, prof,
                    log=run_log, config=config, limits=limits)  # fmt: skip
        try:
            summary = loop.run()
        except PortError as exc:
            path.unlink(missing_ok=True)
            raise InputError(
                "option", "--port", exc.port, f"an existing serial port that no other program holds ({exc.reason})"
            ) from None
        bands = {a: _step_spec(gf)[2] for a, gf in session.items()}
        steps = []
        if not math.isnan(summary.run_start):
            for step, measured in measure_steps(path, prof, summary.run_start, bands):
                predicted, note = _predicted(session[step.axis], step, rig.sample_time)
                agree = {m: agrees(m, measured[m], predicted[m], rig.sample_time) for m in METRICS} if predicted else None
                steps.append(StepResult(step.axis, step.start, step.before, step.after, measured, predicted, agree, note))
        results.append(SessionResult({a: gf.source for a, gf in session.items()}, summary, steps))
    return DeployResult(results, warnings)


# ---------------------------------------------------------------------- reporting


def _fmt(v: float, digits: int = 2) -> str:
    return "never" if math.isinf(v) else f"{v:.{digits}f}"


def session_table(session: SessionResult, title: str) -> Table:
    """Each step's measured metrics beside the prediction, ``measured (predicted)``."""
    table = Table(title=title, title_justify="left")
    for head in ("axis", "t s", "step", "rise s", "settling s", "overshoot %", "ss error %", "peak |Δu| PWM", "agrees"):
        table.add_column(head, justify="left" if head in ("axis", "step", "agrees") else "right")
    digits = {"overshoot": 1, "peak_u": 1}
    for st in session.steps:
        unit = "deg/s" if st.axis == "yaw" else "deg"
        cells = []
        for m in METRICS:
            text = _fmt(st.measured[m], digits.get(m, 2))
            if st.predicted is not None:
                text += f" ({_fmt(st.predicted[m], digits.get(m, 2))})"
            cells.append(text)
        if st.agree is None:
            verdict = st.note
        else:
            off = [m for m in METRICS if not st.agree[m]]
            verdict = "[green]yes[/green]" if not off else "[red]NO[/red]: " + ", ".join(off)
        step = f"{math.degrees(st.before):g} → {math.degrees(st.after):g} {unit}"
        table.add_row(st.axis, f"{st.start:.1f}", step, *cells, verdict)
    return table


def summary_lines(summary: Summary) -> list[str]:
    """The run summary in words: timing, link and faults."""
    p, j, c = summary.period, summary.jitter, summary.compute
    lines = [
        f"{summary.ticks} ticks in {summary.duration:.2f} s; "
        f"period p50 {p.p50 * 1e3:.3f} ms, p99 {p.p99 * 1e3:.3f} ms, max {p.max * 1e3:.3f} ms; "
        f"jitter p50 {j.p50 * 1e6:.0f} us, p99 {j.p99 * 1e6:.0f} us, max {j.max * 1e6:.0f} us; {summary.overruns} overruns",
        f"compute per tick p50 {c.p50 * 1e6:.0f} us, p99 {c.p99 * 1e6:.0f} us, max {c.max * 1e6:.0f} us; "
        f"link: {summary.crc_errors} CRC errors, {summary.dropped_frames} dropped frames",
    ]
    for f in summary.faults:
        lines.append(f"FAULT {f.kind} at tick {f.tick} ({f.time:.2f} s): {f.detail}")
    lines.append("completed the profile" if summary.completed else "stopped before the end of the profile")
    lines.append(f"log: {summary.log}")
    return lines
