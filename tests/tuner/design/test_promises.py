"""The promises of a design run, tested as properties across runs of one seed (issue 19; STYLE.md, "Promises tested as
properties"): for every family the fast design settles no later than the default one, a knob never writes a failing
design where the run judged a passing one, the recommended design is dominated by no design the seed judged (front
points included), and a design written as passing passes when re-judged from its file by python-control alone.

Three runs of the same seed on a small uncertainty set (the identified model's vertices) with the paper's requirements,
robustness included, at a tenth of the search budget: the default, ``--objective fast`` and ``--front 3``; built once
for the module.
"""

from __future__ import annotations

import json
import math

import pytest

from plant.rig import load_rig
from support import REPO, recheck
from tuner.design.job import DesignJob, run_design_job
from tuner.design.promise import dominates
from tuner.design.recommend import DISK_MARGIN_FLOOR, disk_margin, settling
from tuner.design.tuned import Design
from tuner.gains_text import gains_text
from tuner.judge.spec import Spec, spec_from_text

SMALL = (REPO / "tuner" / "specs" / "paper.toml").read_text().split("[robustness]")[0] + """
[robustness]
models = ["identified"]
gain = 0.2
damping = 0.2
stiffness = 0.2
pole = 0.2
actuator_tau = [0.1, 0.15]
delay = [1]
nominal = true
"""
"""The paper's spec, every requirement kept, on the identified model's vertices (17 pitch, 9 yaw scenarios)."""

PLAN = [("pitch", c) for c in ("pid", "lqr", "lqr-ff", "2dof", "mpc")] + [("yaw", "pi")]
"""Every family: the PID, the Riccati pair, the model-following 2-DOF, the constrained MPC (pitch) and the PI (yaw)."""

EFFORT = 0.1
SEED = 3


@pytest.fixture(scope="module")
def spec() -> Spec:
    return spec_from_text(SMALL, "small.toml")


@pytest.fixture(scope="module")
def runs(spec: Spec, tmp_path_factory: pytest.TempPathFactory) -> dict[str, DesignJob]:
    rig = load_rig()
    root = tmp_path_factory.mktemp("promises")
    return {
        "default": run_design_job(rig, spec, PLAN, root / "default", seed=SEED, effort=EFFORT),
        "fast": run_design_job(rig, spec, PLAN, root / "fast", seed=SEED, effort=EFFORT, objective="fast"),
        "front": run_design_job(rig, spec, PLAN, root / "front", seed=SEED, effort=EFFORT, front=3),
    }


def _judged(runs: dict[str, DesignJob], axis: str) -> list[Design]:
    """Every design the seed judged on ``axis``: each run's designs and every front point."""
    out = [d for job in runs.values() for d in job.designs if d.axis == axis]
    return out + [p for f in runs["front"].fronts if f.axis == axis for p in f.points]


def test_for_every_family_the_fast_design_settles_no_later_than_the_default_one(runs: dict[str, DesignJob]) -> None:
    default = {(d.axis, d.controller): d for d in runs["default"].designs}
    for fast in runs["fast"].designs:
        d = default[(fast.axis, fast.controller)]
        assert settling(fast) <= settling(d), (fast.controller, settling(fast), settling(d), (fast.goal or {}).get("note"))


def test_a_knob_never_writes_a_failing_design_where_the_run_judged_a_passing_one(runs: dict[str, DesignJob]) -> None:
    default = {(d.axis, d.controller): d for d in runs["default"].designs}
    for fast in runs["fast"].designs:
        if default[(fast.axis, fast.controller)].assessment.passed:
            assert fast.assessment.passed, (fast.controller, (fast.goal or {}).get("note"))
            assert (fast.goal or {}).get("met") is True


def test_the_recommended_design_is_dominated_by_no_design_the_seed_judged(runs: dict[str, DesignJob]) -> None:
    for job in runs.values():
        for axis, chosen in job.recommended.items():
            better = [d for d in _judged(runs, axis) if dominates(d, chosen)]
            assert not better, (axis, chosen.controller, [(d.controller, settling(d), d.assessment.margin) for d in better])


def test_the_rule_keeps_its_disk_floor_while_a_passing_design_keeps_it(runs: dict[str, DesignJob]) -> None:
    for job in runs.values():
        for axis, chosen in job.recommended.items():
            mine = [d for d in job.designs if d.axis == axis] if not job.fronts else [
                p for f in job.fronts if f.axis == axis for p in f.points]  # fmt: skip
            if any(d.assessment.passed and disk_margin(d) >= DISK_MARGIN_FLOOR for d in mine):
                assert chosen.assessment.passed and disk_margin(chosen) >= DISK_MARGIN_FLOOR, (axis, chosen.controller)


def test_yaw_keeps_the_rules_overshoot_cap_where_the_spec_sets_no_limit(runs: dict[str, DesignJob], spec: Spec) -> None:
    req = spec.requirements("yaw")
    assert math.isinf(req.overshoot) and req.overshoot_cap == 20.0
    for job in runs.values():
        chosen = job.recommended["yaw"]
        assert chosen.assessment.worst["overshoot"] <= req.overshoot_cap or not job.recommendations["yaw"].eligible
        assert "yaw overshoot <= 20 % (`overshoot_cap`)" in job.summary.read_text()


def test_a_design_written_as_passing_passes_when_rejudged_from_its_file(runs: dict[str, DesignJob]) -> None:
    files = [p for job in runs.values() for p in job.summary.parent.rglob("*.json")]
    passing = [p for p in files if json.loads(p.read_text())["predicted"]["pass"]]
    assert len(passing) >= len(PLAN)  # the default run's designs at least
    for path in passing:
        assert recheck(path) > 0  # python-control's loop and step_info on every scenario the file names


def test_summary_shows_every_designs_gains_as_its_file_holds_them(runs: dict[str, DesignJob]) -> None:
    for job in runs.values():
        out = job.summary.parent
        summary = out.joinpath("summary.md").read_text()
        for path in out.rglob("*.json"):
            doc = json.loads(path.read_text())
            row = next(ln for ln in summary.splitlines() if ln.startswith(f"| `{path.relative_to(out).as_posix()}` |"))
            for key, value in doc["gains"].items():
                if isinstance(value, float):
                    assert f"{key} {value:.4g}" in row, (path.name, key)
            for key in ("Q", "R"):
                if key in doc["design"]:
                    assert f"{key} [" in row


def test_gains_text_shows_a_long_sequence_by_its_length_and_peak_and_leaves_the_model_out() -> None:
    ff = [0.5 * k for k in range(61)] + [-40.0]
    text = gains_text({"horizon": 20, "q_y": 1e4, "feedforward": ff, "model": {"phi": [[1.0]]}, "units": "PWM"})
    assert text == "horizon 20, q_y 1e+04, feedforward 62 samples, peak 40"
    assert gains_text({"kp": 18.0, "ki": 50.0, "kd": 7.9, "tf": 0.02}) == "kp 18, ki 50, kd 7.9, tf 0.02"


def test_gains_text_gives_the_feedforward_tables_peak_its_unit_from_the_files_units_text() -> None:
    """The robust-ff file of `tune design` (tests/data/): its table's peak in PWM/rad, as its gains.units states."""
    gains = json.loads((REPO / "tests" / "data" / "pitch-robust-ff.json").read_text())["gains"]
    peak = max(abs(v) for v in gains["feedforward"])
    text = gains_text(gains)
    assert f"feedforward {len(gains['feedforward'])} samples, peak {peak:.4g} PWM/rad," in text
    assert "q_y 1e+04" in text and "PWM^2" not in text  # scalars as before, the units text itself left out
