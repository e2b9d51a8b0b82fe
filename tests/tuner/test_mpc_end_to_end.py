"""The MPC family through the CLI: design, the gain file re-simulated independently, evaluate, deploy --sim,
sweep (linear and nonlinear), bad files.

Facts from outside the code: the issue's acceptance (worst-case settling <= 0.50 s on the paper
rig's 66 vertices for a 10 deg step, worst overshoot <= 8 % = 80 % of the 10 % limit; sweep yield
>= 99 % at ±20 %; deploy --sim within 10 % of the prediction); an independent cvxpy formulation
built from the documented equations and the gain file's own numbers (:mod:`mpc_reference`) gives
the commands of the law the file loads to 1e-6; OSQP's re-check at design time runs without a
wall-clock limit, so its verdict is the same on a loaded machine.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mpc_reference import cvxpy_commands
from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.mpc import MpcGains
from runtime.runlog import read_log
from support import assert_refused, designed_step_only, run_tune, step_only_spec
from tuner.gainfile import load_gain_file

STEP = np.deg2rad(10.0)
RIG = load_rig("paper")
TS = RIG.sample_time


@pytest.fixture(scope="module")
def gains(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # the step's spec: the speed target below is issue 10's, on the step's requirements; held to the margin floors too
    # (issue 11: margin-aware search) the MPC settles in 0.80 s worst case, tested in tests/tuner/design/test_design.py
    return designed_step_only(tmp_path_factory.mktemp("mpc"), "pitch", "mpc")


def doc(gains: Path) -> dict[str, Any]:
    return dict(json.loads((gains / "pitch-mpc.json").read_text()))


def test_design_meets_the_issues_speed_target_and_osqp_confirms_it(gains: Path) -> None:
    d = doc(gains)
    assert d["controller"] == "mpc" and d["predicted"]["pass"] is True and d["predicted"]["scenarios"] == 66
    worst = d["predicted"]["worst"]
    assert worst["settling_time"] <= 0.50 and worst["overshoot"] <= 8.0 and worst["peak_u"] <= 50.0 + 1e-9
    check = d["design"]["osqp_check"]
    assert check["pass"] is True and check["scenarios"] == 66
    assert check["settings"]["time_limit"] >= 1e9  # iteration-bounded only: the verdict does not depend on load
    assert check["fallbacks"]["shifted"] == check["fallbacks"]["lqr"] == 0
    g = d["gains"]
    assert {"q_y", "q_v", "r_u", "r_du", "horizon", "sigma_y", "sigma_ydot", "sigma_u", "sigma_d", "model", "units"} == set(g)
    assert g["horizon"] >= 1 and g["model"]["delay"] == 1 and g["model"]["sample_time"] == TS
    assert np.array(g["model"]["phi"]).shape == (3, 3)


@pytest.mark.parametrize("scenario_index", [0, 41])
def test_an_independent_cvxpy_formulation_of_the_gain_file_gives_the_same_commands(gains: Path, scenario_index: int) -> None:
    g = doc(gains)["gains"]
    m = g["model"]
    arrays = [np.array(m[k], dtype=float) for k in ("phi", "gamma", "cy", "cd")]
    sc = scenarios(RIG, "pitch")[scenario_index]
    ticks = 100
    # twice the spec's step, so that the box binds (the design, held to its command-noise limit, peaks at ~44 PWM on 10°)
    step = 2 * STEP
    theirs = cvxpy_commands(*arrays, g, g["horizon"], doc(gains)["u_max"], step, sc, TS, ticks)
    law = load_gain_file(gains / "pitch-mpc.json").servo()
    assert isinstance(law, MpcGains)
    mpc = law.law(TS, settings={"time_limit": 1e10, "max_iter": 20000})
    d = sc.discrete(TS)
    x = np.zeros(d.phi.shape[0])
    mine = np.empty(ticks)
    for k in range(ticks):
        mine[k] = mpc.step(float(d.cy @ x), float(d.cd @ x), step).u
        x = d.phi @ x + d.gamma * (mine[k - d.delay] if k >= d.delay else 0.0)
    assert np.abs(mine).max() == pytest.approx(50.0)  # the box is active: the QP, not only the LQR, is compared
    assert np.abs(mine - theirs).max() < 1e-6


def test_evaluate_and_deploy_sim_agree_with_the_prediction(gains: Path, tmp_path: Path) -> None:
    path = str(gains / "pitch-mpc.json")
    evaluated = run_tune("evaluate", path, "--spec", str(step_only_spec(tmp_path)))
    assert evaluated.returncode == 0, evaluated.stdout + evaluated.stderr
    assert "mpc" in evaluated.stdout
    log = tmp_path / "run.csv"
    deployed = run_tune("deploy", path, "--sim", "--log", str(log))
    out = deployed.stdout
    assert deployed.returncode == 0 and "completed the profile" in out, out + deployed.stderr
    assert "differ by more than 10 %" not in out and "NO" not in out.split(), out  # rise, settling, overshoot, peak demand
    assert out.count("yes") >= 4, out  # the multistep's four steps, each compared
    words = " ".join(out.split())  # the console wraps its lines at 80 columns
    assert "mpc pitch:" in words and "time limits hit" in words and "interior" in words, out
    columns = read_log(log)
    run = columns["phase"] == "run"
    assert set(columns["fallback_pitch"][run]) <= {"interior", "qp", "inaccurate", "shifted", "lqr"}
    # Where the nominal response reaches the box, OSQP must have solved; the design held to its command-noise limit
    # peaks below it on the 10° steps (the runtime's OSQP path is compared with cvxpy on a 20° step above).
    nominal_peak = doc(gains)["predicted"]["nominal"]["peak_u"]
    assert "qp" in set(columns["fallback_pitch"][run]) or nominal_peak < doc(gains)["u_max"] - 1e-6
    assert np.all(np.isfinite(columns["qp_us_pitch"][run])) and np.all(columns["qp_iter_pitch"][run] >= 0)


def test_sweep_yields_at_least_99_percent_linear_and_nonlinear(gains: Path, tmp_path: Path) -> None:
    path = str(gains / "pitch-mpc.json")
    spec = str(step_only_spec(tmp_path))
    for flags, samples in (((), "2000"), (("--nonlinear",), "200")):
        out = tmp_path / ("nonlinear" if flags else "linear")
        swept = run_tune("sweep", path, "--samples", samples, "--out", str(out), "--spec", spec, "--no-samples-csv", *flags)
        assert swept.returncode in (0, 1), swept.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["mode"] == ("nonlinear" if flags else "linear")
        assert 100.0 * float(summary["designs"][0]["yield"]) >= 99.0, summary


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        (lambda g: g["model"].update(phi=[[1.0, 0.0], [0.0, 1.0]]), "gains.model.phi"),
        (lambda g: g["model"].update(gamma=[0.0, 0.0]), "gains.model.gamma"),
        (lambda g: g.update(horizon=0), "gains.horizon = 0: expected an integer horizon in 1..200"),
        (lambda g: g.update(r_u=0.0), "gains.r_u = 0.0: expected a positive finite weight"),
        (lambda g: g.update(q_y=-1.0), "gains.q_y = -1.0"),
        (lambda g: g["model"].update(sample_time=0.02), "gains.model.sample_time = 0.02"),
    ],
)
def test_a_bad_mpc_gain_file_is_one_line_and_exit_2(gains: Path, tmp_path: Path, edit: Any, says: str) -> None:
    assert_refused(doc(gains), edit, says, tmp_path)
