"""The coupled nonlinear sweep (`tune sweep --nonlinear --coupled`): every axis closed-loop and stepped at once on the rig."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from distributed import LocalCluster
from typer.testing import CliRunner

from plant.errors import InputError
from plant.rig import load_rig
from plant.simulator import ImuNoise, sim_params
from tuner.cli import app
from tuner.judge.spec import Spec, load_spec
from tuner.sweep.engine import DaskCluster, InProcess
from tuner.sweep.noise import Noise
from tuner.sweep.nonlinear import fly, loops_of, partner_draws, perturbed_all, simulate_nonlinear
from tuner.sweep.plan import Plan
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import Distribution, draw

RIG = load_rig("paper")
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
PAPER_SPEC = (resources.files("tuner") / "specs" / "paper.toml").read_text()
MIXED = [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-pid-roll.json", EXAMPLES / "paper-pi-yaw.json"]


def spec_file(path: Path, angle_deg: float, yaw_rate_deg_s: float) -> Spec:
    """The paper's spec with the pitch and roll step ``angle_deg`` and the yaw step ``yaw_rate_deg_s``, written to ``path``."""
    steps = iter(math.radians(v) for v in (angle_deg, angle_deg, yaw_rate_deg_s))  # the [pitch], [roll], [yaw] tables, in order
    path.write_text(re.sub(r"^step = \S+", lambda _: f"step = {next(steps)!r}", PAPER_SPEC, flags=re.MULTILINE))
    return load_spec(path)


def twin_plans(files: list[Path], spec: Spec, samples: int, spread: float, seed: int = 2) -> tuple[Plan, Plan]:
    """The single-axis nonlinear plan and its coupled twin."""
    coupled = plan_sweep(files, RIG, spec, SweepOptions(samples=samples, spread=spread, seed=seed, nonlinear=True, coupled=True))
    return dataclasses.replace(coupled, coupled=False), coupled


def flown(plan: Plan, index: int, samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Design ``index`` of ``plan`` on scenarios 0 .. samples - 1: its metrics (S, 5), y (S, N), u (S, N) and steps (S,)."""
    d = plan.designs[index]
    draws = draw(d.space, plan.seed, 0, samples)
    ev = simulate_nonlinear(plan, [d], draws, trajectories=True)
    assert ev.y is not None and ev.u is not None
    return ev.metrics[0], ev.y[0], ev.u[0], draws.step


def test_each_file_flies_with_the_first_file_of_each_other_axis() -> None:
    files = [*MIXED, EXAMPLES / "paper-pid-pitch.json"]
    _, plan = twin_plans(files, load_spec(), 10, 0.2)
    partners = {d.label: [p.label for p in d.partners] for d in plan.designs}
    assert partners == {
        "paper-lqr-ff-pitch.json": ["paper-pid-roll.json", "paper-pi-yaw.json"],
        "paper-pid-roll.json": ["paper-lqr-ff-pitch.json", "paper-pi-yaw.json"],
        "paper-pi-yaw.json": ["paper-lqr-ff-pitch.json", "paper-pid-roll.json"],
        "paper-pid-pitch.json": ["paper-pid-roll.json", "paper-pi-yaw.json"],
    }
    alone = plan_sweep(files[:1], RIG, load_spec(), SweepOptions(samples=10, nonlinear=True, coupled=True))
    assert alone.designs[0].partners == ()  # no file for roll or yaw: those axes get no command, as without --coupled


@pytest.mark.parametrize("spread", [0.1, 0.45])
@pytest.mark.parametrize("distribution", ["uniform", "normal"])
def test_a_partner_draws_the_same_factors_as_sampling_draws_for_its_axis(spread: float, distribution: Distribution) -> None:
    """The partner's scenarios are ``draw`` of its own space at the judged file's spread: one seed, one set of samples."""
    _, plan = twin_plans(MIXED, load_spec(), 10, spread)
    pitch, yaw = plan.designs[0], plan.designs[2]
    own = dataclasses.replace(pitch.space, distribution=distribution)
    mine = draw(own, 7, 1000, 1100)  # across the boundary of two random blocks
    want = draw(dataclasses.replace(yaw.space, spread=spread, distribution=distribution), 7, 1000, 1100)
    got = partner_draws(mine, own, yaw.space)
    for f in dataclasses.fields(got):
        np.testing.assert_allclose(getattr(got, f.name), getattr(want, f.name), rtol=1e-15, atol=0)


def test_small_simultaneous_steps_fly_as_each_axis_alone_within_one_percent(tmp_path: Path) -> None:
    """0.25 deg pitch and roll, 0.75 deg/s yaw at once, over ±30 % plants: each axis within 1 % of the step of its flight alone.

    What couples the axes is second order in the motion: Eq. 3's products of body rates and the
    Euler kinematics (theta' = q cos(phi) - r sin(phi)). So the difference, relative to the step,
    grows in proportion to the steps: twice the steps, twice the relative difference. (At 1 deg and
    3 deg/s it reaches 2.3 % on these plants, mostly the yaw rate times the roll angle of the kinematics.)
    """
    relative: dict[tuple[str, float], float] = {}
    for scale in (1.0, 2.0):
        single, coupled = twin_plans(MIXED, spec_file(tmp_path / f"small-{scale}.toml", 0.25 * scale, 0.75 * scale), 40, 0.3)
        for i, d in enumerate(coupled.designs):
            m_alone, y_alone, _, step = flown(single, i, 40)
            m_both, y_both, _, _ = flown(coupled, i, 40)
            relative[d.axis, scale] = float((np.abs(y_both - y_alone).max(axis=1) / step).max())
            if scale == 1.0:
                np.testing.assert_allclose(m_both[:, 4], m_alone[:, 4], rtol=0.01)  # peak |u|
                assert np.abs(m_both[:, 2] - m_alone[:, 2]).max() <= 1.0  # overshoot [% of the step]
    for axis in ("pitch", "roll", "yaw"):
        assert relative[axis, 1.0] <= 0.01, relative
    for axis in ("pitch", "roll"):
        assert relative[axis, 1.0] > 1e-3 and relative[axis, 2.0] / relative[axis, 1.0] == pytest.approx(2.0, rel=0.1)


def test_large_steps_hold_the_gyroscopic_torque_of_eq_3(tmp_path: Path) -> None:
    """30 deg pitch and roll with a 60 deg/s yaw rate at once: the settled demands are Eq. 3's, gyroscopic terms included.

    Settled at theta = phi = 30 deg turning at the body yaw rate r (the yaw loop regulates r), the
    Euler rates are (0, 0, psi') and the ZYX kinematics give the body rates p = -r tan(theta) / cos(phi),
    q = r tan(phi), all constant, so Eq. 3 with p' = q' = 0 asks of the motors the torques
        M = k_y sin(theta) + b_y q - (I_z - I_x) p r,     L = k_x sin(phi) cos(theta) + b_x p - (I_y - I_z) q r,
    i.e. the demands u_pitch = M / (4 R cos(alpha) k_F), u_roll = L / (4 R sin(alpha) k_F) [PWM].
    The simulator's I_z = 1/306 is a third of I_x, I_y, so the gyroscopic term is 6 % of the pitch
    demand and 14 % of the roll demand; alone, the pitch axis holds k_y sin(theta) only.
    Flown 10 s, not the spec's 5: at 5 s the coupled transient has not died out (the yaw rate
    0.3 % above its step), which leaves the settled demand 0.5 % off.
    """
    large = tmp_path / "large.toml"
    spec_file(large, 30.0, 60.0)
    large.write_text(re.sub(r"^horizon = 5\.0", "horizon = 10.0", large.read_text(), flags=re.MULTILINE))
    spec = load_spec(large)
    single, coupled = twin_plans(
        [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-lqr-ff-roll.json", MIXED[2]], spec, 2, 0.0
    )
    sp = sim_params(RIG)
    theta = phi = math.radians(30.0)
    r = math.radians(60.0)
    p, q = -r * math.tan(theta) / math.cos(phi), r * math.tan(phi)
    per_pwm = 4 * sp.thrust_gain  # N per PWM of axis command, over the four motors
    arm_pitch, arm_roll = sp.arm * math.cos(sp.arm_angle), sp.arm * math.sin(sp.arm_angle)
    hold = {  # axis: (restoring and damping torque [N m], gyroscopic torque [N m], moment arm [m])
        "pitch": (
            sp.restoring_pitch * math.sin(theta) + sp.damping_pitch * q,
            -(sp.inertia_yaw - sp.inertia_roll) * p * r,
            arm_pitch,
        ),
        "roll": (
            sp.restoring_roll * math.sin(phi) * math.cos(theta) + sp.damping_roll * p,
            -(sp.inertia_pitch - sp.inertia_yaw) * q * r,
            arm_roll,
        ),
    }
    for i, axis in enumerate(("pitch", "roll")):
        rest, gyroscopic, arm = hold[axis]
        *_, u_both, _ = flown(coupled, i, 2)
        *_, u_alone, _ = flown(single, i, 2)
        settled = u_both[:, -1]
        np.testing.assert_allclose(settled, (rest + gyroscopic) / (arm * per_pwm), rtol=5e-3)
        assert np.all(np.abs(settled - rest / (arm * per_pwm)) > 0.05 * np.abs(settled))  # without it: 6-14 % off
        restoring = sp.restoring_pitch * math.sin(theta) if axis == "pitch" else sp.restoring_roll * math.sin(phi)
        np.testing.assert_allclose(u_alone[:, -1], restoring / (arm * per_pwm), rtol=5e-3)


def hot_files(tmp: Path) -> list[Path]:
    """High-gain PID pitch and roll (kp = 200), PI yaw (kp = 100): on 30 deg and 60 deg/s steps each starts at its 50 PWM cap."""
    files = []
    for name, kp in (("pid-pitch", 200.0), ("pid-roll", 200.0), ("pi-yaw", 100.0)):
        data = json.loads((EXAMPLES / f"paper-{name}.json").read_text())
        data["gains"]["kp"] = kp
        path = tmp / f"hot-{name}.json"
        path.write_text(json.dumps(data))
        files.append(path)
    return files


def test_the_motors_carry_the_sum_of_the_axis_commands_and_clip_at_zero(tmp_path: Path) -> None:
    """Every law at +50 PWM at once: motor 4 is asked for 90 - 3 x 50 = -60 PWM and gives 0, and every axis loses 30 %.

    Alone, an axis's motors get 90 ± 50, inside 0..180, so no single-axis flight clips. Coupled,
    motors 1..3 get 90 + 50 and motor 4 is clipped from -60 to 0: the thrust (or torque) deviations
    per PWM are (50, 50, 50, -90) where the mixer asked (50, 50, 50, -150). The pitch torque
    F1 + F2 - F3 - F4, the roll torque F2 + F3 - F1 - F4 and the yaw torque Q1 - Q2 + Q3 - Q4 are
    each 140 where one axis alone at +50 gets 200: while all three stay saturated the coupled
    response is 0.7 of the single-axis one (a linear rig from rest, 0.7 of the input), and it rises later.
    """
    spec = spec_file(tmp_path / "large.toml", 30.0, 60.0)
    single, coupled = twin_plans(hot_files(tmp_path), spec, 2, 0.0)
    for i, d in enumerate(coupled.designs):
        draws = draw(d.space, coupled.seed, 0, 2)
        loops, own = loops_of(d, draws, True), loops_of(d, draws, False)
        both = fly(loops, perturbed_all(sim_params(RIG), loops), 10, coupled, log_motors=True)
        alone = fly(own, perturbed_all(sim_params(RIG), own), 10, single, log_motors=True)
        assert both.motors is not None and alone.motors is not None
        assert both.motors.min() == pytest.approx(90.0 - 3 * 50.0) and both.motors[..., :3].max() == pytest.approx(140.0)
        assert alone.motors.min() >= 40.0 - 1e-9 and alone.motors.max() <= 140.0 + 1e-9
        m_both, y_both, u_both, _ = flown(coupled, i, 2)
        m_alone, y_alone, _, _ = flown(single, i, 2)
        assert np.all(u_both[:, :9] > 50.0)  # every law still saturated through the window compared
        np.testing.assert_allclose(y_both[:, 2:9] / y_alone[:, 2:9], 0.7, rtol=5e-3)
        assert np.all(m_both[:, 0] > m_alone[:, 0] + 0.005)  # the rise time: later by at least half a sample


def test_a_coupled_noisy_flight_without_noise_or_filter_lag_flies_the_same() -> None:
    """The six-channel noise path of a coupled flight: at zero noise and t_c = 0 the estimates are the true angles."""
    _, coupled = twin_plans(MIXED, load_spec(), 6, 0.3)
    d = coupled.designs[1]
    draws = draw(d.space, coupled.seed, 0, 6)
    clean = simulate_nonlinear(coupled, [d], draws, trajectories=True)
    quiet = simulate_nonlinear(
        dataclasses.replace(coupled, noise=Noise(ImuNoise(), time_constant=0.0)), [d], draws, trajectories=True
    )
    noisy = simulate_nonlinear(dataclasses.replace(coupled, noise=Noise()), [d], draws)
    assert clean.y is not None and quiet.y is not None
    np.testing.assert_allclose(quiet.y, clean.y, rtol=0, atol=1e-12)
    assert not np.array_equal(noisy.metrics, clean.metrics)


def test_the_cli_sweeps_coupled_and_records_the_partners(tmp_path: Path) -> None:
    files = [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-lqr-ff-roll.json", EXAMPLES / "paper-pid-pitch.json"]
    out = tmp_path / "out"
    args = ["sweep", *map(str, files), "--nonlinear", "--coupled", "--samples", "12", "--seed", "4", "--out", str(out)]
    done = CliRunner().invoke(app, args)
    assert done.exit_code == 1, done.output  # the paper's PID overshoots the spec (Table 3): its yield fails the sweep
    said = " ".join(done.output.split())
    assert "coupled nonlinear sweep of 12 scenarios" in said and "paper-pid-pitch.json: yield below the 99 % threshold" in said
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "coupled nonlinear"
    partners = {d["file"]: d["partners"] for d in summary["designs"]}
    first_pitch = {"file": "paper-lqr-ff-pitch.json", "path": str(files[0])}
    roll = {"file": "paper-lqr-ff-roll.json", "path": str(files[1])}
    assert partners == {
        "paper-lqr-ff-pitch.json": {"roll": roll},
        "paper-lqr-ff-roll.json": {"pitch": first_pitch},
        "paper-pid-pitch.json": {"roll": roll},  # the first pitch file's partner, not the first pitch file
    }


def test_coupled_without_nonlinear_is_one_line_and_exit_2(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=re.escape("option: --coupled = true: expected --nonlinear as well")):
        plan_sweep(MIXED, RIG, load_spec(), SweepOptions(coupled=True))
    src = str(Path(__file__).parents[3])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH")) if p)}
    args = [str(MIXED[0]), "--coupled", "--samples", "10", "--out", str(tmp_path / "out")]
    done = subprocess.run([sys.executable, "-m", "tuner", "sweep", *args], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 2, done.stderr
    assert "option: --coupled = true: expected --nonlinear as well" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def results(engine: InProcess | DaskCluster, plan: Plan) -> list[np.ndarray]:
    """Per design, the drawn parameters and metrics of every scenario of ``plan``, run on ``engine``."""
    chunks = list(engine.map(plan, plan.chunks()))
    return [np.concatenate([np.hstack([c.params[i], c.metrics[i]]) for c in chunks]) for i in range(len(plan.designs))]


def test_dask_local_cluster_gives_the_same_coupled_results_sample_for_sample() -> None:
    single, coupled = twin_plans([MIXED[0], MIXED[2]], load_spec(), 50, 0.3, seed=3)
    here = results(InProcess(), coupled)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:  # type: ignore[no-untyped-call]
        engine = DaskCluster(cluster.scheduler_address)
        with engine:
            there = results(engine, coupled)
    for a, b in zip(here, there, strict=True):
        np.testing.assert_array_equal(a, b)
    alone = results(InProcess(), single)
    np.testing.assert_array_equal(here[0][:, :7], alone[0][:, :7])  # the same scenarios ...
    assert not np.array_equal(here[0][:, 7:], alone[0][:, 7:])  # ... flown coupled: other metrics
