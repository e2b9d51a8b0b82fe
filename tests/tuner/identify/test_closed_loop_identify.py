"""The whole loop in simulation: excite the rig, identify it, design on the identified rig file, deploy, meet the spec.

The simulated rig is the paper's (the nonlinear 3-DoF simulator whose small-angle model is Eq. 15
with the actuator of Eq. 22, IMU noise through the runtime's complementary filter). Nothing of it
reaches the design except through the run logs: the design sees only the rig file that
`tune identify` wrote, whose pitch model and uncertainty range come from the data. The design is
then deployed to the paper's simulated rig (not to a simulation of the identified model), so the
rig-hash check that keeps a gain file on the rig it was made for is overridden knowingly.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from plant.rig import load_rig
from plant.simulator import ImuNoise
from plant.uncertainty import robustness_for
from runtime.backends.sim_rig import SimRig
from runtime.clock import LockstepClock
from runtime.loop import Loop, LoopConfig
from runtime.profile import read_profile, write_profile
from runtime.runlog import RunLog
from support import step_only_spec
from tuner.deploy.session import deploy
from tuner.design.job import run_design_job
from tuner.identify.excitation_profile import excitation_profile
from tuner.identify.identification import identify_logs
from tuner.identify.identified_rig import write_identified_rig
from tuner.judge.metrics import METRICS
from tuner.judge.spec import Spec, load_spec
from tuner.judge.verdict import passes

VIBRATION = ImuNoise(accel=0.34, gyro=math.radians(1.0), gyro_bias=(math.radians(0.2),) * 3)
"""IMU noise with the motors running: about 2 deg of accelerometer tilt noise, 1 deg/s on the gyro, uncalibrated bias."""


def excite(rig_name: str, signal: str, seed: int, out: Path) -> Path:
    """Write an excitation profile as `tune excite` does and play it open loop on the simulated rig; the run log."""
    rig = load_rig(rig_name)
    profile_file = write_profile(out / f"{signal}.profile.csv", excitation_profile("pitch", signal, rig.sample_time, seed=seed))
    clock = LockstepClock()
    log = out / f"{signal}.csv"
    summary = Loop(SimRig(rig, clock, noise=VIBRATION, seed=seed), clock, {}, read_profile(profile_file),
                   log=RunLog(log), config=LoopConfig(sample_time=rig.sample_time)).run()  # fmt: skip
    assert summary.completed, summary.faults
    return log


def test_excite_identify_design_deploy_meets_the_spec(tmp_path: Path) -> None:
    paper = load_rig("paper")
    estimation = excite("paper", "prbs", 1, tmp_path)
    validation = excite("paper", "multistep", 2, tmp_path)

    ident = identify_logs(estimation, "pitch", paper, validate=validation)
    assert ident.validation is not None and ident.validation.fit >= 70.0
    identified = load_rig(write_identified_rig(tmp_path / "identified.toml", ident))

    spec = load_spec(step_only_spec(tmp_path))  # the step's requirements: the chain, not the margin floors, is tested
    # the design on the data's range alone, as a spec asks for it: spreads of its own of 0 (the default spec's ±20 % would
    # win the union with the data's narrower range, plant.uncertainty.robustness_for)
    data_only = dataclasses.replace(spec.robustness, gain=0.0, damping=0.0, stiffness=0.0)
    robust = Spec(spec.axes, robustness_for(identified, "pitch", data_only), spec.source)
    assert robust.robustness.gain == ident.spreads["gain"] < spec.robustness.gain  # the range comes from the data
    job = run_design_job(identified, robust, [("pitch", "lqr-ff")], tmp_path / "gains", seed=0)
    assert job.all_pass, job.recommended["pitch"].assessment.binding

    result = deploy(job.gain_files, paper, noise=True, force=True, log=tmp_path / "steps.csv")
    assert len(result.warnings) == 1 and "rig.sha256" in result.warnings[0]  # designed for the identified file
    session = result.sessions[0]
    assert session.summary.completed, session.summary.faults
    req = spec.requirements("pitch")
    assert [abs(s.after - s.before) for s in session.steps] == [req.step] * 4  # +10, 0, -10, 0 deg
    for step in session.steps:
        measured = np.array([step.measured[m] for m in METRICS])
        assert passes(measured, req), (step.before, step.after, step.measured)
        # the prediction made on the identified rig file holds on the rig itself (deploy's 10 % agreement)
        assert step.agree is not None and all(step.agree.values()), (step.measured, step.predicted)
