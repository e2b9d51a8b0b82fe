"""Axis models against the paper's printed numbers (Eq. 13-15, 20, 22-23) and python-control's own forms.

The continuous augmented model is checked against ``control.tf`` products and its ZOH form against
``control.c2d``, both implementations independent of :mod:`plant.models`.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from plant.errors import InputError
from plant.models import TransferFunction, augmented_state_space, discretise, first_principles_pitch
from plant.rig import load_rig

TABLE_1 = {  # paper Table 1, SI
    "inertia": 0.01,
    "damping": 0.02658,
    "mass": 0.780,
    "cg_offset": 0.02,
    "arm": 0.225,
    "arm_angle": 0.785,
    "gravity": 9.81,
}
EQ_14 = ((63.6,), (1.0, 2.66, 15.3))  # theta(s)/F(s) as printed
EQ_15 = ((60.0,), (1.0, 3.3, 13.6))
EQ_15_POLES = (complex(-1.65, 3.2981), complex(-1.65, -3.2981))  # §3.1.1, "-1.6500 ± 3.2981i"
EQ_20 = ((306.0,), (1.0, 1.196))
THRUST = (0.03, 0.1)  # Eq. 22: gain [N/PWM], tau [s]
TORQUE = (0.0006, 0.1)  # Eq. 23: gain [N m/PWM], tau [s]
TS = 0.01  # s


def test_first_principles_model_of_table_1_is_eq_14() -> None:
    tf = first_principles_pitch(**TABLE_1)
    assert tf.den[0] == 1.0
    # The paper prints two decimals for the denominator: match to half a unit of the last digit.
    assert abs(tf.den[1] - EQ_14[1][1]) < 0.005
    assert abs(tf.den[2] - EQ_14[1][2]) < 0.05
    # 4 R cos(alpha)/I with alpha = 0.785 rad is 63.66; the printed 63.6 comes from alpha = 45 deg
    # exactly (63.64), which Table 1 rounds to 0.785 rad. Hold both to one unit of the last digit.
    assert abs(tf.num[0] - EQ_14[0][0]) < 0.1
    exact = first_principles_pitch(**{**TABLE_1, "arm_angle": math.pi / 4})
    assert round(exact.num[0], 1) == EQ_14[0][0]


def test_eq_13_structure_scales_as_the_physics_says() -> None:
    base = first_principles_pitch(**TABLE_1)
    heavier = first_principles_pitch(**{**TABLE_1, "inertia": 0.02})
    np.testing.assert_allclose(heavier.num[0], base.num[0] / 2, rtol=1e-15)
    np.testing.assert_allclose(heavier.den[1:], np.array(base.den[1:]) / 2, rtol=1e-15)
    inverted = first_principles_pitch(**{**TABLE_1, "cg_offset": -0.02})
    assert inverted.poles().real.max() > 0  # CG above the pivot: open-loop unstable


def test_identified_pitch_poles_are_the_papers() -> None:
    rig_model = load_rig("paper").models["pitch"]["identified"]
    for poles in (np.roots(EQ_15[1]), rig_model.poles()):
        got = sorted(poles, key=lambda p: p.imag)
        want = sorted(EQ_15_POLES, key=lambda p: p.imag)
        np.testing.assert_allclose(got, want, atol=5e-5)  # the paper prints 4 decimals


def test_yaw_model_pole() -> None:
    tf = TransferFunction.checked(list(EQ_20[0]), list(EQ_20[1]), "test", "models.yaw.identified")
    np.testing.assert_allclose(tf.poles(), [-1.196], rtol=1e-15)
    assert tf.gain == 306.0


def test_checked_normalises_to_monic() -> None:
    tf = TransferFunction.checked([120.0], [2.0, 6.6, 27.2], "f.toml", "models.pitch.identified")
    assert tf == TransferFunction((60.0,), (1.0, 3.3, 13.6))


@pytest.mark.parametrize(
    ("num", "den", "field"),
    [
        ([1.0, 0.0, 1.0], [1.0, 3.3, 13.6], "models.pitch.identified.num"),  # improper
        ([1.0, 2.0], [1.0, 3.0], "models.pitch.identified.num"),  # biproper, not strictly proper
        ([0.0], [1.0, 3.3, 13.6], "models.pitch.identified.num"),  # zero numerator
        ([60.0], [0.0, 3.3, 13.6], "models.pitch.identified.den"),
        ([60.0], [1.0, 2.0, 3.0, 4.0], "models.pitch.identified.den"),  # beyond second order
        ([60.0], [], "models.pitch.identified.den"),
        ([60.0], [1.0, "x"], "models.pitch.identified.den"),
        ([math.nan], [1.0, 1.0], "models.pitch.identified.num"),
    ],
)
def test_bad_transfer_function_names_the_field(num: list[object], den: list[object], field: str) -> None:
    with pytest.raises(InputError) as info:
        TransferFunction.checked(num, den, "rig.toml", "models.pitch.identified")
    assert info.value.field == field
    assert info.value.source == "rig.toml"
    assert "rig.toml" in str(info.value) and field in str(info.value)


def test_scaled_moves_the_named_coefficients() -> None:
    tf = TransferFunction((60.0,), (1.0, 3.3, 13.6)).scaled(gain=1.2, damping=0.8, stiffness=1.2)
    np.testing.assert_allclose(tf.num, (72.0,), rtol=1e-15)
    np.testing.assert_allclose(tf.den, (1.0, 2.64, 16.32), rtol=1e-15)
    yaw = TransferFunction((306.0,), (1.0, 1.196)).scaled(gain=0.8, stiffness=1.2)
    np.testing.assert_allclose(yaw.num, (244.8,), rtol=1e-15)
    np.testing.assert_allclose(yaw.den, (1.0, 1.4352), rtol=1e-15)


def _actuated(model: tuple[tuple[float, ...], tuple[float, ...]], actuator: tuple[float, float]) -> control.TransferFunction:
    """Actuator k/(tau s + 1) in series with the plant, by python-control."""
    gain, tau = actuator
    return control.tf([gain], [tau, 1.0]) * control.tf(list(model[0]), list(model[1]))


@pytest.mark.parametrize(("model", "actuator"), [(EQ_15, THRUST), (EQ_14, THRUST), (EQ_20, TORQUE), (EQ_15, (0.03, 0.05))])
def test_augmented_state_space_is_actuator_times_plant(
    model: tuple[tuple[float, ...], tuple[float, ...]], actuator: tuple[float, float]
) -> None:
    a, b, cy, cd = augmented_state_space(TransferFunction(*model), *actuator)
    want = _actuated(model, actuator)
    rate = control.tf([1.0, 0.0], [1.0]) * want
    got_y = control.ss(a, b.reshape(-1, 1), cy.reshape(1, -1), 0.0)
    got_rate = control.ss(a, b.reshape(-1, 1), cd.reshape(1, -1), 0.0)
    for s in (0.3j, 1.0 + 2.0j, 7.0j, -0.5 + 10.0j, 40.0j):
        np.testing.assert_allclose(got_y(s), want(s), rtol=1e-12)
        np.testing.assert_allclose(got_rate(s), rate(s), rtol=1e-12)
    # The state ends in the actuator force, whose pole is -1/tau.
    assert a[-1, -1] == pytest.approx(-1.0 / actuator[1], rel=1e-15)


@pytest.mark.parametrize(("model", "actuator"), [(EQ_15, THRUST), (EQ_14, THRUST), (EQ_20, TORQUE)])
def test_discretise_matches_control_c2d(
    model: tuple[tuple[float, ...], tuple[float, ...]], actuator: tuple[float, float]
) -> None:
    d = discretise(TransferFunction(*model), *actuator, TS, 1)
    assert d.delay == 1 and d.sample_time == TS  # the delay is carried, applied by the loop
    n = 400
    u = np.random.default_rng(7).uniform(-50.0, 50.0, n)
    sysd = control.c2d(_actuated(model, actuator), TS, "zoh")
    want = np.asarray(control.forced_response(sysd, np.arange(n) * TS, u).outputs)
    rate = control.c2d(control.tf([1.0, 0.0], [1.0]) * _actuated(model, actuator), TS, "zoh")
    want_rate = np.asarray(control.forced_response(rate, np.arange(n) * TS, u).outputs)
    x = np.zeros(d.phi.shape[0])
    y, ydot = np.empty(n), np.empty(n)
    for k in range(n):
        y[k], ydot[k] = d.cy @ x, d.cd @ x
        x = d.phi @ x + d.gamma * u[k]
    np.testing.assert_allclose(y, want, rtol=0, atol=1e-9 * np.abs(want).max())
    np.testing.assert_allclose(ydot, want_rate, rtol=0, atol=1e-9 * np.abs(want_rate).max())
