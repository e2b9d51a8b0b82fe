"""Speed against robustness (issue 11): the --settling knob, the front per family, the recommendation rule, bad input."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.mpc import MpcGains
from support import REPO, ROBUSTNESS_KEYS, SMALL_SET, mpc_step_response, run_tune, step_only_spec
from tuner.design.job import is_design_output, run_design_job
from tuner.design.knob import design_to, settling_bound
from tuner.design.recommend import DISK_MARGIN_FLOOR, SPEC_MARGIN_FLOOR
from tuner.gainfile import load_gain_file
from tuner.judge.reference import step_response
from tuner.judge.spec import load_spec, spec_from_text
from tuner.outputs import DirectoryOutput

NARROW = (
    "\n".join(
        # each robustness requirement off (a floor of 0, a limit of inf), not left out: that inherits it (issue 23)
        (f"{k} = {'inf' if k in ('disturbance_peak_deg', 'disturbance_recovery') else 0.0}" if k in ROBUSTNESS_KEYS else ln)
        for ln in (REPO / "tuner" / "specs" / "paper.toml").read_text().split("[robustness]")[0].splitlines()
        for k in (ln.split("=")[0].strip(),)
    )
    + SMALL_SET
)
"""The paper's step requirements on a small set (the identified model's 8 vertices and nominal): a front in seconds.

Without the stability-margin and disturbance requirements, so that each point's spec margin is the step's, which
the tests rebuild from control.step_info; the knob and the front are what is tested here (the searches see the margin
floors when a spec asks for them: tests/tuner/design/test_margin_goal.py)."""


def test_the_minimum_time_bound_is_the_full_thrust_step_of_python_controls_sampled_plant() -> None:
    # Hand-derived: from rest, y[k] <= u_max * sum |h|; the nominal pitch impulse response is positive until the first
    # peak, so the bound is the time the full-thrust (+50 PWM) step response first reaches 95 % of the 10 deg step.
    rig, spec = load_rig(), load_spec()
    req = spec.requirements("pitch")
    nominal = scenarios(rig, "pitch", spec.robustness)[0]
    assert nominal.delay == 1 and nominal.actuator.tau == 0.1
    plant = ct.tf([nominal.actuator.gain], [nominal.actuator.tau, 1.0]) * ct.tf(list(nominal.plant.num), list(nominal.plant.den))
    loop = ct.c2d(plant, rig.sample_time, "zoh") * ct.tf([1.0], [1.0, 0.0], rig.sample_time)  # one sample of delay
    t = np.arange(0, 1.0, rig.sample_time)
    y = ct.step_response(rig.u_max * loop, t).outputs
    level = 0.95 * req.step
    k = int(np.argmax(y >= level))
    expected = t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * rig.sample_time
    assert np.all(np.diff(y[: k + 1]) >= 0)  # the impulse response is positive up to there: full thrust is bang-bang
    assert settling_bound(rig, spec, "pitch") == pytest.approx(expected, rel=1e-9)
    assert 0.05 < expected < 0.3  # a fraction of the paper's 1 s LQR-FF settling


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--settling", "0"], "--settling = 0.0: expected a worst-case settling time in s, > 0"),
        (["--settling", "-1"], "--settling = -1.0: expected a worst-case settling time in s, > 0"),
        (["--settling", "0.05"], "--settling = 0.05: expected a worst-case settling time of at least 0."),
        (["--front", "0"], "--front = 0: expected a number of designs per front from 2 to 50"),
        (["--front", "1000"], "--front = 1000: expected a number of designs per front from 2 to 50"),
        (["--objective", "quick"], "--objective = 'quick': expected robust, balanced or fast"),
        (["--settling", "1", "--front", "3"], "--front = 3: expected one of --settling, --objective, --front"),
        (["--jobs", "0"], "--jobs = 0: expected a number of processes >= 1"),
    ],
)
def test_bad_knob_and_front_options_are_one_line_and_exit_2(args: list[str], says: str, tmp_path: Path) -> None:
    done = run_tune("design", "--axis", "pitch", "--controller", "lqr", "--out", str(tmp_path / "g"), *args)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"tune: error: option: {says}"), done.stderr
    assert not (tmp_path / "g").exists()


@pytest.fixture(scope="module")
def narrow_front(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("front") / "gains"
    spec = spec_from_text(NARROW, "narrow.toml")
    plan = [("pitch", c) for c in FAMILIES] + [("roll", "lqr")]
    run_design_job(load_rig(), spec, plan, out, front=3, effort=EFFORT)
    return out


EFFORT = 0.25
"""A quarter of the search budget: the narrow set's fronts are about facts (monotone, the rule), not the best gains."""

FAMILIES = ("pid", "lqr", "2dof", "mpc")
"""The families whose fronts the narrow job traces: the Riccati, PID, model-following and constrained-MPC searches."""


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "front.csv").open() as f:
        return list(csv.DictReader(f))


def test_every_family_front_is_monotone_faster_never_more_robust(narrow_front: Path) -> None:
    rows = _rows(narrow_front)
    assert {r["family"] for r in rows} == set(FAMILIES) and {r["axis"] for r in rows} == {"pitch", "roll"}
    for axis, family in [("pitch", f) for f in FAMILIES] + [("roll", "lqr")]:
        mine = sorted((r for r in rows if (r["axis"], r["family"]) == (axis, family)), key=lambda r: int(r["index"]))
        settle = [float(r["worst_settling_s"]) for r in mine]
        margin = [float(r["spec_margin"]) for r in mine]
        assert all(a < b for a, b in itertools.pairwise(settle)), (family, settle)
        assert all(a < b for a, b in itertools.pairwise(margin)), (family, margin)
        for r in mine:  # each point is a gain file that claims what the csv says, and passes on python-control's loop
            doc = json.loads((narrow_front / r["file"]).read_text())
            assert doc["predicted"]["pass"] is True
            assert doc["predicted"]["worst"]["settling_time"] == pytest.approx(float(r["worst_settling_s"]), rel=1e-5)
            disk = doc["predicted"]["margins"]["worst"]["disk_margin"]["value"]
            assert float(r["disk_margin"]) == pytest.approx(disk, rel=1e-5)
            assert float(r["command_noise_pwm"]) == pytest.approx(doc["predicted"]["command_noise"]["worst"], rel=1e-5)
    for axis in ("pitch", "roll"):
        assert (narrow_front / f"front-{axis}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    roll = json.loads((narrow_front / "front/roll-lqr/01.json").read_text())
    assert (
        roll["design"]["reused_from"] == "pitch"
        and roll["gains"] == json.loads((narrow_front / "front/pitch-lqr/01.json").read_text())["gains"]
    )


def test_the_worst_settling_and_spec_margin_of_front_points_are_python_controls(narrow_front: Path) -> None:
    # Each point's worst settling and spec margin, rebuilt from control.step_info on python-control's sampled loop of
    # every scenario: the smallest (limit - value) / limit over rise, settling, overshoot, steady-state error, peak |u|.
    rig, spec = load_rig(), spec_from_text(NARROW, "narrow.toml")
    req = spec.requirements("pitch")
    cases = scenarios(rig, "pitch", spec.robustness)
    for r in (r for r in _rows(narrow_front) if r["axis"] == "pitch"):
        law = load_gain_file(narrow_front / r["file"]).servo()
        worst, margin = 0.0, math.inf
        for sc in cases:
            if isinstance(law, MpcGains):  # the constrained law on OSQP, the plant as python-control discretises it
                t, y, u = mpc_step_response(law, sc, rig.sample_time, req.step, req.horizon)
            else:
                t, y, u = step_response(law, sc, rig.sample_time, req.step, req.horizon)
            info = ct.step_info(y, t, yfinal=req.step, SettlingTimeThreshold=req.settling_band, RiseTimeLimits=(0.1, 0.9))
            sse = abs(req.step - y[t[-1] - t <= 0.5].mean()) / req.step * 100
            worst = max(worst, info["SettlingTime"])
            margin = min(
                margin,
                (req.rise_time - info["RiseTime"]) / req.rise_time,
                (req.settling_time - info["SettlingTime"]) / req.settling_time,
                (req.overshoot - info["Overshoot"]) / req.overshoot,
                (req.steady_state_error - sse) / req.steady_state_error,
                (req.u_max - float(np.max(np.abs(u)))) / req.u_max,
            )
        assert worst == pytest.approx(float(r["worst_settling_s"]), abs=rig.sample_time + 1e-9), r["file"]
        # the spec margin also covers what the gain file claims beyond the vertices (interior plants, command noise)
        predicted = json.loads((narrow_front / r["file"]).read_text())["predicted"]
        margin = min(margin, predicted["interior"]["margin"], predicted["command_noise"]["margin"])
        # step_info's times are sample-resolved: one sample of the 1.5 s rise limit is 0.7 % of margin
        assert margin == pytest.approx(float(r["spec_margin"]), abs=rig.sample_time / req.rise_time + 1e-6), r["file"]


def test_the_recommended_point_is_on_the_front_and_follows_the_rule(narrow_front: Path) -> None:
    rows = [r for r in _rows(narrow_front) if r["axis"] == "pitch"]
    name = next(n for n in (narrow_front / "recommended.txt").read_text().split() if n.startswith("pitch-"))
    chosen = json.loads((narrow_front / name).read_text())
    on_front = [r for r in rows if json.loads((narrow_front / r["file"]).read_text())["gains"] == chosen["gains"]]
    assert len(on_front) == 1 and on_front[0]["family"] == chosen["controller"]
    # the rule, from the csv: the fastest (passing) point above the floors; below them, the floors given up in the
    # rule's order, the spec margin's first and the disk margin's last (pitch states its limits: no caps apply)
    for spec_floor, disk_floor in ((SPEC_MARGIN_FLOOR, DISK_MARGIN_FLOOR), (-math.inf, DISK_MARGIN_FLOOR), (-math.inf, 0.0)):
        eligible = [r for r in rows if float(r["spec_margin"]) >= spec_floor and float(r["disk_margin"]) >= disk_floor]
        if eligible:
            expect = min(eligible, key=lambda r: (float(r["worst_settling_s"]), -float(r["spec_margin"])))
            break
    assert on_front[0]["file"] == expect["file"]
    summary = (narrow_front / "summary.md").read_text()
    assert "## Recommended" in summary and "Runner-up" in summary and "lost:" in summary
    assert "## Fronts" in summary and "disk margin is not computed" not in summary  # every design's is (tuner.judge.margins)


def test_settling_0_9_on_lqr_ff_passes_or_says_plainly_it_cannot(tmp_path: Path) -> None:
    # Issue 11's acceptance, on the paper rig and its whole set.
    out = tmp_path / "g"
    step_only = step_only_spec(tmp_path)  # the step's requirements: the knob, on the figures issue 11 quoted for it
    done = run_tune(
        "design", "--axis", "pitch", "--controller", "lqr-ff", "--settling", "0.9", "--spec", str(step_only), "--out", str(out)
    )
    assert done.returncode in (0, 1), done.stderr
    doc = json.loads((out / "pitch-lqr-ff.json").read_text())
    rig, spec = load_rig(), load_spec()
    req = spec.requirements("pitch")
    spec = load_spec(step_only)
    law = load_gain_file(out / "pitch-lqr-ff.json").servo()
    measured = []
    for sc in scenarios(rig, "pitch", spec.robustness):
        t, y, _ = step_response(law, sc, rig.sample_time, req.step, req.horizon)
        measured.append(ct.step_info(y, t, yfinal=req.step, SettlingTimeThreshold=req.settling_band)["SettlingTime"])
    worst = max(measured)
    goal = doc["design"]["goal"]
    assert goal["settling_target"] == 0.9 and doc["predicted"]["pass"] is True
    if goal["met"]:
        assert done.returncode == 0 and worst <= 0.9 + rig.sample_time
    else:
        assert done.returncode == 1
        said = "cannot meet worst-case settling <= 0.9 s with every requirement on every scenario: the fastest passing lqr-ff"
        assert said in done.stdout.replace("\n", " ")
        fastest = float(goal["note"].split("settles in ")[1].split(" s")[0])
        assert fastest > 0.9 and worst == pytest.approx(fastest, abs=rig.sample_time + 1e-3)


def test_balanced_lies_between_fast_and_robust_and_a_met_target_is_met_on_python_controls_loop() -> None:
    # yaw LQR on the narrow set: a first-order rate loop, five scenarios, a small budget
    rig, spec = load_rig(), spec_from_text(NARROW, "narrow.toml")
    req = spec.requirements("yaw")
    fast, robust, balanced = (
        design_to(rig, spec, "yaw", "lqr", objective=o, effort=EFFORT) for o in ("fast", "robust", "balanced")
    )
    worst = {d.goal["objective"]: d.assessment.worst["settling_time"] for d in (fast, robust, balanced)}  # type: ignore[index]
    assert fast.assessment.passed and robust.assessment.passed and balanced.assessment.passed
    assert worst["fast"] < worst["robust"], worst
    target = balanced.goal["settling_target"]  # type: ignore[index]
    assert target == pytest.approx((worst["fast"] + worst["robust"]) / 2) and balanced.goal["met"]  # type: ignore[index]
    assert worst["fast"] <= worst["balanced"] <= target
    assert robust.assessment.margin >= balanced.assessment.margin - 1e-9  # the robust end is the most robust
    law = balanced.servo
    measured = 0.0
    for sc in scenarios(rig, "yaw", spec.robustness):
        t, y, _ = step_response(law, sc, rig.sample_time, req.step, req.horizon)
        measured = max(measured, ct.step_info(y, t, yfinal=req.step, SettlingTimeThreshold=req.settling_band)["SettlingTime"])
    assert measured <= target + rig.sample_time


def test_an_earlier_front_is_replaced_whole_but_a_users_file_inside_it_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "gains"
    (out / "front" / "pitch-lqr").mkdir(parents=True)
    for name in ("summary.md", "front.csv", "front-pitch.png", "front/pitch-lqr/01.json", "front/pitch-lqr/02.json"):
        (out / name).write_text("earlier")
    DirectoryOutput(out, force=True, ours=is_design_output, command="tune design")  # a previous set: accepted
    (out / "front" / "pitch-lqr" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"notes\.txt"):
        DirectoryOutput(out, force=True, ours=is_design_output, command="tune design")
    (out / "front" / "pitch-lqr" / "notes.txt").unlink()
    (out / "front" / "mine").mkdir()
    with pytest.raises(InputError, match="mine"):
        DirectoryOutput(out, force=True, ours=is_design_output, command="tune design")
