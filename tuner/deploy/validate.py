"""Validating gain files before arming: the recorded fields against the target rig, the digest, and the claim judged afresh.

A gain file's ``"pass": true`` is a claim, not a fact: nothing stops a hand edit of ``gains.ki`` or
of ``axis`` from leaving the claim in place. So every file is judged again here, by the judge
`tune design` uses (:func:`tuner.judge.assess.assess`), on the target rig's uncertainty set
against the requirements the file records (its ``spec`` block; the default spec if it records
none), with the law exactly as it will run (its clamp no wider than the rig's ``u_max``). The
file is refused when that judgement fails, whatever the file says, and the deploy compares its
measurements with this fresh prediction rather than with the file's.

The digest (:meth:`tuner.gainfile.GainFile.digest_status`) says whether the file is what was
judged: ``differs`` (edited since) and ``absent`` (an example or a file of an older version:
unverified) are reported in one line each; neither is refused on its own, because the fresh
judgement, not the digest, is what stands between the file and the motors, and refusing a
passing edited file would only push the user to ``--force``, which overrides every check.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from plant.errors import InputError
from plant.rig import Rig
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.gainfile import GainFile, digest_note
from tuner.judge.assess import Assessment, assess
from tuner.judge.failing import METRIC_UNITS, failures, requirement_name
from tuner.judge.report import REQUIREMENTS
from tuner.judge.robust_verdict import ROBUST_REQUIREMENTS, ROBUST_UNITS, robust_bound
from tuner.judge.spec import Spec, load_spec, spec_from_record
from tuner.judge.verdict import STRICT, limits, metric_index

__all__ = ["Judged", "Validation", "failing", "judge", "law_for", "recorded_spec", "validate"]


@dataclass(frozen=True)
class Judged:
    """One gain file judged afresh on the target rig: the spec it was judged against and the verdict."""

    file: GainFile
    spec: Spec
    assessment: Assessment
    seconds: float  #: [s] wall time of the judgement


@dataclass(frozen=True)
class Validation:
    """What :func:`validate` found: every file judged, the mismatches ``force`` overrode, and digest notes."""

    judged: list[Judged]
    warnings: list[str]
    notes: list[str]


def law_for(gf: GainFile, rig: Rig) -> ServoGains | ModelFollowingGains | MpcGains | RobustFfGains:
    """The law of ``gf`` with its clamp no wider than the rig's ``u_max``: ``--force`` overrides a check, not the rig's limit."""
    law = gf.servo()
    if isinstance(law, MpcGains | RobustFfGains):  # the MPC's box is its clamp; the robust-ff law's clamp likewise
        inside = math.isfinite(law.u_max) and 0.0 < law.u_max <= rig.u_max
        return law if inside else dataclasses.replace(law, u_max=rig.u_max)
    servo = law.feedback if isinstance(law, ModelFollowingGains) else law
    inside = math.isfinite(servo.u_max) and 0.0 < servo.u_max <= rig.u_max
    clamped = servo if inside else dataclasses.replace(servo, u_max=rig.u_max)
    return dataclasses.replace(law, feedback=clamped) if isinstance(law, ModelFollowingGains) else clamped


def recorded_spec(gf: GainFile) -> Spec:
    """The requirements ``gf`` claims to meet: its ``spec`` block, else the default spec (older files, examples)."""
    if "spec" not in gf.extra:
        return load_spec(None)
    spec = spec_from_record(gf.extra["spec"], gf.source)
    if gf.axis not in spec.axes:
        recorded = ", ".join(spec.axes)
        expected = f"the {gf.axis} requirements the file was judged against (it records {recorded})"
        raise InputError(gf.source, f"spec.axes.{gf.axis}", None, expected)
    return spec


def judge(gf: GainFile, rig: Rig) -> Judged:
    """Judge ``gf`` afresh on ``rig``'s uncertainty set against its recorded spec, with the law as it will run.

    Every scenario's step response is kept (``assessment.evaluation.y``): :mod:`tuner.deploy.prediction`
    makes the run's runaway check of them.
    """
    started = time.perf_counter()
    spec = recorded_spec(gf)
    assessment = assess(law_for(gf, rig), rig, gf.axis, spec, trajectories=True)  # kept: the run is watched against them
    return Judged(gf, spec, assessment, time.perf_counter() - started)


_UNITS = METRIC_UNITS


def _shown(value: float, unit: str) -> str:
    if math.isnan(value):
        return "diverged"
    return "never" if math.isinf(value) else f"{value:.4g} {unit}"


def _binding(j: Judged) -> tuple[str, str]:
    """The fresh judgement's binding requirement: its value and its bound in words (``0.061``, ``at least 0.2``)."""
    a, gf = j.assessment, j.file
    if a.binding in ROBUST_REQUIREMENTS and a.stability is not None:  # a stability margin or the push (issue 11)
        v, bound = robust_bound(
            a.binding, j.spec.requirements(gf.axis), a.stability, a.disturbance, a.labels.index(a.binding_scenario)
        )
        return _shown(v, ROBUST_UNITS[a.binding]).strip(), bound
    k = metric_index(a.binding)
    limit = float(limits(j.spec.requirements(gf.axis))[k])
    unit = _UNITS[a.binding]
    return _shown(a.worst[a.binding], unit), f"{'below' if STRICT[k] else 'at most'} {limit:g} {unit}"


def failing(j: Judged) -> list[str]:
    """Every requirement the fresh judgement fails, worst first, each as ``settling time on <scenario>: 1.118 s, required
    below 0.3 s``: its worst scenario's value and the bound (issue 23: the binding one alone hid a 2.5 dB gain margin).
    The list is :func:`tuner.judge.failing.failures`', the one ``tune design`` names."""
    found = failures(j.assessment, j.spec.requirements(j.file.axis))
    return [f"{requirement_name(f.requirement)} on {f.scenario}: {f.value}" + (f", required {f.bound}" if f.bound else "")
            for f in found]  # fmt: skip


def _claims_failing(j: Judged, rig: Rig) -> InputError:
    """The one line refusing a file whose designer judged it failing: what binds, where, its value and its limit."""
    a, gf = j.assessment, j.file
    if not a.passed:
        every = failing(j)
        if every:
            why = (f"; it fails {'; '.join(every)} (judged afresh on the {a.scenarios} scenarios of rig "
                   f"{rig.name!r}, spec {j.spec.source!r})")  # fmt: skip
        else:
            shown, bound = _binding(j)
            why = (
                f"; it fails {REQUIREMENTS.get(a.binding, a.binding)} on {a.binding_scenario}: {shown}, required {bound} "
                f"(judged afresh on the {a.scenarios} scenarios of rig {rig.name!r}, spec {j.spec.source!r})"
            )
    else:  # passes here (another rig or spec than its designer's): what the file itself records as binding
        block = gf.extra.get("predicted", {}).get("binding") if isinstance(gf.extra.get("predicted"), dict) else None
        said = block if isinstance(block, dict) else {}
        why = (
            f"; the file records {REQUIREMENTS.get(str(said.get('requirement')), said.get('requirement'))} failing on "
            f"{said.get('scenario')}, though judged afresh on rig {rig.name!r} it passes"
        )
    return InputError(
        gf.source, "predicted.pass", gf.passed, f"true (a design that met the spec on every scenario){why}; --force to deploy it"
    )


def _failure(j: Judged, rig: Rig) -> InputError:
    """The one line refusing a file that fails when judged afresh (claiming to pass or nothing): requirement, value, limit."""
    a, gf = j.assessment, j.file
    shown, bound = _binding(j)
    claim = 'for the file\'s "pass": true to hold' if gf.passed else "for a file that claims nothing to be deployed"
    edited = {"differs": "; its content differs from its digest: edited since it was judged",
              "absent": "; it has no digest: unverified"}.get(gf.digest_status, "")  # fmt: skip
    named = REQUIREMENTS.get(a.binding, ROBUST_REQUIREMENTS.get(a.binding, a.binding))
    others = [f for f in failing(j) if not f.startswith(f"{named} ")]
    also = f"; it also fails {'; '.join(others)}" if others else ""
    return InputError(
        gf.source,
        f"{a.binding} on {a.binding_scenario}",
        shown,
        f"{bound} (spec {j.spec.source!r}, {gf.axis}) {claim}: judged afresh on the "
        f"{a.scenarios} scenarios of rig {rig.name!r} it fails{also}{edited}",
    )


def validate(files: Sequence[GainFile], rig: Rig, *, force: bool = False) -> Validation:
    """Check each gain file against ``rig`` before arming and judge it afresh; see the module docstring.

    A gain file must have the loop's sample time, a ``u_max`` no larger than the rig's, the target
    rig's sha256, no ``"pass": false``, and pass when judged afresh (:func:`judge`); a file that claims
    nothing (the paper's examples) stands on that judgement alone. Without ``force``
    the first mismatch is an :class:`InputError` naming the file and the field (for a failed
    judgement, the failing requirement); with it, the mismatches are returned as warnings. A
    malformed recorded spec is bad input, which ``force`` does not override.
    """
    problems: list[InputError] = []
    judged: list[Judged] = []
    notes: list[str] = []
    for gf in files:
        if abs(gf.sample_time - rig.sample_time) > 1e-12:
            problems.append(InputError(gf.source, "sample_time", gf.sample_time, f"the loop's sample time {rig.sample_time:g} s"))
        if not (math.isfinite(gf.u_max) and 0 < gf.u_max <= rig.u_max):
            expected = f"a positive command limit at most the u_max {rig.u_max:g} PWM of rig {rig.name!r}"
            problems.append(InputError(gf.source, "u_max", gf.u_max, expected))
        block = gf.extra.get("rig")
        made_for = block.get("sha256") if isinstance(block, dict) else None
        if made_for != rig.sha256:
            problems.append(InputError(gf.source, "rig.sha256", made_for, f"the target rig {rig.name!r} ({rig.sha256[:12]}...)"))
        j = judge(gf, rig)
        judged.append(j)
        if gf.passed is False:  # its designer judged it failing: not ours to overrule without --force
            problems.append(_claims_failing(j, rig))
        # a file that claims nothing (the paper's examples, a hand-written file) stands on the fresh judgement alone
        if gf.passed is not False and not j.assessment.passed:
            problems.append(_failure(j, rig))
        note = digest_note(gf)
        if note is not None:
            verdict = "passes" if j.assessment.passed else "fails"
            verdict += f" ({j.assessment.scenarios} scenarios)"
            notes.append(f"{gf.source}: {note}; judged afresh on rig {rig.name!r}: {verdict}")
    if problems and not force:
        raise problems[0]
    return Validation(judged, [str(p) for p in problems], notes)
