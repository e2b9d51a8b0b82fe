"""The 2-DOF family through the CLI: design, evaluate, deploy --sim, sweep (linear and nonlinear), and bad gain files.

Facts from outside the code: the issue's acceptance (worst-case settling <= 0.65 s on the paper
rig's 66 vertices for a 10 deg step, worst overshoot <= 8 % = 80 % of the 10 % limit, sweep yield
>= 99 % at ±20 %); python-control re-simulates the designed law on vertices from the gain file's
own numbers (:func:`tuner.judge.reference.step_response`: ``control.c2d`` and the documented equations
of :mod:`runtime.model_following`, no code of the evaluator) and ``control.step_info`` reads the settling time.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from support import assert_refused, designed_step_only, run_tune, step_only_spec
from tuner.gainfile import load_gain_file
from tuner.judge.evaluator import evaluate
from tuner.judge.reference import step_response
from tuner.judge.spec import load_spec

STEP = np.deg2rad(10.0)


@pytest.fixture(scope="module")
def gains(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # the step's spec: the speed target below is issue 10's, on the step's requirements; held to the margin floors too
    # (issue 11: margin-aware search) the 2-DOF settles in 1.06 s worst case, tested in tests/tuner/design/test_design.py
    return designed_step_only(tmp_path_factory.mktemp("2dof"), "pitch", "2dof")


def doc(gains: Path) -> dict[str, Any]:
    return dict(json.loads((gains / "pitch-2dof.json").read_text()))


def test_design_meets_the_issues_speed_target_with_the_overshoot_floor(gains: Path) -> None:
    d = doc(gains)
    assert d["controller"] == "2dof" and d["predicted"]["pass"] is True and d["predicted"]["scenarios"] == 66
    worst = d["predicted"]["worst"]
    assert worst["settling_time"] <= 0.65 and worst["overshoot"] <= 8.0
    assert set(d["gains"]) == {"T", "kp", "ki", "kd", "tf", "model"} and d["gains"]["T"] > 0
    model = d["gains"]["model"]
    assert model["num"] == [60.0] and model["den"] == [1.0, 3.3, 13.6]  # Eq. 15, the nominal model, not searched
    assert model["actuator_tau"] == 0.1 and model["delay"] == 1 and model["sample_time"] == 0.01


@pytest.mark.parametrize("scenario_index", [0, 17, 41, 65])
def test_python_control_reproduces_the_designed_response_on_vertices(gains: Path, scenario_index: int) -> None:
    law = load_gain_file(gains / "pitch-2dof.json").servo()
    sc = scenarios(load_rig("paper"), "pitch")[scenario_index]
    t, y, _ = step_response(law, sc, 0.01, STEP, 5.0)  # python-control alone, from the documented equations
    info = control.step_info(y, T=t, yfinal=STEP, SettlingTimeThreshold=0.05)
    assert info["SettlingTime"] <= 0.65 and info["Overshoot"] <= 8.0
    ev = evaluate([law], [sc], STEP, 5.0, sample_time=0.01, trajectories=True)
    assert ev.y is not None
    # the evaluator's twin agrees; python-control's products of transfer functions (8th order) are good to ~1e-4
    np.testing.assert_allclose(ev.y[0, 0], y, atol=1e-3 * STEP)


def test_evaluate_deploy_sim_and_sweeps_accept_the_2dof_file(gains: Path, tmp_path: Path) -> None:
    path = str(gains / "pitch-2dof.json")
    evaluated = run_tune("evaluate", path, "--spec", str(step_only_spec(tmp_path)))
    assert evaluated.returncode == 0, evaluated.stderr
    assert "2dof" in evaluated.stdout
    deployed = run_tune("deploy", path, "--sim", "--log", str(tmp_path / "run.csv"))
    assert "completed the profile" in deployed.stdout, deployed.stdout + deployed.stderr
    lines = [ln for ln in deployed.stdout.splitlines() if ln.lstrip().startswith("pitch") or "measured" in ln]
    assert lines
    # within 10 % of the prediction, the overshoot predicted ~0 within a tenth of its 10 % limit (tuner.deploy.session)
    assert "differ by more than 10 %" not in deployed.stdout and "NO" not in deployed.stdout.split(), deployed.stdout
    for kind, extra in (("linear", []), ("nonlinear", ["--nonlinear"])):
        out = tmp_path / kind
        swept = run_tune("sweep", path, "--samples", "2000", "--out", str(out), "--spec", str(step_only_spec(tmp_path)), *extra)
        assert swept.returncode in (0, 1), swept.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert _yield(summary) >= 99.0, (kind, summary)
        assert (out / "histograms-pitch-2dof.png").exists() and (out / "worst-pitch-2dof.png").exists()


def _yield(summary: dict[str, Any]) -> float:
    return 100.0 * float(summary["designs"][0]["yield"])


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        (lambda g: g.update(T=0.0), "gains.T = 0.0: expected a positive number"),
        (lambda g: g["model"].update(sample_time=0.02), "gains.model.sample_time = 0.02"),
        (lambda g: g["model"].update(phi=[[1.0, 0.0], [0.0, 1.0]]), "gains.model.phi"),
        (lambda g: g["model"].update(gamma=[0.0, 0.0]), "gains.model.gamma"),
        (lambda g: g["model"]["phi"][0].__setitem__(0, 0.5), "the ZOH form of the recorded model"),
        (lambda g: g["model"].update(den=[1.0, 2.0]), "gains.model.den"),
    ],
)
def test_a_bad_2dof_gain_file_is_one_line_and_exit_2(gains: Path, tmp_path: Path, edit: Any, says: str) -> None:
    assert_refused(doc(gains), edit, says, tmp_path)


def test_old_gain_files_still_load(tmp_path: Path) -> None:
    examples = sorted((Path(__file__).resolve().parents[2] / "tuner" / "examples").glob("*.json"))
    assert examples
    for path in examples:
        assert load_gain_file(path).controller in ("pid", "pi", "lqr", "lqr-ff")
    assert load_spec(None).requirements("pitch").overshoot == 10.0
