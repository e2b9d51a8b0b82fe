"""`tune design` as a library function: tune each axis and controller; write gain files, summary.md, a PNG per axis."""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plant.rig import AXES, Rig
from plant.uncertainty import judged_spreads
from runtime.laws import CONTROLLERS
from tuner.design.certificate_text import certificate_lines
from tuner.design.claim import claimed
from tuner.design.front import Front, front_csv, front_file, trace_front
from tuner.design.knob import design_to, promised
from tuner.design.parallel import Submit, pool, workers
from tuner.design.plot import plot_axis
from tuner.design.problem import Problem
from tuner.design.promise import default_design, kept
from tuner.design.recommend import DISK_MARGIN_FLOOR, RULE, Recommendation, disk_margin, recommend, settling
from tuner.design.recommend_text import summary_lines
from tuner.design.tuned import Design
from tuner.gainfile import VERSION, GainFile, write_gain_file
from tuner.gains_text import gains_text
from tuner.judge.failing import failures
from tuner.judge.paper_table import table_3_markdown
from tuner.judge.report import Row, binding_note, markdown_table, robustness_markdown
from tuner.judge.spec import Requirements, Spec
from tuner.outputs import DirectoryOutput

__all__ = [
    "DEFAULT_CONTROLLERS",
    "PAPER_TABLE_3",
    "RECOMMENDED",
    "DesignJob",
    "controllers_for",
    "gain_file_of",
    "is_design_output",
    "run_design_job",
    "searched",
    "uncertainty_note",
]

RECOMMENDED = "recommended.txt"
"""The recommended gain file of each axis, one name a line, relative to the file's own directory (what `make run` sweeps).

Every command that takes gain files accepts this file in their place (:func:`tuner.cli.common.expand_gain_paths`),
so a copied or moved directory still works: ``tune sweep gains/recommended.txt``.
"""

DEFAULT_CONTROLLERS = {
    "pitch": ("pid", "lqr", "lqr-ff", "2dof", "mpc", "robust-ff"),
    "roll": ("pid", "lqr", "lqr-ff", "2dof", "mpc", "robust-ff"),
    "yaw": ("pi",),
}  # fmt: skip
"""What ``--controller all`` tunes: the paper's three pitch/roll designs and its yaw PI (§4), the model-following 2-DOF,
the constrained MPC and the robust feedforward (roll reuses pitch's search on a symmetric rig, so each search runs once)."""


@dataclass(frozen=True)
class DesignJob:
    """What a design job produced."""

    designs: list[Design]
    gain_files: list[Path]
    summary: Path
    plots: list[Path]
    recommended: dict[str, Design]  #: per axis: by the rule of :mod:`tuner.design.recommend`
    wall_time: float  #: [s]
    recommendations: dict[str, Recommendation] = dataclasses.field(default_factory=dict)  #: with runner-up and reasons
    fronts: list[Front] = dataclasses.field(default_factory=list)  #: with ``--front``: per axis and family

    @property
    def all_pass(self) -> bool:
        """True when every axis has a passing design."""
        return all(d.assessment.passed for d in self.recommended.values())


PAPER_TABLE_3 = f"""## For comparison: the paper's Table 3

The paper's hand-tuned designs (Table 2 PID, §4.3.1 LQR, LQR-FF with a hand-tuned kff), measured on
the physical rig, not on the models above; `tune evaluate tuner/examples/` scores those designs
on this uncertainty set.

{table_3_markdown()}"""
"""The paper's measured results (Ahmad & Fareed 2024, Table 3), quoted in summary.md for the paper rig."""


def controllers_for(axis: str, controller: str) -> tuple[str, ...]:
    """The controllers ``--controller`` asks for on ``axis``."""
    return DEFAULT_CONTROLLERS[axis] if controller == "all" else (controller,)


def is_design_output(name: str) -> bool:
    """Whether ``name`` is a file `tune design` writes in its ``--out`` directory (which it replaces whole).

    ``name`` is relative to the directory; a sub-directory ends in ``/`` (``front/``, ``front/pitch-lqr/``).
    """
    if name in _OUTPUT_NAMES or name == "front/":
        return True
    parts = name.split("/")
    if len(parts) != 3 or parts[0] != "front" or f"{parts[1]}.json" not in _OUTPUT_NAMES:
        return False
    return parts[2] == "" or (len(parts[2]) == 7 and parts[2][:2].isdigit() and parts[2].endswith(".json"))


_OUTPUT_NAMES = frozenset(
    [f"{a}-{c}.json" for a in AXES for c in CONTROLLERS]
    + [f"{a}.png" for a in AXES]
    + ["summary.md", RECOMMENDED]
    + [f"front-{a}.png" for a in AXES]
    + [f"{a}-{kind}.png" for a in AXES for kind in ("loop", "disturbance")]
    + ["front.csv"]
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
    settling_target: float | None = None,
    objective: str | None = None,
    front: int | None = None,
    effort: float = 1.0,
    jobs: int | None = None,
    done: Callable[[Design], None] | None = None,
) -> DesignJob:
    """Tune each (axis, controller) of ``plan`` and write the results into ``out``, replacing it whole.

    ``out`` is written as one set (:class:`tuner.outputs.DirectoryOutput`): the gain files,
    ``summary.md``, the PNGs and ``recommended.txt`` go into a directory beside it, which takes its
    place once complete, so an interrupted or failed job leaves ``out`` as it was. Refuses
    (InputError) before any work if ``out`` holds a previous set and ``force`` is not set, or holds
    anything `tune design` does not write.
    Roll reuses the pitch search when the rig's roll models and the spec's roll requirements equal
    pitch's (the paper's symmetry, §3.1); the roll design is still assessed on the roll scenarios.
    ``settling_target`` [s] and ``objective`` are the response-time knob (:mod:`tuner.design.knob`);
    ``front`` the number of designs of each family's front (:mod:`tuner.design.front`), written under
    ``front/`` with ``front.csv`` and ``front-<axis>.png``; the family's gain file is then its front's
    recommended point. Each axis's recommendation follows :data:`tuner.design.recommend.RULE`. ``effort`` scales
    the budget of every search (:func:`tuner.design.axis.design`; tests use less). ``jobs`` is
    the number of processes the searches run on (None: one per CPU; :mod:`tuner.design.parallel`, which also says when
    it falls back to one); the results are the same on any number. ``done`` is called with each design as it is
    finished (claimed), in the order they finish (`tune design`'s line per design when stdout is not a terminal).
    """
    started = time.perf_counter()
    target = DirectoryOutput(out, force=force, ours=is_design_output, command="tune design")
    symmetric = _symmetric(rig, spec)
    # one search per (axis, controller), in plan order; roll's entry reuses an earlier pitch search of its controller
    searches: list[tuple[str, str]] = []
    mirrored: set[str] = set()
    for axis, controller in plan:
        if axis == "roll" and symmetric and ("pitch", controller) in searches:
            mirrored.add(controller)
        else:
            searches.append((axis, controller))
    knob = dict(settling_target=settling_target, objective=objective, front=front, effort=effort)
    jobs = workers(jobs, len(searches) * (2 if front else 1))  # a front's two ends are searched at once
    say = progress or (lambda _msg: None)
    # on workers, a search's own progress messages stay there; this process says which search finished
    problem = Problem.build(rig, spec, [a for a, _ in plan])  # the scenario sets and boxes, built once for the job
    run: dict[str, Any] = dict(seed=seed, nominal_only=nominal_only, progress=progress if jobs == 1 else None,
                               problem=problem)  # fmt: skip
    order = sorted(range(len(searches)), key=lambda i: -_COST.get(searches[i][1], 1.0))  # the longest first
    found: dict[tuple[str, str], tuple[Design, Front | None]] = {}
    pngs: dict[str, Future[dict[str, bytes]]] = {}
    with pool(jobs) as submit:

        def finished(result: list[tuple[Design, Front | None]]) -> None:
            for d, f in result:
                found[(d.axis, d.controller)] = (d, f)
                if jobs > 1:
                    say(f"{d.axis} {d.controller}: done")
                if advance:
                    advance()
                if done:
                    done(d)
            for a in dict.fromkeys(a for a, _ in plan):  # an axis complete: its PNGs, while the other axes search
                if a not in pngs and all(e in found for e in plan if e[0] == a):
                    mine = [found[e] for e in plan if e[0] == a]
                    pngs[a] = submit(_axis_pngs, a, mine, spec.requirements(a), rig.name, rig.sample_time)

        calls = [(rig, spec, *searches[i], searches[i][0] == "pitch" and searches[i][1] in mirrored, run, knob) for i in order]
        if jobs == 1:
            for c in calls:
                finished(_tuned(*c, submit))
        else:
            threads = ThreadPoolExecutor(len(calls))  # each waits on its search's futures in the pool
            try:
                for future in as_completed([threads.submit(_tuned, *c, submit) for c in calls]):
                    finished(future.result())
            finally:  # not waiting for the threads on an error or Ctrl-C: the pool ends their workers (parallel.pool)
                threads.shutdown(wait=False, cancel_futures=True)
        images = {name: data for f in pngs.values() for name, data in f.result().items()}
    designs = [found[entry][0] for entry in plan]
    fronts = [f for entry in plan if (f := found[entry][1]) is not None]
    axes = list(dict.fromkeys(d.axis for d in designs))
    recommendations = {a: _recommendation(a, designs, fronts, spec.requirements(a)) for a in axes}
    recommended = {a: r.chosen for a, r in recommendations.items()}
    with target.staged() as stage:
        for d in designs:
            write_gain_file(stage / f"{d.axis}-{d.controller}.json", gain_file_of(d, rig, spec, nominal_only, problem))
        for f in fronts:
            for d in f.points:
                write_gain_file(stage / front_file(d), gain_file_of(d, rig, spec, nominal_only, problem))
        if fronts:
            (stage / "front.csv").write_text(front_csv(fronts))
        for png, data in images.items():
            (stage / png).write_bytes(data)
        summary = _summary(designs, recommendations, rig, spec, nominal_only, time.perf_counter() - started, fronts)
        (stage / "summary.md").write_text(summary)
        # names, not paths: the list is read relative to its own directory, wherever that is copied
        (stage / RECOMMENDED).write_text("".join(f"{d.axis}-{d.controller}.json\n" for d in recommended.values()))
    gain_files = [out / f"{d.axis}-{d.controller}.json" for d in designs]
    plots = [out / name for a in recommended for name in (f"{a}.png", f"{a}-loop.png", f"{a}-disturbance.png") if name in images]
    return DesignJob(
        designs, gain_files, out / "summary.md", plots, recommended, time.perf_counter() - started, recommendations, fronts
    )


def _disk_note(designs: Sequence[Design], fronts: Sequence[Front]) -> str:
    """A sentence if any design's disk margin is not computed (NaN): then its floor was not applied to it."""
    judged = [*designs, *(p for f in fronts for p in f.points)]
    if not any(math.isnan(disk_margin(d)) for d in judged):
        return ""
    return " The disk margin is not computed for every design here (NaN): its floor is not applied where it is missing."


def _two_disk_margins(spec: Spec, axes: Sequence[str]) -> str:
    """Why two disk-margin numbers appear: the spec's requirement (pass or fail) and the rule's floor (which to recommend)."""
    required = sorted({spec.requirements(a).disk_margin for a in axes})
    stated = " and ".join(f"{v:g}" for v in required) if any(v > 0 for v in required) else "none"
    return (
        f"Two disk-margin numbers appear in this summary and they are not the same kind of thing. The spec's "
        f"`disk_margin` requirement ({stated}; the `required` row above) decides pass or fail: a design below it on "
        f"any scenario fails the spec, like a missed settling time. The rule's floor ({DISK_MARGIN_FLOOR:g}) is not "
        f"a requirement: it only decides which passing design is recommended, the fastest one that also keeps "
        f"{DISK_MARGIN_FLOOR:g}, the textbook nominal target (about ±4.4 dB and ±28 deg at once); a design between "
        f"the two passes the spec but is not the rule's first choice; if no passing design keeps every floor, the rule "
        f"gives them up in the order it states, the disk margin's last, and says which one its choice misses."
    )


def _caps_lines(spec: Spec, axes: Sequence[str]) -> list[str]:
    """The rule's caps on the axes whose spec states no overshoot or peak |u| limit, as a paragraph (empty if none)."""
    caps = []
    for a in axes:
        req = spec.requirements(a)
        if math.isinf(req.overshoot):
            caps.append(f"{a} overshoot <= {req.overshoot_cap:g} % (`overshoot_cap`)")
        if math.isinf(req.u_max):
            caps.append(f"{a} peak |u| <= {req.peak_u_cap:g} PWM (`peak_u_cap`)")
    if not caps:
        return []
    return [f"The spec states no limit here, so the rule applies its caps (set them per axis in the spec file): "
            f"{'; '.join(caps)}. A cap is not a requirement (a design above it still passes), but the searches aim "
            "below it and the rule passes over a design above it while another is within.", ""]  # fmt: skip


def _goal_lines(designs: Sequence[Design]) -> list[str]:
    """The ``--settling``/``--objective`` outcome of each design that was asked one, as a section (empty if none)."""
    asked = [d for d in designs if d.goal and "front_index" not in d.goal]
    if not asked:
        return []
    out = ["## Response-time goal", ""]
    for d in asked:
        g = d.goal or {}
        what = f"worst-case settling <= {g['settling_target']:.3g} s" if "settling_target" in g else ""
        if "objective" in g:
            what = f"--objective {g['objective']}" + (f" ({what})" if what else "")
        text = (f"met ({g['note']})" if "note" in g else "met") if g.get("met") else (
            f"**not met**: {g.get('note', 'the design fails the spec')}")  # fmt: skip
        out.append(f"- `{d.axis}-{d.controller}.json`, {what}: {text} (worst-case settling {settling(d):.3f} s).")
    return [*out, ""]


def _front_lines(fronts: Sequence[Front]) -> list[str]:
    """What each front holds (front.csv, front-<axis>.png), as a section (empty without --front)."""
    if not fronts:
        return []
    out = ["## Fronts (front.csv, front-<axis>.png, front/<axis>-<family>/NN.json)", "",
           "Each family's designs from the fastest passing to the most robust, with the dominated and failing ones "
           "dropped, so that along a front a faster design is never more robust; each point judged, as every gain file "
           "is, beyond its scenarios too (interior plants, command noise).", ""]  # fmt: skip
    out += [f"- {f.note()}." for f in fronts]
    return [*out, ""]


_COST = {"robust-ff": 5.0, "mpc": 4.0, "2dof": 1.5, "pid": 1.3, "lqr-ff": 1.1, "lqr": 1.0, "pi": 0.7}
"""Relative wall time of each family's search (docs/benchmarks.md), to hand the longest out first to the workers."""


def _tuned(
    rig: Rig, spec: Spec, axis: str, controller: str, mirrored: bool, run: dict[str, Any], knob: dict[str, Any],
    submit: Submit,
) -> list[tuple[Design, Front | None]]:  # fmt: skip
    """One search of a job's plan, claimed: [(design, its front or None)], and roll's reuse of it with ``mirrored``.

    The searches and claims go through ``submit`` (:mod:`tuner.design.parallel`); this waits for them.
    """
    if knob["front"]:
        # the points are claimed in trace_front, before the front is filtered (interior plants, command noise)
        traced = trace_front(rig, spec, axis, controller, knob["front"], effort=knob["effort"], submit=submit, **run)
        out: list[tuple[Design, Front | None]] = [(recommend(traced.points, spec.requirements(axis)).chosen, traced)]
        if mirrored:
            claims = [submit(_mirrored, p, rig, spec, run["problem"]) for p in traced.points]
            points = [c.result() for c in claims]
            roll = recommend(points, spec.requirements("roll")).chosen
            out.append((roll, dataclasses.replace(traced, axis="roll", points=points, wall_time=0.0)))
        return out
    d = submit(searched, rig, spec, axis, controller, run, knob).result()
    return [(d, None), (submit(_mirrored, d, rig, spec, run["problem"]).result(), None)] if mirrored else [(d, None)]


def searched(rig: Rig, spec: Spec, axis: str, controller: str, run: dict[str, Any], knob: dict[str, Any]) -> Design:
    """One design of the plan, claimed beyond its scenarios (interior plants and command noise).

    With ``--settling``/``--objective`` the knob's search runs beside the default one (the design `tune design` without
    the option writes, the same for the same seed), and the design written is the one that keeps the knob's promise
    over both (:func:`tuner.design.promise.kept`): ``fast`` is never slower than the default, and a failing design is
    written only if neither passes.
    """
    default = default_design(rig, spec, axis, controller, effort=knob["effort"], **run)
    if knob["settling_target"] is None and knob["objective"] is None:
        return default
    asked = claimed(design_to(rig, spec, axis, controller, settling_target=knob["settling_target"],
                              objective=knob["objective"], effort=knob["effort"], **run), rig, spec, run["problem"])  # fmt: skip
    return kept(asked, [asked, default], promised(asked.goal or {}))


def _mirrored(pitch: Design, rig: Rig, spec: Spec, problem: Problem) -> Design:
    """The pitch design (claimed) reused on roll, judged on roll's scenarios and claimed there.

    Where roll's scenarios, box and uncertainty set are pitch's plant for plant (:meth:`Problem.same_plants`: the paper
    rig, whose roll model is pitch's), judging the law again on them would repeat pitch's judgement number for number,
    so pitch's claimed verdict is roll's, said in the design's method; otherwise it is judged and claimed afresh.
    """
    if problem.same_plants("roll", "pitch") and spec.requirements("roll") == spec.requirements("pitch"):
        return _mirror(pitch, rig, spec, problem, judged=False)
    return claimed(_mirror(pitch, rig, spec, problem), rig, spec, problem)


def _recommendation(axis: str, designs: Sequence[Design], fronts: Sequence[Front], req: Requirements) -> Recommendation:
    """The axis's recommendation among its fronts' points (with ``--front``), else among its designs."""
    points = [p for f in fronts if f.axis == axis for p in f.points]
    return recommend(points if fronts else [d for d in designs if d.axis == axis], req)


def _axis_pngs(
    axis: str, results: list[tuple[Design, Front | None]], req: Requirements, rig_name: str, sample_time: float
) -> dict[str, bytes]:
    """The PNGs of one axis, as {file name: bytes}: ``<axis>.png`` (steps), ``<axis>-loop.png`` (Bode and Nyquist of the
    worst scenario), ``<axis>-disturbance.png`` (the torque step, when the spec asks for one) and, with fronts,
    ``front-<axis>.png``; the recommended design marked on each."""
    from tuner.design.loop_plot import plot_loops
    from tuner.design.push_plot import plot_pushes

    designs = [d for d, _ in results]
    fronts = [f for _, f in results if f is not None]
    chosen = _recommendation(axis, designs, fronts, req).chosen
    mark = chosen.controller if any(d is chosen for d in designs) else None  # a front point of another family: none
    with tempfile.TemporaryDirectory() as tmp:
        paths = [
            plot_axis(designs, req, Path(tmp) / f"{axis}.png", rig_name, recommended=mark),
            plot_loops(designs, req, Path(tmp) / f"{axis}-loop.png", rig_name, sample_time, recommended=mark),
        ]
        pushed = plot_pushes(designs, req, Path(tmp) / f"{axis}-disturbance.png", rig_name, sample_time, recommended=mark)
        if pushed is not None:
            paths.append(pushed)
        if fronts:
            from tuner.design.front_plot import plot_fronts

            paths.append(plot_fronts(fronts, chosen, req, Path(tmp) / f"front-{axis}.png", rig_name))
        return {p.name: p.read_bytes() for p in paths}


def _symmetric(rig: Rig, spec: Spec) -> bool:
    return rig.models["roll"] == rig.models["pitch"] and spec.axes.get("roll") == spec.axes.get("pitch")


def _mirror(pitch: Design, rig: Rig, spec: Spec, problem: Problem, *, judged: bool = True) -> Design:
    """The pitch design as roll's, judged on roll's scenarios (``judged``), or keeping pitch's verdict (``judged=False``:
    only where roll's plants are pitch's, :func:`_mirrored`)."""
    from tuner.judge.assess import assess_on

    cases = problem.scenarios("roll")[: len(pitch.cases)]
    method = (
        f"the pitch design, reused: the rig's roll models and the roll requirements equal pitch's (paper §3.1). {pitch.method}"
    )
    if judged:
        assessment = assess_on(pitch.servo, cases, spec.requirements("roll"), rig.sample_time, trajectories=True, rig=rig)
    else:  # pitch's cases as roll's: its vertices are roll's, and any interior plant its search added lies in roll's box
        cases = [dataclasses.replace(c, axis="roll") for c in pitch.cases]
        assessment = pitch.assessment
        method = ("the pitch design, reused: the rig's roll models and the roll requirements equal pitch's (paper §3.1), "
                  "and roll's scenarios, box and uncertainty set are pitch's plant for plant, so its verdict (every "
                  "scenario, the interior plants, the command noise) is pitch's, judged on those plants. "
                  + pitch.method)  # fmt: skip
    return dataclasses.replace(
        pitch, axis="roll", assessment=assessment, cases=cases, method=method, wall_time=0.0, reused_from="pitch"
    )


def gain_file_of(d: Design, rig: Rig, spec: Spec, nominal_only: bool, problem: Problem) -> GainFile:
    """The gain file of a claimed design (:func:`tuner.design.claim.claimed`), with its digest: what `tune design` writes;
    ``problem``: the job's (:class:`tuner.design.problem.Problem`), whose uncertainty set the claim was judged on."""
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
        "uncertainty_set": problem.uncertainty[d.axis],  # what predicted and pass were judged on, always
    }
    if d.goal:
        design_block["goal"] = d.goal  # the knob or front this design answers (tune design --settling/--objective/--front)
    if d.reused_from:
        design_block["reused_from"] = d.reused_from  # evaluations and stages are those of that axis's search
    extra = {
        "design": design_block,
        "rig": {"name": rig.name, "sha256": rig.sha256, "source": rig.source},
        "spec": spec.as_dict(),
        # every requirement it fails, not only the binding one (issue 23; [] for a passing design)
        "predicted": {**a.predicted(), "failing": [f.as_dict() for f in failures(a, spec.requirements(d.axis))]},
        "certificate": d.certificate,
        "version": VERSION,
    }
    # the digest binds the claim in `predicted` to the content it was judged on (gains, axis, loop, spec, rig)
    return GainFile(d.axis, d.controller, rig.sample_time, rig.u_max, d.gains, extra).with_digest()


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


def _gains_lines(designs: Sequence[Design], fronts: Sequence[Front]) -> list[str]:
    """summary.md's section with the gains of every design written, front points included (:func:`gains_text`)."""
    lines = ["## Gains", "", "What each gain file puts on the rig (its `gains` block; Q and R where the family uses them; "
             "a sequence longer than a few numbers by its length and peak).", "", "| design | gains |", "|---|---|"]  # fmt: skip
    for d in designs:
        lines.append(f"| `{d.axis}-{d.controller}.json` | {_md(gains_text(d.gains, d.parameters))} |")
    for f in fronts:
        for p in f.points:
            lines.append(f"| `{front_file(p)}` | {_md(gains_text(p.gains, p.parameters))} |")
    return [*lines, ""]


def _md(cell: str) -> str:
    return cell.replace("|", "\\|")


def _beyond_the_vertices(designs: Sequence[Design]) -> list[str]:
    """summary.md's lines on the claims beyond the scenario set: interior plants, the worst-case search, command noise."""
    lines = [
        "## Beyond the vertices: interior plants and sensor noise",
        "",
        "Each design is also judged on random plants inside the uncertainty box (seeded), searched for its worst plant "
        "inside the box (a failing one joins the scenario set and the design is re-tuned), and judged on the RMS command "
        "its IMU noise causes through the complementary filter (Eq. 1-2).",
        "",
        "The interior columns judge the step's five requirements only (rise, settling, overshoot, steady-state error, "
        "peak |u|): the worst margin inside is the smallest relative margin of those over the random plants and the "
        "worst plant the search found, while the spec margin of the tables above (on the vertices) also counts the "
        "stability margins and the push, so it can be far smaller.",
        "",
        "| design | interior plants | fail | worst step-response margin inside (5 step requirements) | plants added by the "
        "search | command noise PWM RMS (limit) |",
        "|---|---|---|---|---|---|",
    ]
    for d in designs:
        c = d.assessment.claims
        if not c:
            continue
        i, n = c["interior"], c["command_noise"]
        w = d.parameters.get("worst_case_search", {})
        added = str(w.get("plants_added", 0)) + (" (cap reached)" if w.get("cap_bound") else "") if w.get("run") else "not run"
        inside = min(i["margin"], w["worst_margin_inside"]) if w.get("run") else i["margin"]
        lines.append(f"| `{d.axis}-{d.controller}` | {i['plants']} (seed {i['seed']}) | {i['failures']} | {100 * inside:.1f} % "
                     f"| {added} | {n['worst']:.3g} ({n['limit']:g}) |")  # fmt: skip
    return lines


def _summary(
    designs: Sequence[Design], recommendations: dict[str, Recommendation], rig: Rig, spec: Spec, nominal_only: bool,
    wall: float, fronts: Sequence[Front] = (),
) -> str:  # fmt: skip
    rows = [Row(f"{d.axis}-{d.controller}.json", d.axis, d.controller, d.assessment, requirements=spec.requirements(d.axis))
            for d in designs]  # fmt: skip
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
        *(f"- {uncertainty_note(rig, spec, axis)}" for axis in recommendations),
        "",
        markdown_table(rows),
        "Stability margins of the sampled loop broken at the actuator input (the MPC: its unconstrained law; the "
        "2-DOF: its feedback), the worst of each over the set, and the response to the spec's step torque at the plant "
        "input (worst peak deviation, worst recovery into the band):",
        "",
        robustness_markdown(rows, {axis: spec.requirements(axis) for axis in {d.axis for d in designs}}),
        *_gains_lines(designs, fronts),
        *_goal_lines(designs),
        *_front_lines(fronts),
        "## Recommended",
        "",
        f"The rule (tuner.design.recommend): {RULE}.{_disk_note(designs, fronts)}",
        "",
        _two_disk_margins(spec, [*recommendations]),
        "",
        *_caps_lines(spec, [*recommendations]),
    ]
    for axis, r in recommendations.items():
        judged = [p for f in fronts if f.axis == axis for p in f.points] or [d for d in designs if d.axis == axis]
        lines += summary_lines(axis, r, judged, spec.requirements(axis), binding_note(r.chosen.assessment))
    lines += ["", *_beyond_the_vertices(designs)]
    lines += [
        "",
        "## Certificates (quadratic stability over the vertex polytope)",
        "",
        "The table above judges each scenario (vertex) one at a time. A certificate is a stronger, separate claim: one "
        "Lyapunov function proving stability for every plant in the hull of the vertices, even one that drifts while it "
        "runs. A design can pass every scenario without one.",
        "",
    ]
    lines += certificate_lines(designs)
    if rig.name == "paper":
        lines += ["", PAPER_TABLE_3]
    simulated = sum(d.simulations for d in designs if d.reused_from is None)
    lines += ["", f"Wall time {wall:.1f} s; {simulated:,} step responses simulated.", ""]
    return "\n".join(lines)
