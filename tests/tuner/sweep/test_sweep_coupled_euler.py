"""The coupled flight with the yaw turning while the body is tilted: the laws get Euler rates, not body rates.

Outside facts: the spec's own requirements (steady-state error 0.5 % of the 10 deg step, the paper's
Table 3 limits) and a hand-built MPC (tests/tuner/sweep/test_sweep_mpc.py's tuning). Before the fix
the observer took q (which is ``theta_dot cos(phi) + psi_dot sin(phi) cos(theta)``, not zero while
the yaw turns at 30 deg/s on a tilted body) as theta_dot: the MPC held pitch at 7.35 deg and roll
at 11.7 deg, and the paper's LQR-FF on roll met the spec on 37.5 % of 200 coupled scenarios.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np

from plant.rig import load_rig
from runtime.mpc import MpcGains
from runtime.mpc_model import MpcTuning
from tuner.gainfile import GainFile, write_gain_file
from tuner.gainfile_mpc import mpc_record
from tuner.judge.mpc_twin import prediction_model
from tuner.judge.spec import load_spec
from tuner.sweep.nonlinear import simulate_nonlinear
from tuner.sweep.report import meets
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import draw

RIG = load_rig("paper")
SPEC = load_spec()
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
YAW = EXAMPLES / "paper-pi-yaw.json"
# test_sweep_mpc.py's fast MPC (N = 30; the box binds on a 10 deg step), built by hand, not searched.
TUNING = MpcTuning(q_y=1e4, q_v=50.0, r_u=0.01, r_du=1e-3, horizon=30, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=5.0, sigma_d=0.1)


def mpc_file(directory: Path, axis: str) -> Path:
    gains = MpcGains(prediction_model(RIG, axis), TUNING, 50.0)
    return write_gain_file(directory / f"{axis}-mpc.json", GainFile(axis, "mpc", RIG.sample_time, 50.0, mpc_record(gains)))


def test_the_mpc_holds_no_offset_on_the_nominal_coupled_flight(tmp_path: Path) -> None:
    files = [mpc_file(tmp_path, "pitch"), mpc_file(tmp_path, "roll"), YAW]
    plan = plan_sweep(files, RIG, SPEC, SweepOptions(samples=1, spread=0.0, seed=0, nonlinear=True, coupled=True))
    for d in plan.designs[:2]:
        draws = draw(d.space, plan.seed, 0, 1)
        ev = simulate_nonlinear(plan, [d], draws, trajectories=True)
        assert ev.y is not None
        step = float(draws.step[0])
        assert math.isclose(step, math.radians(10.0))
        final = float(ev.y[0, 0, -1])
        assert abs(final - step) <= d.requirements.steady_state_error / 100 * step, (d.axis, math.degrees(final))
        assert meets(ev.metrics[0], d.requirements).all()


def test_the_paper_lqr_ff_meets_the_spec_coupled() -> None:
    files = [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-lqr-ff-roll.json", YAW]
    plan = plan_sweep(files, RIG, SPEC, SweepOptions(samples=20, spread=0.2, seed=0, nonlinear=True, coupled=True))
    for d in plan.designs:
        draws = draw(d.space, plan.seed, 0, plan.samples)
        ok = meets(simulate_nonlinear(plan, [d], draws).metrics[0], d.requirements).all(axis=1)
        assert np.count_nonzero(ok) == plan.samples, (d.label, int(np.count_nonzero(ok)))
