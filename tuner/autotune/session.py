"""The stages of `tune autotune`: hold, excite, identify, design, verify; each bounded, each able to stop the run.

1. **hold**: the design job (:func:`tuner.design.job.run_design_job`) on the rig file's nominal model and its
   uncertainty set; it must pass the spec there, and `tune deploy`'s fresh judgement judges it again before it flies.
2. **excite**: the holding design flies a reference PRBS (:data:`EXCITATION` about zero, after :data:`HOLD` s at
   rest), in closed loop: the references stay far inside the envelope, the law's clamp keeps ``|u| <= u_max``,
   and the run is watched by deploy's runaway check (the holding design's tube on the rig's uncertainty set),
   the envelope and the link's watchdogs.
3. **identify**: closed-loop instrumental variables on that run (:mod:`tuner.identify.closed_loop`), checked as
   `tune identify` checks (:func:`tuner.identify.plausibility.doubts`, ranges below ±100 %); the rig file
   with the identified model and its range is written (``rig.toml``).
4. **design**: the design job on the identified rig file (its range united with the spec's).
5. **verify**: the new design flies the spec's step profile (``+step, 0, -step, 0``); every measured step
   must pass the spec; each is set beside the prediction, and the identified model in the new law is set
   beside the whole flight (the cross-validation: another law, another profile than the model was fitted on).

A stage that fails raises :class:`StageFailed` naming it and why. A flight ends by the loop's safe stop
(motors to idle, then off) whatever happens, so a fault in any flight leaves the rig stopped; what
flew last is the holding design or the checked new one. Everything is written into a staging directory
beside ``out`` that replaces ``out`` only when every stage has passed (:class:`tuner.outputs.DirectoryOutput`):
a failed or interrupted autotune leaves ``out`` as it was.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant import excitation
from plant.errors import InputError
from plant.rig import Rig, load_rig
from runtime.loop import LoopConfig
from runtime.profile import Profile, multistep, write_profile
from runtime.safety import SafetyLimits
from tuner.deploy.prediction import open_loop_stable
from tuner.deploy.session import SessionResult, StepResult, deploy
from tuner.design.job import run_design_job
from tuner.gainfile import load_gain_file
from tuner.identify.excitation_profile import QUIET
from tuner.identify.identification import Comparison, Identification, closed_loop_comparison, identify_logs, read_record
from tuner.judge.metrics import METRICS
from tuner.judge.spec import Spec, load_spec
from tuner.judge.verdict import passes
from tuner.outputs import DirectoryOutput

__all__ = [
    "EXCITATION",
    "FAMILY",
    "HOLD",
    "STAGES",
    "AutotuneResult",
    "StageFailed",
    "excitation_reference",
    "is_autotune_output",
    "run_autotune",
]

STAGES = ("hold", "excite", "identify", "design", "verify")
"""The stages, in the order they run."""

EXCITATION = {
    "pitch": (math.radians(4.0), 0.3, 12.0),
    "roll": (math.radians(4.0), 0.3, 12.0),
    "yaw": (math.radians(20.0), 1.0, 24.0),
}
"""Per axis: the reference PRBS's level [rad, yaw rad/s], its clock [s] and its length [s].

±4 deg is a tenth of the ±35 deg envelope, and the PRBS's 8 deg steps under a design that overshoots at most
10 % keep the rig within some ±5 deg; far above the filtered IMU noise (some 0.05 deg). The clock is about a
third of the closed loop's rise time, so the PRBS spans its band (Eq. 15's modes at 3.7 rad/s, the loop's at
2-6 rad/s); 12 s is some forty switchings, enough to pin three coefficients to a few tenths of a per cent.
"""

HOLD = 2.0
"""Time [s] the holding design holds the rig at rest before the excitation starts."""

FAMILY = {"pitch": "lqr-ff", "roll": "lqr-ff", "yaw": "pi"}
"""The family designed by default, for the hold and the final design: the paper's (Fig. 17, §4)."""

_OURS = {"rig.toml", "report.md", "excite.csv", "excite-profile.csv", "verify.csv", "verify-profile.csv", "identify.png", "hold",
         "gains"}  # fmt: skip


def is_autotune_output(name: str) -> bool:
    """Whether a file or directory name in the output directory is one `tune autotune` writes."""
    return name in _OURS


class StageFailed(Exception):
    """A stage that did not pass: the rig was stopped safely (or never armed), and nothing was written."""

    def __init__(self, stage: str, reason: str) -> None:
        self.stage, self.reason = stage, reason
        super().__init__(f"stage {stage} failed: {reason}")


@dataclass(frozen=True)
class AutotuneResult:
    """What a completed autotune found and wrote (paths under ``out``)."""

    out: Path
    identification: Identification
    hold: Path  #: the holding design's gain file
    design: Path  #: the new design's gain file
    steps: list[StepResult]  #: the verification flight's steps, measured and predicted
    passed: list[bool]  #: whether each measured step passes the spec
    validation: Comparison  #: the identified model in the new law, beside the verification flight
    report: Path


def excitation_reference(axis: str, sample_time: float, *, seed: int = 0) -> Profile:
    """The excitation flight's profile: at rest for ``QUIET + HOLD`` s, then :data:`EXCITATION`'s reference PRBS."""
    level, clock, duration = EXCITATION[axis]
    t, r = excitation.prbs(duration, sample_time, level, seed=seed, min_hold=clock)
    t, r = t[:-1], r[:-1]
    changes = np.flatnonzero(np.r_[True, np.diff(r) != 0.0])
    start = QUIET + HOLD  # the first second at rest, as tune excite starts (QUIET)
    times = (0.0, *(start + float(t[i]) for i in changes))
    return Profile(times, start + duration, references={axis: (0.0, *(float(r[i]) for i in changes))})


def run_autotune(
    axis: str,
    rig: Rig,
    out: Path,
    *,
    port: str | None = None,
    spec: Spec | None = None,
    controller: str | None = None,
    force: bool = False,
    noise: bool = True,
    seed: int = 0,
    effort: float = 1.0,
    baudrate: int = 115200,
    limits: SafetyLimits | None = None,
    config: LoopConfig | None = None,
    realtime: bool = True,
    progress: Callable[[str], None] | None = None,
    notify: Callable[[str, str], None] | None = None,
    hold_files: Sequence[Path] = (),
) -> AutotuneResult:
    """Run every stage on ``rig`` (the simulator of it, or the rig on ``port``) and write the set into ``out``.

    Parameters
    ----------
    axis : pitch, roll or yaw
    rig : the rig file: its nominal model makes the holding design; on the simulator it is also the plant
    out : the output directory, replaced whole when every stage has passed (``force``: replace an earlier set)
    port : a serial port or pyserial URL (`tune virtual-rig`'s pty); None: the lock-step simulator
    spec : the requirements (default: the paper's)
    controller : the family designed (default :data:`FAMILY`)
    noise : IMU noise on the simulator
    seed : the excitation's and the design searches' seed
    effort : the design searches' budget (:func:`tuner.design.job.run_design_job`)
    limits, config, baudrate, realtime, notify : as :func:`tuner.deploy.session.deploy` takes them
    progress : called with one line per stage as it starts and ends
    hold_files : holding designs to fly instead of designing them (`--hold`), one per axis held; each is judged
        afresh on ``rig`` before it flies, as `tune deploy` judges a gain file

    Raises
    ------
    StageFailed
        A stage did not pass (the rig stopped safely; ``out`` untouched).
    InputError
        Bad input (a port that is not there, an output directory that is not ours), before anything flies.
    """
    say = progress or (lambda _line: None)
    the_spec = spec or load_spec(None)
    family = controller or FAMILY[axis]
    target = DirectoryOutput(out, force=force, ours=is_autotune_output, command="tune autotune")
    fly = _Flight(port, noise, baudrate, limits, config, realtime, notify, out)
    # an inverted rig's other tilt axis is unstable too: it is held by a design of its own in every flight
    held = [a for a in ("pitch", "roll") if a != axis and not open_loop_stable(rig, a)]
    plan = [(axis, family), *((a, FAMILY[a]) for a in held)]
    given = _given_holds(hold_files, [a for a, _ in plan])
    with target.staged() as stage:
        also = f" (and {', '.join(held)}: open-loop unstable, held in every flight)" if held else ""
        if given:
            (stage / "hold").mkdir()
            holds = [Path(shutil.copy2(given[a], stage / "hold" / given[a].name)) for a, _ in plan]
            say(f"hold: {', '.join(str(given[a]) for a, _ in plan)} (--hold){also}")
        else:
            say(f"hold: designing {axis} {family} on the {rig.nominal_model(axis)[0]} model of rig {rig.name!r}{also}")
            holds = _design("hold", rig, the_spec, plan, stage / "hold", seed, effort)
        hold = holds[0]
        say(f"hold: {', '.join(h.name for h in holds)} {_passes(holds)} the spec on rig {rig.name!r}'s uncertainty set")

        profile = write_profile(stage / "excite-profile.csv", excitation_reference(axis, rig.sample_time, seed=seed))
        level, _, duration = EXCITATION[axis]
        unit, scale = ("deg/s", math.degrees(level)) if axis == "yaw" else ("deg", math.degrees(level))
        say(f"excite: {hold.name} holds the rig {HOLD:g} s, then a reference PRBS of ±{scale:g} {unit} for {duration:g} s")
        fly("excite", holds, rig, profile, stage / "excite.csv", say)

        say(f"identify: closed-loop instrumental variables on excite.csv under {hold.name}")
        ident, identified = _identify(axis, rig, stage, out, hold)
        say(f"identify: {_model_line(ident)}; closed-loop fit {ident.estimation.fit:.1f} %")

        say(f"design: {axis} {family} on the identified model and its range")
        designs = _design("design", identified, the_spec, plan, stage / "gains", seed, effort)
        design = designs[0]
        say(f"design: {', '.join(d.name for d in designs)} {_passes(designs)} the spec on the identified rig's uncertainty set")

        req = the_spec.requirements(axis)
        step_profile = write_profile(stage / "verify-profile.csv", multistep({axis: (req.step, req.horizon)}))
        say(f"verify: {design.name} flies the spec's step profile on {axis}")
        session = fly("verify", designs, identified, step_profile, stage / "verify.csv", say, simulated=rig)
        verdicts = [bool(passes(np.array([s.measured[m] for m in METRICS]), req)) for s in session.steps]
        flown = read_record(stage / "verify.csv", axis)
        validation = closed_loop_comparison(ident.model, flown, load_gain_file(design), identified)
        say(f"verify: {sum(verdicts)} of {len(verdicts)} steps pass the spec; the identified model predicts the flight "
            f"with a fit of {validation.fit:.1f} %")  # fmt: skip
        if not session.steps or not all(verdicts):
            steps = zip(session.steps, verdicts, strict=True)
            failed = [f"{math.degrees(s.before):g} -> {math.degrees(s.after):g}" for s, ok in steps if not ok]
            raise StageFailed("verify", f"measured steps that fail the spec: {', '.join(failed) or 'none measured'}")

        from tuner.autotune.report import report_markdown
        from tuner.identify.plot import plot_identification

        plot_identification(ident, stage / "identify.png")
        report = stage / "report.md"
        text = report_markdown(ident, rig, hold, design, session.steps, verdicts, validation, the_spec)
        report.write_text(text.replace(str(stage), str(out)))
    return AutotuneResult(out, ident, out / "hold" / hold.name, out / "gains" / design.name, session.steps, verdicts,
                          validation, out / "report.md")  # fmt: skip


# ---------------------------------------------------------------------- stages


def _passes(files: Sequence[Path]) -> str:
    return "passes" if len(files) == 1 else "pass"


def _given_holds(paths: Sequence[Path], axes: list[str]) -> dict[str, Path]:
    """``--hold`` gain files by axis: none, or exactly one for each axis autotune holds (judged later, by deploy)."""
    if not paths:
        return {}
    files = {load_gain_file(p).axis: Path(p) for p in paths}
    if len(files) != len(paths) or set(files) != set(axes):
        given = ", ".join(f"{p} ({load_gain_file(p).axis})" for p in paths)
        raise InputError("option", "--hold", given, f"one gain file for each axis held: {', '.join(axes)}")
    return files


def _design(stage: str, rig: Rig, spec: Spec, plan: list[tuple[str, str]], where: Path, seed: int, effort: float) -> list[Path]:
    """The design job of ``plan`` (axis, family) into ``where``: its gain files in plan order, which must all pass."""
    job = run_design_job(rig, spec, plan, where, seed=seed, effort=effort, jobs=1)
    for axis, family in plan:
        chosen = job.recommended[axis]
        if not chosen.assessment.passed:
            binding = chosen.assessment.binding
            raise StageFailed(stage, f"no {axis} {family} design passes the spec on rig {rig.name!r}'s uncertainty set "
                              f"(binding: {binding})")  # fmt: skip
    return job.gain_files


def _identify(axis: str, rig: Rig, stage: Path, out: Path, hold: Path) -> tuple[Identification, Rig]:
    """Identify from ``excite.csv`` under ``hold``; write ``rig.toml`` (naming the final paths) and load it."""
    from tuner.identify.identified_rig import identified_rig_text
    from tuner.identify.plausibility import doubts

    try:
        ident = identify_logs(stage / "excite.csv", axis, rig, closed_loop=hold)
        problems = doubts(ident)
        if problems:
            raise problems[0]
        text = identified_rig_text(ident, str(stage / "rig.toml"))
    except InputError as exc:
        raise StageFailed("identify", str(exc)) from None
    (stage / "rig.toml").write_text(text.replace(str(stage), str(out)))
    return ident, load_rig(stage / "rig.toml")


def _model_line(ident: Identification) -> str:
    from tuner.identify.identification import model_text

    m = ident.model
    spread = ", ".join(f"{k} ±{100 * v:.1f} %" for k, v in ident.spreads.items())
    return f"{model_text(ident.axis, m)} ({spread})"


def _log_kept(session: SessionResult) -> str:
    return f"; its log: {session.summary.log}" if session.summary.log else ""


class _Flight:
    """One flight of `tune deploy`'s session (validation, spin check, runaway watch, safe stop), as a stage."""

    def __init__(self, port: str | None, noise: bool, baudrate: int, limits: SafetyLimits | None, config: LoopConfig | None,
                 realtime: bool, notify: Callable[[str, str], None] | None, out: Path) -> None:  # fmt: skip
        self.port, self.noise, self.baudrate, self.limits = port, noise, baudrate, limits
        self.config, self.realtime, self.notify, self.out = config, realtime, notify, out

    def _keep(self, stage: str, log: Path) -> Path | None:
        """Move a failed flight's log out of the staging directory (which goes): ``<out>.<stage>-failed.csv`` beside
        ``out``, or ``-<k>`` after it where that exists (nothing is overwritten); None if there is no log."""
        if not log.exists():
            return None
        for k in range(1000):
            kept = self.out.parent / f"{self.out.name}.{stage}-failed{'' if k == 0 else f'-{k}'}.csv"
            try:
                with open(kept, "xb") as f, open(log, "rb") as src:  # exclusive: never another file of that name
                    shutil.copyfileobj(src, f)
            except FileExistsError:
                continue
            log.unlink()
            return kept
        return None

    def __call__(self, stage: str, files: list[Path], rig: Rig, profile: str | Path, log: Path, say: Callable[[str], None],
                 *, simulated: Rig | None = None) -> SessionResult:  # fmt: skip
        from tuner.deploy.session import summary_lines

        try:
            result = deploy(files, rig, port=self.port, profile=profile, log=log, noise=self.noise, baudrate=self.baudrate,
                            limits=self.limits, config=self.config, notify=self.notify, realtime=self.realtime,
                            simulated=simulated if self.port is None else None)  # fmt: skip
        except InputError as exc:
            if exc.field in ("--port", "--baud", "--silence"):
                raise  # the user's input, not the stage's verdict
            kept = self._keep(stage, log)  # a spin check's refusal flew a ramp and a doublet: its log is kept
            raise StageFailed(stage, str(exc).replace(str(log), str(kept)) if kept else str(exc)) from None
        (session,) = result.sessions
        if session.summary.faults or not session.summary.completed:  # the staging directory goes: its log is kept
            kept = self._keep(stage, log)
            session = dataclasses.replace(session, summary=dataclasses.replace(session.summary, log=str(kept) if kept else None))
        for line in summary_lines(session.summary, real_time=self.port is not None):
            say(f"{stage}: {line}")
        if result.interrupted:
            raise KeyboardInterrupt
        if session.summary.faults:
            f = session.summary.faults[0]
            raise StageFailed(stage, f"fault {f.kind} at {f.time:.2f} s ({f.detail}); the rig was stopped safely "
                              f"(motors to idle, then off){_log_kept(session)}")  # fmt: skip
        if not session.summary.completed:
            raise StageFailed(stage, "the run stopped before the end of its profile; the rig was stopped safely"
                              f"{_log_kept(session)}")  # fmt: skip
        return session
