"""`tune design` as a library function: tune each axis and controller; write gain files, summary.md, a PNG per axis."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plant.rig import AXES, Rig
from plant.uncertainty import judged_spreads, robustness_for
from runtime.laws import CONTROLLERS
from tuner.design.axis import Design, design
from tuner.design.plot import plot_axis
from tuner.gainfile import VERSION, GainFile, write_gain_file
from tuner.judge.report import Row, binding_note, markdown_table, robustness_markdown
from tuner.judge.spec import Spec
from tuner.outputs import DirectoryOutput

__all__ = [
    "DEFAULT_CONTROLLERS",
    "PAPER_TABLE_3",
    "RECOMMENDED",
    "DesignJob",
    "controllers_for",
    "is_design_output",
    "run_design_job",
    "uncertainty_note",
]

RECOMMENDED = "recommended.txt"
"""The recommended gain file of each axis, one name a line, relative to the file's own directory (what `make run` sweeps).

Every command that takes gain files accepts this file in their place (:func:`tuner.cli.common.expand_gain_paths`),
so a copied or moved directory still works: ``tune sweep gains/recommended.txt``.
"""

DEFAULT_CONTROLLERS = {
    "pitch": ("pid", "lqr", "lqr-ff", "2dof", "mpc"), "roll": ("pid", "lqr", "lqr-ff", "2dof", "mpc"), "yaw": ("pi",)
}  # fmt: skip
"""What ``--controller all`` tunes: the paper's three pitch/roll designs and its yaw PI (§4), the model-following 2-DOF
and the constrained MPC (roll reuses pitch's search on a symmetric rig, so the MPC's search runs once)."""


@dataclass(frozen=True)
class DesignJob:
    """What a design job produced."""

    designs: list[Design]
    gain_files: list[Path]
    summary: Path
    plots: list[Path]
    recommended: dict[str, Design]  #: per axis: the passing design with the largest margin (or the best failing one)
    wall_time: float  #: [s]

    @property
    def all_pass(self) -> bool:
        """True when every axis has a passing design."""
        return all(d.assessment.passed for d in self.recommended.values())


PAPER_TABLE_3 = """## For comparison: the paper's Table 3

The paper's hand-tuned designs (Table 2 PID, §4.3.1 LQR, LQR-FF with a hand-tuned kff), measured on
the physical rig, not on the models above; `tune evaluate tuner/examples/` scores those designs
on this uncertainty set.

| axis | controller | rise s | settling s | overshoot % | acceptable |
|---|---|---|---|---|---|
| pitch | PID | 2 | 3 | 17 | no |
| pitch | LQR | 2.5 | 3 | 2 | no |
| pitch | LQR-FF | 0.3 | 1 | 2 | yes |
| roll | PID | 2 | 3 | 5 | no |
| roll | LQR | 3.5 | 4 | 2 | no |
| roll | LQR-FF | 0.2 | 1 | 5 | yes |
| yaw | PI | 4 | 8 | 5 | yes |
"""
"""The paper's measured results (Ahmad & Fareed 2024, Table 3), quoted in summary.md for the paper rig."""


def controllers_for(axis: str, controller: str) -> tuple[str, ...]:
    """The controllers ``--controller`` asks for on ``axis``."""
    return DEFAULT_CONTROLLERS[axis] if controller == "all" else (controller,)


def is_design_output(name: str) -> bool:
    """Whether ``name`` is a file `tune design` writes in its ``--out`` directory (which it replaces whole)."""
    return name in _OUTPUT_NAMES


_OUTPUT_NAMES = frozenset(
    [f"{a}-{c}.json" for a in AXES for c in CONTROLLERS] + [f"{a}.png" for a in AXES] + ["summary.md", RECOMMENDED]
)


def run_design_job(
    rig: Rig,
    spec: Spec,
    plan: Sequence[tuple[str, str]],
    out: Path,
    *,
    seed: int = 0,
    nominal_only: bool = False,
    force: bool = False,
    progress: Callable[[str], None] | None = None,
    advance: Callable[[], None] | None = None,
) -> DesignJob:
    """Tune each (axis, controller) of ``plan`` and write the results into ``out``, replacing it whole.

    ``out`` is written as one set (:class:`tuner.outputs.DirectoryOutput`): the gain files,
    ``summary.md``, the PNGs and ``recommended.txt`` go into a directory beside it, which takes its
    place once complete, so an interrupted or failed job leaves ``out`` as it was. Refuses
    (InputError) before any work if ``out`` holds a previous set and ``force`` is not set, or holds
    anything `tune design` does not write.
    Roll reuses the pitch search when the rig's roll models and the spec's roll requirements equal
    pitch's (the paper's symmetry, §3.1); the roll design is still assessed on the roll scenarios.
    """
    started = time.perf_counter()
    target = DirectoryOutput(out, force=force, ours=is_design_output, command="tune design")
    designs: list[Design] = []
    for axis, controller in plan:
        mirror = next((d for d in designs if d.axis == "pitch" and d.controller == controller), None)
        if axis == "roll" and mirror is not None and _symmetric(rig, spec):
            designs.append(_mirror(mirror, rig, spec))
        else:
            designs.append(design(rig, spec, axis, controller, seed=seed, nominal_only=nominal_only, progress=progress))
        if advance:
            advance()
    recommended = _recommend(designs)
    with target.staged() as stage:
        for d in designs:
            write_gain_file(stage / f"{d.axis}-{d.controller}.json", _gain_file(d, rig, spec, nominal_only))
        for a in recommended:
            plot_axis([d for d in designs if d.axis == a], spec.requirements(a), stage / f"{a}.png", rig.name)
        (stage / "summary.md").write_text(_summary(designs, recommended, rig, spec, nominal_only, time.perf_counter() - started))
        # names, not paths: the list is read relative to its own directory, wherever that is copied
        (stage / RECOMMENDED).write_text("".join(f"{d.axis}-{d.controller}.json\n" for d in recommended.values()))
    gain_files = [out / f"{d.axis}-{d.controller}.json" for d in designs]
    plots = [out / f"{a}.png" for a in recommended]
    return DesignJob(designs, gain_files, out / "summary.md", plots, recommended, time.perf_counter() - started)


def _symmetric(rig: Rig, spec: Spec) -> bool:
    return rig.models["roll"] == rig.models["pitch"] and spec.axes.get("roll") == spec.axes.get("pitch")


def _mirror(pitch: Design, rig: Rig, spec: Spec) -> Design:
    from plant.uncertainty import scenarios
    from tuner.judge.assess import assess_on

    cases = scenarios(rig, "roll", spec.robustness)[: len(pitch.cases)]
    assessment = assess_on(pitch.servo, cases, spec.requirements("roll"), rig.sample_time, trajectories=True, rig=rig)
    method = (
        f"the pitch design, reused: the rig's roll models and the roll requirements equal pitch's (paper §3.1). {pitch.method}"
    )
    return dataclasses.replace(
        pitch, axis="roll", assessment=assessment, cases=cases, method=method, wall_time=0.0, reused_from="pitch"
    )


def _recommend(designs: Sequence[Design]) -> dict[str, Design]:
    best: dict[str, Design] = {}
    for d in designs:
        cur = best.get(d.axis)
        key = (d.assessment.passed, d.assessment.margin)
        if cur is None or key > (cur.assessment.passed, cur.assessment.margin):
            best[d.axis] = d
    return best


def _gain_file(d: Design, rig: Rig, spec: Spec, nominal_only: bool) -> GainFile:
    a = d.assessment
    design_block = {
        **d.parameters,
        "method": d.method,
        "objective": d.method.rsplit("; objective: ", 1)[-1],
        "seed": d.seed,
        "evaluations": d.simulations,
        "wall_time": round(d.wall_time, 3),
        "stages": d.stages,
        "searched_on": "the nominal model only (--nominal)" if nominal_only else "the uncertainty set",
        "uncertainty_set": _uncertainty_set(rig, spec, d.axis),  # what predicted and pass were judged on, always
    }
    if d.reused_from:
        design_block["reused_from"] = d.reused_from  # evaluations and stages are those of that axis's search
    extra = {
        "design": design_block,
        "rig": {"name": rig.name, "sha256": rig.sha256, "source": rig.source},
        "spec": spec.as_dict(),
        "predicted": a.predicted(),
        "certificate": d.certificate,
        "version": VERSION,
    }
    # the digest binds the claim in `predicted` to the content it was judged on (gains, axis, loop, spec, rig)
    return GainFile(d.axis, d.controller, rig.sample_time, rig.u_max, d.gains, extra).with_digest()


def _uncertainty_set(rig: Rig, spec: Spec, axis: str) -> dict[str, Any]:
    """The robustness the scenarios were built from, with the spec's and the rig file's range of each coefficient."""
    rob = robustness_for(rig, axis, spec.robustness)
    out: dict[str, Any] = {f.name: getattr(rob, f.name) for f in dataclasses.fields(rob)}
    spreads = judged_spreads(rig, axis, spec.robustness)
    out["rule"] = "each coefficient's spread is the wider of the spec's and the rig file's identified one (their union)"
    out["spreads_from"] = {s.name: s.source for s in spreads}
    out["spec_spreads"] = {s.name: s.spec for s in spreads}
    out["identified_spreads"] = {s.name: {"value": s.identified, "table": s.table} for s in spreads if s.identified is not None}
    return out


def uncertainty_note(rig: Rig, spec: Spec, axis: str) -> str:
    """One line: the coefficient spreads ``axis`` is judged on and where each comes from (screen and summary.md).

    Example: ``pitch judged on gain ±20 %, damping ±20 %, stiffness ±20 % (the spec's; the rig file's identified
    [uncertainty.pitch] gain ±5 %, damping ±5 %, stiffness ±5 % is narrower and does not replace it)``.
    """
    spreads = judged_spreads(rig, axis, spec.robustness)
    judged = ", ".join(f"{s.name} ±{100 * s.judged:.3g} %" for s in spreads)
    identified = [s for s in spreads if s.identified is not None]
    if not identified:
        return f"{axis} judged on {judged} (the spec's; the rig file identified no range for {axis})"
    table = identified[0].table
    follows = " (roll follows pitch's model)" if axis == "roll" and table == "uncertainty.pitch" else ""
    data = ", ".join(f"{s.name} ±{100 * (s.identified or 0.0):.3g} %" for s in identified)
    wider = [s.name for s in identified if s.source != "spec [robustness]"]
    if not wider:
        return (f"{axis} judged on {judged} (the spec's; the rig file's identified [{table}]{follows} {data} is narrower "
                "and does not replace it)")  # fmt: skip
    return (f"{axis} judged on {judged} (the wider of the spec's and the rig file's identified [{table}]{follows} "
            f"{data}: {', '.join(wider)} from the data)")  # fmt: skip


def _summary(
    designs: Sequence[Design], recommended: dict[str, Design], rig: Rig, spec: Spec, nominal_only: bool, wall: float
) -> str:
    rows = [Row(f"{d.axis}-{d.controller}.json", d.axis, d.controller, d.assessment) for d in designs]
    where = "every scenario of the uncertainty set"
    if nominal_only:
        where += " (the search saw the nominal model only: --nominal, as the paper tuned)"
    lines = [
        f"# Designs for rig `{rig.name}` against spec `{spec.source}`",
        "",
        f"Judged on the sampled {1 / rig.sample_time:g} Hz loop (ZOH plant, actuator lag, computational delay, "
        f"±{rig.u_max:g} PWM clamp) on {where}. Worst case is the worst value of each metric over the scenarios.",
        "",
        "Uncertainty set, per axis (the union of the spec's range and any range the rig file identified from data):",
        "",
        *(f"- {uncertainty_note(rig, spec, axis)}" for axis in recommended),
        "",
        markdown_table(rows),
        "Stability margins of the sampled loop broken at the actuator input (the MPC: its unconstrained law; the "
        "2-DOF: its feedback), the worst of each over the set, and the response to the spec's step torque at the plant "
        "input (worst peak deviation, worst recovery into the band):",
        "",
        robustness_markdown(rows),
        "## Recommended",
        "",
    ]
    for axis, d in recommended.items():
        verdict = "passes on every scenario" if d.assessment.passed else "**no design meets the spec**; the best one"
        lines.append(f"- **{axis}**: `{d.axis}-{d.controller}.json` {verdict}: {binding_note(d.assessment)}.")
    lines += [
        "",
        "## Certificates (quadratic stability over the vertex polytope)",
        "",
        "The table above judges each scenario (vertex) one at a time. A certificate is a stronger, separate claim: one "
        "Lyapunov function proving stability for every plant in the hull of the vertices, even one that drifts while it "
        "runs. A design can pass every scenario without one.",
        "",
    ]
    for d in designs:
        c = d.certificate
        if c.get("holds"):
            text = f"stability proven over the hull, rho = {c['rho']:.5f} per sample, decay {c['decay_rate']:.3g} 1/s"
        else:
            text = "no certificate"
        lines.append(f"- `{d.axis}-{d.controller}`: {text}. {c.get('covers', '')}")
    if rig.name == "paper":
        lines += ["", PAPER_TABLE_3]
    simulated = sum(d.simulations for d in designs if d.reused_from is None)
    lines += ["", f"Wall time {wall:.1f} s; {simulated:,} step responses simulated.", ""]
    return "\n".join(lines)
