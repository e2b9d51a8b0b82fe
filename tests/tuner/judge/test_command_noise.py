"""Command noise (tuner.judge.command_noise): a hand-derived case, and seeded simulations of the runtime's laws with IMU noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.models import DiscretePlant
from plant.rig import load_rig
from plant.simulator import ImuNoise
from plant.uncertainty import nominal_scenario
from runtime.estimator import accel_attitude, filter_step
from runtime.laws import ServoGains, servo_step
from runtime.mpc import JUDGE_SETTINGS, MpcGains, MpcLaw
from runtime.mpc_model import MpcTuning
from support import REPO
from tuner.gainfile import load_gain_file
from tuner.judge.command_noise import command_noise
from tuner.judge.mpc_twin import prediction_model
from tuner.sweep.noise import Noise

RIG = load_rig("paper")
TS = RIG.sample_time
NOISE = Noise(ImuNoise(accel=0.2, gyro=0.005), time_constant=0.5, gravity=9.81)


def test_a_proportional_law_on_a_plant_that_does_not_move_has_the_filtered_noise_of_an_ar1_process() -> None:
    # No plant output: the estimate is e[k] = a e[k-1] + a Ts n_g + (1 - a) n_a, an AR(1) process, and u = -ky e.
    plant = DiscretePlant(np.eye(2) * 0.5, np.array([0.0, 1.0]), np.zeros(2), np.zeros(2), 1, TS)
    ky = 7.0
    law = ServoGains(kr=0.0, ky=ky, ki=0.0, kd=0.0, tf=0.0, u_max=50.0)
    a = 0.5 / (0.5 + TS)
    sa, sg = 0.2 / 9.81, 0.005
    var = (a**2 * TS**2 * sg**2 + (1 - a) ** 2 * sa**2) / (1 - a**2)
    assert command_noise(law, [plant], True, NOISE)[0] == pytest.approx(ky * math.sqrt(var), rel=1e-9)


def _simulated_rms(step_law, plant: DiscretePlant, n: int, seed: int) -> float:
    """RMS of u at rest with the IMU noise on the nonlinear accelerometer model, through runtime.estimator.filter_step."""
    rng = np.random.default_rng(seed)
    x = np.zeros(plant.phi.shape[0])
    ring = [0.0] * (plant.delay + 1)
    state = None
    us = np.empty(n)
    for k in range(n):
        theta, rate = float(plant.cy @ x), float(plant.cd @ x)
        na = rng.standard_normal(3) * 0.2
        gyro = rate + 0.005 * rng.standard_normal()
        accel = (9.81 * math.sin(theta) + na[0], na[1], -9.81 * math.cos(theta) + na[2])  # FRD specific force, pitch
        state = filter_step(state, accel, (0.0, gyro, 0.0), TS, 0.5)
        us[k] = step_law(state.pitch, gyro)
        ring = [us[k], *ring[:-1]]
        x = plant.phi @ x + plant.gamma * ring[plant.delay]
    assert accel_attitude((0.0, 0.0, -9.81)).pitch == 0.0
    return float(np.sqrt(np.mean(us[n // 10 :] ** 2)))


def test_the_paper_lqr_ff_command_noise_agrees_with_a_seeded_simulation_of_the_runtime_law() -> None:
    law = load_gain_file(REPO / "tuner" / "examples" / "paper-lqr-ff-pitch.json").servo()
    assert isinstance(law, ServoGains)
    plant = nominal_scenario(RIG, "pitch").discrete(TS)
    st = {"i": 0.0, "d": 0.0}

    def step(y: float, ydot: float) -> float:
        _, demand, st["i"], st["d"] = servo_step(
            law.kr, law.ky, law.ki, law.kd, law.tf, law.u_max, TS, st["i"], st["d"], y, ydot, 0.0
        )
        return demand

    simulated = _simulated_rms(step, plant, 60_000, seed=1)
    analytic = command_noise(law, [plant], True, NOISE)[0]
    assert analytic == pytest.approx(simulated, rel=0.06)


def test_the_mpc_command_noise_agrees_with_the_runtime_mpc_on_osqp() -> None:
    model = prediction_model(RIG, "pitch")
    tuning = MpcTuning(q_y=1e4, q_v=1e2, r_u=0.05, r_du=0.01, horizon=20, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=1.0, sigma_d=0.1)
    gains = MpcGains(model, tuning, RIG.u_max)
    runtime = MpcLaw(model, tuning, RIG.u_max, TS, settings=dict(JUDGE_SETTINGS))
    plant = nominal_scenario(RIG, "pitch").discrete(TS)
    simulated = _simulated_rms(lambda y, ydot: runtime.step(y, ydot, 0.0).demand, plant, 20_000, seed=2)
    assert runtime.counters["interior"] == 20_000  # the noise never reaches the box: the unconstrained law ran throughout
    analytic = command_noise(gains, [plant], True, NOISE)[0]
    assert analytic == pytest.approx(simulated, rel=0.1)


def test_an_unstable_loop_has_infinite_command_noise() -> None:
    plant = nominal_scenario(RIG, "pitch").discrete(TS)
    law = ServoGains(kr=-500.0, ky=-500.0, ki=0.0, kd=0.0, tf=0.0, u_max=50.0)  # positive feedback
    assert math.isinf(command_noise(law, [plant], True, NOISE)[0])


def test_the_batched_loops_agree_with_the_one_tick_reading_on_every_vertex() -> None:
    from plant.uncertainty import scenarios
    from tuner.judge.command_noise import loop_matrices
    from tuner.judge.evaluator import gains_array, scenario_batch
    from tuner.judge.loop_stability import command_noise_batch, spectral_radius
    from tuner.judge.spec import load_spec

    cases = scenarios(RIG, "pitch", load_spec().robustness)
    batch = scenario_batch(cases, TS)
    laws = [load_gain_file(REPO / "tuner" / "examples" / f"paper-{n}-pitch.json").servo() for n in ("pid", "lqr", "lqr-ff")]
    rows = gains_array(laws)
    rho = spectral_radius(rows, batch, 0.5)
    rms = command_noise_batch(rows, batch, ((0.2 / 9.81) ** 2, 0.005**2), 0.5)
    for c, law in enumerate(laws):
        plants = [s.discrete(TS) for s in cases]
        ref = [max(abs(np.linalg.eigvals(loop_matrices(law, p, True, 0.5)[0]))) for p in plants]
        np.testing.assert_allclose(rho[c], ref, rtol=1e-9)
        np.testing.assert_allclose(rms[c], command_noise(law, plants, True, NOISE), rtol=1e-7)


def test_a_spec_sets_command_noise_or_leaves_it_unrequired() -> None:
    from plant.errors import InputError
    from tuner.judge.spec import load_spec, spec_from_text

    assert load_spec().requirements("pitch").command_noise == 2.5
    text = (REPO / "tuner" / "specs" / "paper.toml").read_text()
    # a spec that leaves it out takes the paper spec's (issue 23: a spec file states what it changes); inf is none
    without = "\n".join(line for line in text.splitlines() if not line.startswith("command_noise"))
    assert spec_from_text(without, "old").requirements("pitch").command_noise == 2.5
    unrequired = text.replace("command_noise = 2.5 ", "command_noise = inf ", 1)
    assert math.isinf(spec_from_text(unrequired, "off").requirements("pitch").command_noise)
    with pytest.raises(InputError) as err:
        spec_from_text(text.replace("command_noise = 2.5\n", "command_noise = -1.0\n", 1), "bad.toml")
    assert "command_noise" in str(err.value) and "positive" in str(err.value)


def _cascade(stages: int, pole: float, gain: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``stages`` first-order lags (pole ``pole`` each) in cascade, ``gain`` between stages, both noises into the first,
    the output the sum of the stages: stable (spectral radius ``pole``) and far from normal."""
    a = pole * np.eye(stages) + gain * np.eye(stages, k=1)
    b = np.zeros((stages, 2))
    b[-1] = (1.0, 0.5)
    return a, b, np.ones((1, stages)), np.zeros((1, 2))


def test_a_stable_loop_whose_krylov_reduction_is_unstable_has_the_noise_of_its_full_lyapunov_solution() -> None:
    # Issue 19: restricting A to a numerical basis of [B, AB, A^2 B, ...] called a stable loop unstable (spectral
    # radius 0.986 full, 1.009 reduced). This cascade is such a loop: every pole is 0.98, and the matrix that reduction
    # leaves has an eigenvalue of magnitude 1.009 (a chain of equal poles is defective: rounding in the change of basis
    # moves its eigenvalues by far more than itself).
    from tuner.judge.command_noise import stationary_rms

    a, b, c, d = _cascade(9, 0.98, 2.0)
    blocks = [b]
    for _ in range(1, 9):
        blocks.append(a @ blocks[-1])
    basis, sv, _ = np.linalg.svd(np.hstack(blocks), full_matrices=False)
    q = basis[:, sv > 1e-10 * sv[0]]
    assert max(abs(np.linalg.eigvals(q.T @ a @ q))) > 1.0  # the reduction that was wrong
    w = np.diag([0.3, 0.7])
    p, ak = np.zeros((9, 9)), np.eye(9)
    for _ in range(5000):  # the covariance's own series, sum_k A^k B W B' A'^k, term by term (0.98^5000 ~ 1e-44)
        p += ak @ b @ w @ b.T @ ak.T
        ak = a @ ak
    assert stationary_rms([(a, b, c, d)], w)[0] == pytest.approx(math.sqrt(float((c @ p @ c.T)[0, 0])), rel=1e-9)


def test_the_stationary_rms_agrees_with_a_seeded_simulation_of_the_loop() -> None:
    from tuner.judge.command_noise import stationary_rms

    a, b, c, d = _cascade(4, 0.8, 2.0)
    rng = np.random.default_rng(7)
    w = np.diag([0.3, 0.7])
    noise = rng.standard_normal((200_000, 2)) * np.sqrt(np.diag(w))
    x, out = np.zeros(4), np.empty(noise.shape[0])
    for k, wk in enumerate(noise):
        out[k] = float((c @ x + d @ wk)[0])
        x = a @ x + b @ wk
    assert stationary_rms([(a, b, c, d)], w)[0] == pytest.approx(float(np.sqrt(np.mean(out[1000:] ** 2))), rel=0.03)


def test_a_mode_the_noise_never_reaches_does_not_count_and_one_it_reaches_does() -> None:
    # A PID law with ki = 0 keeps an integrator (a mode at 1) that the noise never drives: its noise is that of the
    # loop without it. The same mode driven by the noise makes the RMS infinite.
    from tuner.judge.command_noise import stationary_rms

    a, b, c, d = _cascade(3, 0.5, 1.0)
    big = np.zeros((4, 4))
    big[:3, :3], big[3, 3] = a, 1.0
    big[0, 3] = 2.0  # the integrator feeds the loop, but nothing feeds it
    w = np.eye(2)
    reached = np.vstack((b, [[0.0, 1.0]]))
    unreached = np.vstack((b, [[0.0, 0.0]]))
    c4 = np.hstack((c, [[1.0]]))
    rms = stationary_rms([(big, unreached, c4, d), (big, reached, c4, d), (a, b, c, d)], w)
    assert rms[0] == pytest.approx(rms[2], rel=1e-12) and math.isinf(rms[1])
