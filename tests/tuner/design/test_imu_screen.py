"""The searches' command-noise screens use the rig's ``[imu]`` figures (tuner.sweep.imu_noise.noise_of), not the defaults.

Hand-computed verdicts: the loop about rest is linear in the IMU's white noise, so scaling the accelerometer's and the
gyro's standard deviations both by ``c`` scales the command's stationary RMS by exactly ``c``. The gain files of
tests/data/ claim the worst command noise on the paper rig (the default figures, 0.2 m/s^2 and 0.005 rad/s; reproduced
from docs/reference.md §11 by tests/test_reference_doc.py). A rig whose ``[imu]`` is ``c`` times noisier then has a
worst RMS of ``c`` times the claim, and the screen's verdict follows from its limit alone.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from support import REPO
from tuner.design.axis import servo_objective
from tuner.design.families import family
from tuner.design.goal import goal_for
from tuner.design.mpc_search import OVERSHOOT_FLOOR as MPC_FLOOR
from tuner.design.mpc_search import MpcJudge
from tuner.design.objective import OVERSHOOT_FLOOR
from tuner.design.search import Judge
from tuner.judge.evaluator import scenario_batch
from tuner.judge.mpc_twin import prediction_model
from tuner.judge.spec import load_spec
from tuner.sweep.imu_noise import noise_of


def _rig(tmp_path, factor):
    """The paper rig with an ``[imu]`` table ``factor`` times the default figures (same filter constant)."""
    text = (REPO / "plant" / "rigs" / "paper.toml").read_text()
    assert "[imu]" not in text  # the paper rig takes the defaults
    path = tmp_path / f"noisy-{factor:g}.toml"
    path.write_text(text + f"\n[imu]\naccel_noise = {0.2 * factor}\ngyro_noise = {0.005 * factor}\nfilter_time_constant = 0.5\n")
    return load_rig(str(path))


def test_the_2dof_speed_first_screen_judges_command_noise_on_the_rigs_imu(tmp_path):
    """pitch-2dof.json (worst 0.10265 PWM RMS on the defaults) against the screen's floor of 0.8 x 2.5 = 2 PWM: it passes
    on the paper rig; on a rig 25 times noisier its worst is 2.566, a miss of (2.566 - 2) / 2, and the screen ranks it at
    minus that miss (less 1e-6) instead of its speed score."""
    gf = json.loads((REPO / "tests" / "data" / "pitch-2dof.json").read_text())
    g, worst = gf["gains"], gf["predicted"]["command_noise"]["worst"]
    theta = np.array([[g["T"], g["kp"], g["ki"], g["kd"], g["tf"]]])
    spec = load_spec(None)
    req = spec.requirements("pitch").capped()
    paper = load_rig("paper")
    cases = scenarios(paper, "pitch", spec.robustness)
    score_fn, _ = servo_objective(goal_for("2dof", None))
    limit = req.command_noise * (1.0 - OVERSHOOT_FLOOR)  # the screen's floor: 0.8 of the limit
    scores = {}
    for factor in (1, 25):
        rig = paper if factor == 1 else _rig(tmp_path, factor)
        noise = noise_of(rig)
        fam = family("2dof", "pitch", rig)
        judge = Judge(fam, scenario_batch(cases, rig.sample_time), req, objective=score_fn, stability=noise.time_constant,
                      noise=noise)  # fmt: skip
        scores[factor] = float(judge(theta)[0])
    assert worst < limit < 25 * worst
    assert scores[1] > 1.0  # meets every requirement, command noise included: its speed score stands
    assert scores[25] == pytest.approx(-(25 * worst - limit) / limit - 1e-6, abs=1e-6)


def test_the_mpc_screen_judges_command_noise_on_the_rigs_imu(tmp_path):
    """pitch-mpc.json (worst 0.8148 PWM RMS on the defaults) against the MPC screen's floor of 0.8 x 2.5 = 2 PWM: on a
    rig 3 times noisier its worst is 2.444; the speed score then fails, at -10 + (2 - 2.444) / 2 less 1e-3 of the worst
    settling time (the default rig's score is minus that settling time)."""
    gf = json.loads((REPO / "tests" / "data" / "pitch-mpc.json").read_text())
    g, worst = gf["gains"], gf["predicted"]["command_noise"]["worst"]
    theta = np.array([[math.log10(g["q_v"] / g["q_y"]), math.log10(g["r_u"]), math.log10(g["r_du"]), g["horizon"],
                       math.log10(g["sigma_u"]), math.log10(g["sigma_d"])]])  # fmt: skip
    spec = load_spec(None)
    req = spec.requirements("pitch").capped()
    paper = load_rig("paper")
    cases = scenarios(paper, "pitch", spec.robustness)
    limit = req.command_noise * MPC_FLOOR
    scores = {}
    for factor in (1, 3):
        rig = paper if factor == 1 else _rig(tmp_path, factor)
        judge = MpcJudge(prediction_model(rig, "pitch"), scenario_batch(cases, rig.sample_time), req, rig.u_max,
                         noise_plants=[c.discrete(rig.sample_time) for c in cases], noise=noise_of(rig))  # fmt: skip
        scores[factor] = float(judge(theta)[0])
    assert worst < limit < 3 * worst
    assert -10.0 < scores[1] < 0.0  # passes: minus its worst settling time [s]
    assert scores[3] == pytest.approx(-10.0 + (limit - 3 * worst) / limit + 1e-3 * scores[1], abs=1e-6)
