"""A job's results as data: what its command wrote, read back by the library's own readers into one JSON file.

The worker writes ``results.json`` into the job's directory once the command has ended, so the API
serves data, not a file to parse in the browser: for a design, each gain file's verdict, binding
requirement, worst metrics, stability margins and gains, which file is recommended, and its nominal
step response (the library's judge, :func:`tuner.judge.assess.assess` on the nominal scenario, the
same trajectory ``<axis>.png`` draws); for a sweep, each design's yield and worst case as
``summary.json`` has them. Nothing here judges anything afresh: the verdicts are those the command
wrote; only the step response is simulated, by the same evaluator that judged it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

__all__ = ["RESULTS", "STEP_POINTS", "design_results", "summarise", "sweep_results"]

RESULTS = "results.json"
"""The file the worker writes beside the job's ``out/``."""
STEP_POINTS = 400
"""Most samples of a step response kept for the page's overlay (the 100 Hz trajectory is thinned to this)."""


def summarise(job_dir: Path, argv: list[str]) -> dict[str, Any]:
    """The results of the job in ``job_dir`` (its ``out/`` as the command wrote it, argv as it ran)."""
    out = job_dir / "out"
    command = argv[0]
    if command == "design":
        return design_results(out, _rig_and_spec(job_dir / "inputs", argv))
    if command == "sweep":
        return sweep_results(out)
    return {}


def _rig_and_spec(inputs: Path, argv: list[str]) -> tuple[Any, Any]:
    """The rig and spec the job ran on, loaded by the CLI's readers from its command line."""
    from plant.rig import load_rig
    from tuner.judge.spec import load_spec

    def value(option: str) -> str | None:
        head = argv[: argv.index("--")] if "--" in argv else argv
        return head[head.index(option) + 1] if option in head else None

    rig, spec = value("--rig"), value("--spec")
    rig_arg: str | Path = "paper" if rig is None else (inputs / rig if (inputs / rig).is_file() else rig)
    return load_rig(rig_arg), load_spec(None if spec is None else inputs / spec)


def design_results(out: Path, rig_and_spec: tuple[Any, Any]) -> dict[str, Any]:
    """Per gain file of a design's ``out``: verdict, binding requirement, worst metrics, margins, gains, step response."""
    from tuner.design.job import RECOMMENDED
    from tuner.gainfile import load_gain_file

    rig, spec = rig_and_spec
    listed = out / RECOMMENDED
    recommended = [ln.strip() for ln in listed.read_text().splitlines() if ln.strip()] if listed.is_file() else []
    designs = []
    for path in sorted(out.glob("*.json")):
        gf = load_gain_file(path)
        predicted = gf.extra.get("predicted", {})
        binding = predicted.get("binding", {})
        designs.append({
            "file": path.name, "axis": gf.axis, "controller": gf.controller, "pass": gf.passed,
            "recommended": path.name in recommended, "margin": predicted.get("margin"),
            "binding": binding.get("requirement"), "binding_scenario": binding.get("scenario"),
            "nominal": predicted.get("nominal"), "worst": predicted.get("worst"), "scenarios": predicted.get("scenarios"),
            "margins": predicted.get("margins"), "gains": gf.gains, "step": _step(gf, rig, spec),
        })  # fmt: skip
    finite: dict[str, Any] = _finite({"kind": "design", "designs": designs, "recommended": recommended})
    return finite


def _step(gf: Any, rig: Any, spec: Any) -> dict[str, Any]:
    """The nominal step response of a gain file (output in deg or deg/s, u in PWM), thinned to :data:`STEP_POINTS`."""
    from tuner.judge.assess import assess

    a = assess(gf.servo(), rig, gf.axis, spec, nominal_only=True, trajectories=True)
    ev = a.evaluation
    assert ev.y is not None and ev.u is not None  # asked for with trajectories=True
    t, y, u = ev.t, ev.y[0][0], ev.u[0][0]
    every = max(1, math.ceil(len(t) / STEP_POINTS))
    req = spec.requirements(gf.axis)
    return {
        "t": [round(float(v), 4) for v in t[::every]], "y": [round(math.degrees(float(v)), 5) for v in y[::every]],
        "u": [round(float(v), 4) for v in u[::every]], "reference": math.degrees(req.step),
        "unit": "deg/s" if gf.axis == "yaw" else "deg",
    }  # fmt: skip


def sweep_results(out: Path) -> dict[str, Any]:
    """A sweep's ``summary.json`` (as `tune sweep` wrote it): per design its yield, worst case and binding requirement."""
    summary = out / "summary.json"
    if not summary.is_file():
        return {}
    raw = json.loads(summary.read_text())
    designs = [{
        "file": d.get("file"), "yield": d.get("yield"), "pass": d.get("pass"), "worst": d.get("worst"),
        "axis": d.get("axis"), "controller": d.get("controller"), "failures_by_binding": d.get("failures_by_binding"),
        "yield_per_requirement": d.get("yield_per_requirement"),
    } for d in raw.get("designs", [])]  # fmt: skip
    finite: dict[str, Any] = _finite({"kind": "sweep", "samples": raw.get("samples"), "threshold": raw.get("threshold"),
                                      "designs": designs})  # fmt: skip
    return finite


def _finite(value: Any) -> Any:
    """JSON has no inf or nan: a settling time that never settles is written as the string ``"inf"``."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
