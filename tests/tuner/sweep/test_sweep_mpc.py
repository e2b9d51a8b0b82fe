"""An MPC gain file on the sweep's noisy, nonlinear, coupled and dask paths (issue 10).

Facts from outside the sweep's code: :class:`runtime.mpc.MpcLaw` on OSQP (what runs on the rig, with
the judge's settings) flown tick by tick over :mod:`plant.simulator` with the runtime's mixer and
complementary filter gives the commands of the sweep's compiled path to 1e-6; on a 1° step the
nonlinear flight responds as the linear model within the bound sin θ ≈ θ leaves (hand-derived below).
"""

from __future__ import annotations

import dataclasses
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from distributed import LocalCluster

from plant.rig import load_rig
from plant.simulator import NX, ImuNoise, advance, imu, sim_params
from runtime.estimator import filter_step, measurement
from runtime.mixer import mix
from runtime.mpc import JUDGE_SETTINGS, MpcGains
from runtime.mpc_model import MpcTuning
from support import run_tune
from tuner.gainfile import GainFile, write_gain_file
from tuner.gainfile_mpc import mpc_record
from tuner.judge.mpc_twin import evaluate_mpc, prediction_model
from tuner.judge.spec import load_spec
from tuner.sweep.engine import DaskCluster, InProcess
from tuner.sweep.mpc_law import evaluate_mpc_noisy
from tuner.sweep.noise import Noise, noise_for
from tuner.sweep.nonlinear import perturbed, simulate_nonlinear
from tuner.sweep.plan import Plan
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import draw
from tuner.sweep.simulate import simulate_chunk
from tuner.sweep.zoh import scenario_batch

RIG = load_rig("paper")
SPEC = load_spec()
TS = RIG.sample_time
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
# A fast MPC of the kind (N = 30; the box binds on a 10° step), built by hand, not searched.
TUNING = MpcTuning(q_y=1e4, q_v=50.0, r_u=0.01, r_du=1e-3, horizon=30, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=5.0, sigma_d=0.1)
NOISY = Noise(ImuNoise(accel=0.3, gyro=0.01, gyro_bias=(0.0, 0.004, 0.0)), time_constant=0.2, gravity=RIG.params.gravity)
SETTINGS = {**JUDGE_SETTINGS, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000}


def law(axis: str = "pitch") -> MpcGains:
    return MpcGains(prediction_model(RIG, axis), TUNING, 50.0)


def mpc_file(directory: Path, axis: str = "pitch") -> Path:
    gf = GainFile(axis, "mpc", TS, 50.0, mpc_record(law(axis)))
    return write_gain_file(directory / f"{axis}-mpc.json", gf)


def mpc_plan(directory: Path, samples: int, **options: object) -> Plan:
    return plan_sweep([mpc_file(directory)], RIG, SPEC, SweepOptions(samples=samples, spread=0.2, seed=4, **options))  # type: ignore[arg-type]


def runtime_flight(plan: Plan, j: int, step_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Scenario ``j`` flown on plant.simulator with MpcLaw on OSQP, the runtime's mixer and filter: y, u, fallbacks."""
    d = plan.designs[0]
    draws = draw(d.space, plan.seed, j, j + 1)
    params = perturbed(sim_params(RIG), d.axis, draws)
    r, delay = float(draws.step[0]) * step_scale, int(draws.delay[0])
    assert d.mpc is not None
    mpc = d.mpc.law(TS, settings=SETTINGS)
    n = round(d.requirements.horizon / TS) + 1
    noise = None if plan.noise is None else noise_for(draws, plan.seed, n)[0]
    x = np.zeros((1, NX))
    estimate = None
    sent, ys, us = [], [], []
    for k in range(n):
        theta, q = float(x[0, 1]), float(x[0, 4])
        if noise is None:
            measured, rate = theta, q
        else:
            nz = plan.noise
            assert nz is not None
            accel, gyro = imu(x, params)
            a = accel[0] + nz.imu.accel * noise[k, :3]
            w = (0.0, float(gyro[0, 1]) + nz.imu.gyro * noise[k, 3] + nz.imu.gyro_bias[1], 0.0)
            estimate = filter_step(estimate, (a[0], a[1], a[2]), w, TS, nz.time_constant)
            measured, rate = measurement("pitch", estimate, w)  # what runtime.loop gives the law
        u = mpc.step(measured, rate, r).u
        ys.append(theta)
        us.append(u)
        sent.append(u)
        command = sent[k - delay] if k >= delay else 0.0
        motors = np.array([mix(command, 0.0, 0.0, float(np.asarray(params.hover)[0]))])
        x = advance(x, motors, params, TS)
    return np.array(ys), np.array(us), dict(mpc.counters)


@pytest.mark.parametrize("noisy", [False, True])
def test_the_nonlinear_path_flies_the_runtime_law_on_osqp(tmp_path: Path, noisy: bool) -> None:
    plan = dataclasses.replace(mpc_plan(tmp_path, 12, nonlinear=True), noise=NOISY if noisy else None)
    d = plan.designs[0]
    draws = draw(d.space, plan.seed, 0, plan.samples)
    ev = simulate_nonlinear(plan, [d], draws, trajectories=True)
    assert ev.y is not None and ev.u is not None
    solved = 0
    for j in (0, 5, 11):
        y, u, counters = runtime_flight(plan, j)
        assert counters["shifted"] == counters["lqr"] == 0
        solved += counters["qp"]
        np.testing.assert_allclose(ev.u[0, j], u, rtol=0, atol=1e-6)
        np.testing.assert_allclose(ev.y[0, j], y, rtol=0, atol=1e-8)
    assert solved > 0  # the box was active: OSQP's constrained solutions are compared, not only the interior law


def test_the_noisy_linear_path_is_the_runtime_law_over_the_sampled_model(tmp_path: Path) -> None:
    plan = dataclasses.replace(mpc_plan(tmp_path, 8), noise=NOISY)
    d = plan.designs[0]
    assert d.mpc is not None
    draws = draw(d.space, plan.seed, 0, plan.samples)
    ev = evaluate_mpc_noisy(d.mpc, draws, d.space, plan, d.requirements, trajectories=True)
    assert ev.u is not None
    n = ev.t.shape[0]
    g = NOISY.gravity
    for j in (0, 7):
        one = draw(d.space, plan.seed, j, j + 1)
        p = one.scenario(0, d.space).discrete(TS)
        noise = noise_for(one, plan.seed, n)[0]
        mpc = d.mpc.law(TS, settings=SETTINGS)
        x, estimate, sent = np.zeros(p.phi.shape[0]), None, []
        for k in range(n):
            y, ydot = float(p.cy @ x), float(p.cd @ x)
            a = NOISY.imu.accel * noise[k, :3]
            rate = ydot + NOISY.imu.gyro * noise[k, 3] + NOISY.imu.gyro_bias[1]
            accel = (g * np.sin(y) + a[0], a[1], -g * np.cos(y) + a[2])
            estimate = filter_step(estimate, accel, (0.0, rate, 0.0), TS, NOISY.time_constant)
            sent.append(mpc.step(*measurement("pitch", estimate, (0.0, rate, 0.0)), float(one.step[0])).u)
            x = p.phi @ x + p.gamma * (sent[k - p.delay] if k >= p.delay else 0.0)
        np.testing.assert_allclose(ev.u[0, j], sent, rtol=0, atol=1e-6)


def test_a_one_degree_step_flies_as_the_linear_twin_within_the_bound_sin_theta_leaves(tmp_path: Path) -> None:
    """Single-axis, 1° step: the only nonlinearity acting is the pendulum's ``k sin θ`` for ``k θ``.

    No other axis moves, so Eq. 3's rate products and the Euler kinematics' couplings vanish; the
    motors stay near hover, far from 0 and 180. The torque error ``k (θ - sin θ) <= k θ³/6`` is a
    fraction ``θ²/6 <= 6e-5`` (θ <= 1.2°, the largest drawn step) of the restoring torque, itself a
    small part of the loop's torque balance; through a loop with sensitivity peak below 2 it moves
    the output by less than 2e-4 of the step. The MPC, piecewise affine, stays in its interior on so
    small a step (checked), so the law is linear too. Bound asserted: 1e-3 of the step on y, and
    1e-3 relative on settling and rise.
    """
    base = mpc_plan(tmp_path, 24)
    d = base.designs[0]
    d = dataclasses.replace(d, space=dataclasses.replace(d.space, step=d.space.step * 0.1))
    linear = dataclasses.replace(base, designs=(d,))
    nonlinear = dataclasses.replace(linear, nonlinear=sim_params(RIG))
    draws = draw(d.space, linear.seed, 0, linear.samples)
    assert d.mpc is not None
    twin = evaluate_mpc([d.mpc.matrices(TS)], scenario_batch(draws, d.space, TS), draws.step, d.requirements.horizon,
                        d.requirements.settling_band, trajectories=True)  # fmt: skip
    assert twin.constrained is not None and int(twin.constrained.max()) == 0
    flown = simulate_nonlinear(nonlinear, [d], draws, trajectories=True)
    assert twin.y is not None and flown.y is not None
    assert np.abs(flown.y[0] - twin.y[0]).max() <= 1e-3 * draws.step.min()
    for j in (0, 1):  # rise, settling
        np.testing.assert_allclose(flown.metrics[0][:, j], twin.metrics[0][:, j], rtol=1e-3)


def test_sweep_runs_an_mpc_file_coupled_nonlinear_and_noisy_beside_a_servo_file(tmp_path: Path) -> None:
    pitch = str(mpc_file(tmp_path))
    yaw = str(EXAMPLES / "paper-pi-yaw.json")
    out = tmp_path / "coupled"
    flags = ("--nonlinear", "--coupled", "--noise")
    proc = run_tune("sweep", pitch, yaw, "--samples", "32", "--out", str(out), "--no-samples-csv", *flags)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "coupled nonlinear" and summary["samples"] == 32 and summary["noise"] is not None
    assert [x["file"] for x in summary["designs"]] == ["pitch-mpc.json", "paper-pi-yaw.json"]
    assert summary["designs"][0]["partners"]["yaw"]["file"] == "paper-pi-yaw.json"
    assert (out / "worst-pitch-mpc.png").is_file()


def test_the_noisy_linear_sweep_scores_an_mpc_file_beside_a_servo_file_of_its_axis(tmp_path: Path) -> None:
    """The MPC member through its noisy path, the servo member through the noisy evaluator, each as alone."""
    files = [mpc_file(tmp_path), EXAMPLES / "paper-lqr-ff-pitch.json"]
    both = plan_sweep(files, RIG, SPEC, SweepOptions(samples=50, spread=0.2, seed=4, noise=True))
    together = simulate_chunk(both, 0, 50)
    for i in range(2):
        alone = simulate_chunk(both.only(i), 0, 50)
        np.testing.assert_array_equal(together.metrics[i], alone.metrics[0])
    d = both.designs[0]
    assert d.mpc is not None
    own = evaluate_mpc_noisy(d.mpc, draw(d.space, both.seed, 0, 50), d.space, both, d.requirements)
    np.testing.assert_array_equal(together.metrics[0], own.metrics[0])


def test_a_dask_local_cluster_sweeps_an_mpc_file_nonlinear_as_this_process_does(tmp_path: Path) -> None:
    plan = mpc_plan(tmp_path, 40, nonlinear=True, noise=True)
    here = list(InProcess().map(plan, plan.chunks()))
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        DaskCluster(cluster.scheduler_address) as engine,
    ):
        there = list(engine.map(plan, plan.chunks()))
    for a, b in zip(here, there, strict=True):
        np.testing.assert_array_equal(a.metrics[0], b.metrics[0])
        np.testing.assert_array_equal(a.params[0], b.params[0])
