"""The complementary filter integrates Euler rates: body rates converted at the estimate (runtime.estimator.euler_rates).

Outside facts: plant.simulator's kinematics (its ``dynamics`` gives the Euler angle rates of a
state) and its IMU model; the hand-derived steady turn of a tilted body.
"""

from __future__ import annotations

import math

import numpy as np

from plant.rig import load_rig
from plant.simulator import NX, dynamics, imu, sim_params
from runtime.estimator import TIME_CONSTANT, Attitude, blend, euler_rates, filter_step

PARAMS = sim_params(load_rig("paper"))
TS = 0.01
PHI = math.radians(10.0)
R = 1.0  # body yaw rate [rad/s]


def steady_turn() -> np.ndarray:
    """phi = 10 deg, theta = 0, r = 1 rad/s, with the q that holds the angles: a level yaw turn of the tilted body.

    Hand-derived: theta_dot = q cos(phi) - r sin(phi) = 0 gives q = r tan(phi); phi_dot = p + (...) tan(0) = p = 0.
    """
    x = np.zeros(NX)
    x[0] = PHI
    x[3:6] = (0.0, R * math.tan(PHI), R)
    return x


def test_the_steady_turn_is_steady_in_the_simulators_kinematics() -> None:
    d = dynamics(0.0, steady_turn(), np.zeros(4), PARAMS)
    np.testing.assert_allclose(d[0:2], 0.0, atol=1e-12)  # roll and pitch hold
    assert math.isclose(float(d[2]), R / math.cos(PHI), rel_tol=1e-12)  # psi_dot = r / cos(phi)


def test_euler_rates_are_the_simulators_kinematics() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        x = np.zeros(NX)
        x[0:2] = rng.uniform(-0.7, 0.7, 2)
        x[3:6] = rng.uniform(-2.0, 2.0, 3)
        expected = dynamics(0.0, x, np.zeros(4), PARAMS)[0:3]
        got = euler_rates(float(x[0]), float(x[1]), float(x[3]), float(x[4]), float(x[5]))
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    assert euler_rates(0.0, 0.0, 0.1, 0.2, 0.3) == (0.1, 0.2, 0.3)  # Eq. 5: the identity at zero tilt


def fly_filter(euler: bool, seconds: float = 5.0) -> Attitude:
    """The filter fed the simulator's IMU in the steady turn; ``euler=False``: body rates integrated as Euler rates."""
    accel, gyro = imu(steady_turn(), PARAMS)
    a = (float(accel[0]), float(accel[1]), float(accel[2]))
    w = (float(gyro[0]), float(gyro[1]), float(gyro[2]))
    state = filter_step(None, a, w, TS)
    for _ in range(round(seconds / TS)):
        if euler:
            state = filter_step(state, a, w, TS)
        else:  # the defect: gyro p, q straight into Eq. 1
            state = Attitude(
                roll=blend(state.roll, w[0], math.atan2(-a[1], -a[2]), TIME_CONSTANT, TS),
                pitch=blend(state.pitch, w[1], math.atan2(a[0], math.hypot(a[1], a[2])), TIME_CONSTANT, TS),
            )
    return state


def test_the_filter_converges_to_the_true_angles_in_a_tilted_turn() -> None:
    good = fly_filter(euler=True)
    assert abs(good.roll - PHI) < 1e-9 and abs(good.pitch) < 1e-9
    # With body rates the pitch estimate settles t_c q (1 - ...) away: about 0.5 s * 0.176 rad/s = 5 deg.
    bad = fly_filter(euler=False)
    assert abs(bad.pitch) > math.radians(4.0)
    assert math.isclose(bad.pitch, TIME_CONSTANT * R * math.tan(PHI), rel_tol=0.05)
