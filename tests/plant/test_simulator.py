"""The nonlinear 3-DoF simulator against the paper's models and hand derivations.

Its linearisation at hover must be the rig's nominal model of each axis (Eq. 15 and Eq. 20 with the
actuators of Eq. 22-23): checked on a finite-difference Jacobian against python-control's frequency
response of the paper's printed transfer functions, and on a small step against
``control.forced_response``. The nonlinear terms are checked against Eq. 3 and ``m g r sin(theta)``
evaluated by hand.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from plant.rig import load_rig
from plant.simulator import NX, ImuNoise, SimParams, advance, dynamics, imu, rest_state, sim_params, stack

EQ_15 = ([60.0], [1.0, 3.3, 13.6])  # pitch/roll identified, theta/F
EQ_20 = ([306.0], [1.0, 1.196])  # yaw rate identified, r/tau
EQ_22 = (0.03, 0.1)  # thrust actuator gain [N/PWM], tau [s]
EQ_23 = (0.0006, 0.1)  # torque actuator gain [N m/PWM], tau [s]
TABLE_1 = {"inertia": 0.01, "damping": 0.02658, "mass": 0.780, "cg_offset": 0.02, "gravity": 9.81}
HOVER = 90.0
# DESIGN.md "Units and signs": motor i gets base + MIX[i] . (up, ur, uy)
MIX = np.array([[1.0, -1.0, 1.0], [1.0, 1.0, -1.0], [-1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]])
ROLL, PITCH, YAW_RATE = 0, 1, 5  # state indices


@pytest.fixture(scope="module")
def params() -> SimParams:
    return sim_params(load_rig("paper"))


def _paper_axis(axis: str) -> control.TransferFunction:
    num, den = EQ_20 if axis == "yaw" else EQ_15
    gain, tau = EQ_23 if axis == "yaw" else EQ_22
    return control.tf(num, den) * control.tf([gain], [tau, 1.0])


def _jacobians(params: SimParams) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of dynamics() at hover: A (NX, NX) and B (NX, 3) for (up, ur, uy)."""
    x0, u0, eps = rest_state(params, HOVER), np.full(4, HOVER), 1e-6
    a = np.zeros((NX, NX))
    for i in range(NX):
        dx = np.zeros(NX)
        dx[i] = eps
        a[:, i] = (dynamics(0.0, x0 + dx, u0, params) - dynamics(0.0, x0 - dx, u0, params)) / (2 * eps)
    b = np.zeros((NX, 3))
    for j in range(3):
        du = MIX[:, j] * eps
        b[:, j] = (dynamics(0.0, x0, u0 + du, params) - dynamics(0.0, x0, u0 - du, params)) / (2 * eps)
    return a, b


@pytest.mark.parametrize(("axis", "output", "command"), [("pitch", PITCH, 0), ("roll", ROLL, 1), ("yaw", YAW_RATE, 2)])
def test_linearisation_at_hover_is_the_papers_nominal_model(params: SimParams, axis: str, output: int, command: int) -> None:
    a, b = _jacobians(params)
    c = np.zeros((1, NX))
    c[0, output] = 1.0
    linear = control.ss(a, b[:, [command]], c, 0.0)
    paper = _paper_axis(axis)
    for w in np.logspace(-1.0, 1.5, 12):  # 0.1 .. 32 rad/s, around every pole and the loop bandwidth
        g_sim = complex(control.evalfr(linear, 1j * w))
        g_paper = complex(control.evalfr(paper, 1j * w))
        assert abs(g_sim / g_paper - 1.0) < 0.01, (axis, w)
    # and the axes are decoupled at hover: this command moves no other axis's output
    for other in {ROLL, PITCH, YAW_RATE} - {output}:
        c_other = np.zeros((1, NX))
        c_other[0, other] = 1.0
        assert abs(complex(control.evalfr(control.ss(a, b[:, [command]], c_other, 0.0), 2j))) < 1e-9


def test_small_open_loop_step_matches_control_forced_response(params: SimParams) -> None:
    up, ts = 0.01, 0.01  # PWM (tiny: sin(theta) = theta), s
    t = np.arange(0.0, 4.0 + ts / 2, ts)
    motors = HOVER + MIX[:, 0] * up
    x = rest_state(params, HOVER)
    theta = []
    for _ in t:
        theta.append(x[PITCH])
        x = advance(x, motors, params, ts)
    expected = control.forced_response(_paper_axis("pitch"), t, np.full_like(t, up)).outputs
    np.testing.assert_allclose(theta, expected, atol=0.01 * np.max(np.abs(expected)))


def test_first_principles_parameters_are_table_1() -> None:
    p = sim_params(load_rig("paper"), "first-principles")
    t1 = TABLE_1
    assert p.inertia_pitch == pytest.approx(t1["inertia"], rel=1e-12)
    assert p.damping_pitch == pytest.approx(t1["damping"], rel=1e-12)
    assert p.restoring_pitch == pytest.approx(t1["mass"] * t1["gravity"] * t1["cg_offset"], rel=1e-12)


def test_yaw_inertia_and_damping_follow_from_eq_19_and_eq_20(params: SimParams) -> None:
    # Eq. 19: r/tau = (1/I_z) / (s + b/I_z) = 306 / (s + 1.196)
    assert params.inertia_yaw == pytest.approx(1.0 / 306.0, rel=1e-12)
    assert params.damping_yaw == pytest.approx(1.196 / 306.0, rel=1e-12)


def test_restoring_torque_is_m_g_r_sin_theta(params: SimParams) -> None:
    theta = math.radians(60.0)
    x = rest_state(params, HOVER)
    x[PITCH] = theta
    q_dot = dynamics(0.0, x, np.full(4, HOVER), params)[4]
    assert q_dot == pytest.approx(-params.restoring_pitch * math.sin(theta) / params.inertia_pitch, rel=1e-12)
    assert abs(q_dot) < 0.9 * params.restoring_pitch * theta / params.inertia_pitch  # not the linear k theta


def test_euler_coupling_terms_of_eq_3_are_kept(params: SimParams) -> None:
    x = rest_state(params, HOVER)
    p, q, r = 0.3, -0.2, 0.5  # rad/s
    x[3:6] = (p, q, r)
    d = dynamics(0.0, x, np.full(4, HOVER), params)
    ix, iy, iz = params.inertia_roll, params.inertia_pitch, params.inertia_yaw
    assert d[3] == pytest.approx(((iy - iz) * q * r - params.damping_roll * p) / ix, rel=1e-12)
    assert d[4] == pytest.approx(((iz - ix) * p * r - params.damping_pitch * q) / iy, rel=1e-12)
    assert d[5] == pytest.approx(((ix - iy) * p * q - params.damping_yaw * r) / iz, rel=1e-12)


def test_motor_commands_saturate_at_0_and_180(params: SimParams) -> None:
    x = rest_state(params, HOVER)
    over = dynamics(0.0, x, np.array([250.0, -40.0, 90.0, 90.0]), params)
    at_limits = dynamics(0.0, x, np.array([180.0, 0.0, 90.0, 90.0]), params)
    np.testing.assert_array_equal(over, at_limits)
    # each motor's thrust heads for k_F (m - hover) with the time constant of Eq. 22
    assert over[6] == pytest.approx(EQ_22[0] * (180.0 - HOVER) / EQ_22[1], rel=1e-12)


def test_batched_scenarios_step_exactly_as_one_at_a_time(params: SimParams) -> None:
    scenarios = [
        params,
        dataclasses.replace(params, damping_pitch=2 * params.damping_pitch),
        dataclasses.replace(params, thrust_tau=0.15),
    ]
    motors = HOVER + MIX @ np.array([3.0, -2.0, 1.0])
    xb = rest_state(stack(scenarios), HOVER, shape=(3,))
    singles = [rest_state(p, HOVER) for p in scenarios]
    for _ in range(50):
        xb = advance(xb, np.tile(motors, (3, 1)), stack(scenarios), 0.01)
        singles = [advance(x, motors, p, 0.01) for x, p in zip(singles, scenarios, strict=True)]
    np.testing.assert_allclose(xb, np.stack(singles), rtol=0, atol=1e-13)
    assert not np.allclose(xb[0], xb[1])  # the scenarios did differ


def test_imu_reads_gravity_in_frd_and_adds_the_noise_asked_for(params: SimParams) -> None:
    phi, theta, g = 0.2, -0.3, 9.81
    x = rest_state(params, HOVER)
    x[0], x[1], x[3:6] = phi, theta, (0.1, 0.2, 0.3)
    accel, gyro = imu(x, params)
    expected = g * np.array([math.sin(theta), -math.sin(phi) * math.cos(theta), -math.cos(phi) * math.cos(theta)])
    np.testing.assert_allclose(accel, expected, rtol=1e-12)
    np.testing.assert_allclose(gyro, (0.1, 0.2, 0.3))
    many = np.tile(x, (20000, 1))
    noisy_a, noisy_g = imu(many, params, ImuNoise(accel=0.05, gyro=0.002, gyro_bias=(0.01, 0.0, 0.0)), np.random.default_rng(1))
    assert np.std(noisy_a[:, 0]) == pytest.approx(0.05, rel=0.05)
    assert np.std(noisy_g[:, 2]) == pytest.approx(0.002, rel=0.05)
    assert np.mean(noisy_g[:, 0]) == pytest.approx(0.1 + 0.01, abs=1e-4)
