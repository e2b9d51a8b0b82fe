"""The control laws: Eq. 28 from the PID law and the model, the single-rig and batch paths agree, anti-windup and clamp.

The continuous closed loop is built with python-control from the law's structure (Eq. 24-26); the
discrete law is read off :func:`runtime.laws.servo_step` itself, by probing it as a black box.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from numpy.typing import NDArray

from plant.models import DiscretePlant
from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from runtime.laws import LawState, LQRGains, PIDGains, ServoGains, servo_step, step
from tuner.judge.evaluator import evaluate, scenario_batch

FloatArray = NDArray[np.float64]

EQ_14 = ((63.6,), (1.0, 2.66, 15.3))  # theta(s)/F(s)
ACTUATOR_GAIN = 0.03  # Eq. 26: the actuator approximated by its gain
B0 = EQ_14[0][0] * ACTUATOR_GAIN  # 1.908, printed as 1.9 in Eq. 27-28
TS = 0.01  # s


def eq_28(kp: float, ki: float, kd: float, b0: float = B0) -> FloatArray:
    """Coefficients of s^3 + (2.66 + b0 kd) s^2 + (15.3 + b0 kp) s + b0 ki (Eq. 28)."""
    return np.array([1.0, 2.66 + b0 * kd, 15.3 + b0 * kp, b0 * ki])


def plant_with_rate(tf: control.TransferFunction, dt: float | None = None) -> control.StateSpace:
    """Plant with outputs [y, ydot]; ydot = C A x since the plant is strictly proper with relative degree >= 2."""
    ss = control.ss(tf)
    a, b, c = np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C)
    assert np.allclose(c @ b, 0.0)
    cont = control.ss(a, b, np.vstack((c, c @ a)), np.zeros((2, 1)), inputs="u", outputs=["y", "ydot"])
    return cont if dt is None else control.c2d(cont, dt, "zoh")


@pytest.mark.parametrize("seed", range(5))
def test_eq_28_from_the_pid_law_and_the_model(seed: int) -> None:
    rng = np.random.default_rng(seed)
    kp, ki, kd = rng.uniform(0.5, 40.0), rng.uniform(0.5, 80.0), rng.uniform(0.1, 15.0)
    plant = plant_with_rate(ACTUATOR_GAIN * control.tf(list(EQ_14[0]), list(EQ_14[1])))
    pi = control.tf([kp, ki], [1.0, 0.0], inputs="e", outputs="u_pi")  # kp + ki/s on the error
    rate = control.tf([kd], [1.0], inputs="ydot", outputs="u_d")  # -kd s on the measurement
    error = control.summing_junction(inputs=["r", "-y"], output="e")
    law = control.summing_junction(inputs=["u_pi", "-u_d"], output="u")
    loop = control.interconnect([plant, pi, rate, error, law], inputs="r", outputs="y")
    char = np.real(np.poly(loop.poles()))
    np.testing.assert_allclose(char, eq_28(kp, ki, kd), rtol=1e-9)
    # The paper prints 1.908 as 1.9: hold the printed polynomial to that rounding, (1.908 - 1.9)/1.9 < 0.43 %.
    np.testing.assert_allclose(char, eq_28(kp, ki, kd, b0=1.9), rtol=0.0043)


def law_matrix(gains: ServoGains, ts: float) -> FloatArray:
    """The law's linear recursion, read off servo_step: [u, I', D'] = L @ [I, D, y, ydot, r] (unsaturated)."""
    columns = []
    for unit in np.eye(5):
        u, _, integral, derivative = servo_step(
            gains.kr, gains.ky, gains.ki, gains.kd, gains.tf, gains.u_max, ts, *map(float, unit)
        )  # fmt: skip
        columns.append((u, integral, derivative))
    m = np.array(columns).T
    # servo_step is linear where it does not saturate: check on a random point before relying on it.
    z = np.random.default_rng(0).normal(size=5)
    u, _, integral, derivative = servo_step(gains.kr, gains.ky, gains.ki, gains.kd, gains.tf, gains.u_max, ts, *map(float, z))
    np.testing.assert_allclose(m @ z, (u, integral, derivative), rtol=1e-12)
    return m


def discrete_loop_poles(gains: ServoGains, delay: int, tau: float, ts: float) -> NDArray[np.complex128]:
    """Poles [1/s] of the discrete law closing the ZOH loop, as ln(z)/Ts, dominant three first."""
    law = law_matrix(gains, ts)
    plant = plant_with_rate(control.tf([ACTUATOR_GAIN], [tau, 1.0]) * control.tf(list(EQ_14[0]), list(EQ_14[1])), ts)
    ad, bd, cd = np.asarray(plant.A), np.asarray(plant.B)[:, 0], np.asarray(plant.C)
    n = ad.shape[0]
    size = n + 2 + delay
    # Closed-loop state [x, I, D, u[k-1]] (the last only with one sample of delay), reference zero.
    law_in = np.zeros((5, size))
    law_in[0, n], law_in[1, n + 1] = 1.0, 1.0
    law_in[2:4, :n] = cd
    u_row = law[0] @ law_in
    m = np.zeros((size, size))
    m[:n, :n] = ad
    if delay:
        m[:n, n + 2] = bd
        m[n + 2] = u_row
    else:
        m[:n] += np.outer(bd, u_row)
    m[n] = law[1] @ law_in
    m[n + 1] = law[2] @ law_in
    z = np.linalg.eigvals(m).astype(complex)
    # Without a derivative filter D carries no memory (a = 0): its eigenvalue is exactly 0.
    s = np.log(z[np.abs(z) > 1e-12]) / ts
    return np.asarray(s[np.argsort(np.abs(s))][:3], dtype=np.complex128)


@pytest.mark.parametrize("delay", [0, 1])
def test_discrete_pid_law_converges_to_eq_28(delay: int) -> None:
    kp, ki, kd = 18.0, 50.0, 7.9
    want = np.sort_complex(np.roots(eq_28(kp, ki, kd)))
    gains = PIDGains(kp, ki, kd).servo(1e12)
    errors = []
    for ts in (1e-3, 1e-4, 1e-5):  # actuator tau = Ts: Eq. 26's constant gain in the limit
        got = np.sort_complex(discrete_loop_poles(gains, delay, ts, ts))
        errors.append(np.max(np.abs(got - want) / np.abs(want)))
    assert errors[-1] < 5e-4
    assert errors[2] < errors[1] / 5 < errors[0] / 25  # first-order convergence in Ts and tau


def simulate_single(gains: ServoGains, plant: DiscretePlant, r: float, n: int) -> dict[str, list[float]]:
    """The runtime path: pure-Python floats, one :func:`runtime.laws.step` per sample, a FIFO for the delay."""
    phi = plant.phi.tolist()
    gamma = plant.gamma.tolist()
    cy = plant.cy.tolist()
    cd = plant.cd.tolist()
    x = [0.0] * len(gamma)
    pending = [0.0] * plant.delay
    state = LawState()
    keys = ("y", "e", "demand", "u", "applied", "integral", "derivative", "saturated")
    out: dict[str, list[float]] = {k: [] for k in keys}
    for _ in range(n):
        y = sum(c * xi for c, xi in zip(cy, x, strict=True))
        ydot = sum(c * xi for c, xi in zip(cd, x, strict=True))
        law_out, state = step(gains, state, y, ydot, r, plant.sample_time)
        pending.append(law_out.u)
        applied = pending.pop(0)
        x = [sum(p * xi for p, xi in zip(row, x, strict=True)) + g * applied for row, g in zip(phi, gamma, strict=True)]
        values = (y, r - y, law_out.demand, law_out.u, applied, state.integral, state.derivative, float(law_out.saturated))
        for key, value in zip(keys, values, strict=True):
            out[key].append(value)
    return out


RIG = load_rig()
PITCH = scenarios(RIG, "pitch")
YAW = scenarios(RIG, "yaw")
U_MAX = 50.0
CASES = [
    # (name, gains, scenario, reference)
    ("pid paper", PIDGains(18.0, 50.0, 7.9).servo(U_MAX), PITCH[0], 0.17),
    ("pid filtered fp delay0", PIDGains(18.0, 50.0, 7.9, 0.02).servo(U_MAX), PITCH[1], 0.17),
    ("pid saturating gains", PIDGains(400.0, 900.0, 40.0, 0.01).servo(U_MAX), PITCH[7], 0.2),
    ("pid saturating step", PIDGains(18.0, 50.0, 7.9).servo(U_MAX), PITCH[40], 3.5),
    ("pi yaw", PIDGains(10.0, 50.0, 0.0).servo(U_MAX), YAW[0], 0.52),
    ("pi yaw saturating", PIDGains(200.0, 400.0, 0.0).servo(U_MAX), YAW[5], 1.0),
    ("lqr paper", LQRGains((33.1, 7.9), 50.0).servo(U_MAX), PITCH[0], 0.17),
    ("lqr saturating step", LQRGains((33.1, 7.9), 50.0).servo(U_MAX), PITCH[12], 8.0),  # a linear plant: only r·gains matters
    ("lqr-ff paper", LQRGains((33.1, 7.9), 50.0, 24.1).servo(U_MAX), PITCH[0], 0.17),
    ("lqr-ff saturating", LQRGains((330.0, 40.0), 800.0, 300.0).servo(U_MAX), PITCH[3], 0.3),
    ("lqr-ff yaw", LQRGains((2.0,), 40.0, 8.0).servo(U_MAX), YAW[2], 0.52),
]


@pytest.mark.parametrize(("name", "gains", "scenario", "r"), CASES, ids=[c[0] for c in CASES])
def test_single_rig_and_batch_paths_agree(name: str, gains: ServoGains, scenario: Scenario, r: float) -> None:
    horizon = 4.0
    n = round(horizon / TS) + 1
    single = simulate_single(gains, scenario.discrete(TS), r, n)
    ev = evaluate([gains], scenario_batch([scenario], TS), r, horizon, trajectories=True)
    assert ev.y is not None and ev.u is not None
    np.testing.assert_allclose(ev.y[0, 0], single["y"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ev.u[0, 0], single["demand"], rtol=0, atol=1e-9 * max(1.0, max(map(abs, single["demand"]))))
    # The clamp: the command never exceeds u_max, and reports every sample where it acted.
    u = np.array(single["u"])
    demand = np.array(single["demand"])
    assert ("saturating" in name) == bool(np.any(np.abs(demand) > gains.u_max))
    assert np.all(np.abs(u) <= gains.u_max)
    assert np.all(np.abs(np.array(single["applied"])) <= gains.u_max)
    np.testing.assert_array_equal(np.array(single["saturated"], bool), np.abs(demand) > gains.u_max)
    np.testing.assert_array_equal(u, np.clip(demand, -gains.u_max, gains.u_max))


@pytest.mark.parametrize(
    ("gains", "scenario", "r"), [c[1:] for c in CASES if "saturating" in c[0]], ids=[c[0] for c in CASES if "saturating" in c[0]]
)
def test_integrator_holds_while_saturated_in_the_direction_of_e(gains: ServoGains, scenario: Scenario, r: float) -> None:
    run = simulate_single(gains, scenario.discrete(TS), r, 401)
    y, e, integral, derivative = (np.array(run[k]) for k in ("y", "e", "integral", "derivative"))
    previous = np.concatenate(([0.0], integral[:-1]))
    # The demand the new error would give if it were integrated (the reported demand is after the hold).
    tentative = gains.kr * r - gains.ky * y + previous + gains.ki * TS * e + derivative
    winding = ((tentative > gains.u_max) & (e > 0)) | ((tentative < -gains.u_max) & (e < 0))
    assert winding.sum() >= 5, "the case must saturate"
    np.testing.assert_array_equal(integral[winding], previous[winding])
    # Where it does not hold, it integrates ki Ts e (Eq. 24, forward sum).
    free = ~winding
    np.testing.assert_allclose(integral[free], previous[free] + gains.ki * TS * e[free], rtol=1e-12, atol=1e-15)


def test_anti_windup_by_hand() -> None:
    pi = ServoGains(kr=100.0, ky=100.0, ki=10.0, kd=0.0, tf=0.0, u_max=50.0)
    # Saturated high with e = 1 > 0: the integrator holds at 5, the demand is 100 + 5, the output 50.
    out, state = step(pi, LawState(integral=5.0), y=0.0, ydot=0.0, r=1.0, sample_time=0.01)
    assert (out.u, out.demand, out.saturated, state.integral) == (50.0, 105.0, True, 5.0)
    # Saturated low with e = -1 < 0: holds too.
    out, state = step(pi, LawState(integral=5.0), y=2.0, ydot=0.0, r=1.0, sample_time=0.01)
    assert (out.u, out.demand, state.integral) == (-50.0, -95.0, 5.0)
    # Saturated high by the feedforward while e < 0: integrating unwinds, so it integrates.
    ff = ServoGains(kr=200.0, ky=10.0, ki=10.0, kd=0.0, tf=0.0, u_max=50.0)
    out, state = step(ff, LawState(), y=1.5, ydot=0.0, r=1.0, sample_time=0.01)
    assert state.integral == pytest.approx(10.0 * 0.01 * -0.5, rel=1e-15)
    assert out.u == 50.0 and out.demand == pytest.approx(200.0 - 15.0 - 0.05, rel=1e-15)
    # Unsaturated: I += ki Ts e, u = kp e + I.
    out, state = step(pi, LawState(integral=1.0), y=0.9, ydot=0.0, r=1.0, sample_time=0.01)
    assert state.integral == pytest.approx(1.0 + 10.0 * 0.01 * 0.1, rel=1e-15)
    assert out.u == pytest.approx(100.0 * 0.1 + state.integral, rel=1e-14) and not out.saturated


def test_derivative_filter_by_hand() -> None:
    # D = a D - (1 - a) kd ydot with a = tf/(tf + Ts): tf = 0.03, Ts = 0.01 gives a = 0.75.
    gains = PIDGains(kp=0.0, ki=0.0, kd=4.0, tf=0.03).servo(1e9)
    _, state = step(gains, LawState(derivative=2.0), y=0.0, ydot=1.0, r=0.0, sample_time=0.01)
    assert state.derivative == pytest.approx(0.75 * 2.0 - 0.25 * 4.0, rel=1e-15)
    unfiltered = PIDGains(kp=0.0, ki=0.0, kd=4.0).servo(1e9)
    out, state = step(unfiltered, LawState(derivative=2.0), y=0.0, ydot=1.0, r=0.0, sample_time=0.01)
    assert state.derivative == -4.0 and out.u == -4.0


def test_canonical_forms() -> None:
    assert PIDGains(18.0, 50.0, 7.9, 0.02).servo(50.0) == ServoGains(18.0, 18.0, 50.0, 7.9, 0.02, 50.0)
    assert LQRGains((33.1, 7.9), 50.0).servo(50.0) == ServoGains(0.0, 33.1, 50.0, 7.9, 0.0, 50.0)
    assert LQRGains((33.1, 7.9), 50.0, 24.1).servo(40.0) == ServoGains(24.1, 33.1, 50.0, 7.9, 0.0, 40.0)
    assert LQRGains((2.0,), 40.0, 8.0).servo(50.0) == ServoGains(8.0, 2.0, 40.0, 0.0, 0.0, 50.0)


def test_lqr_law_is_minus_k_x_plus_ki_xi() -> None:
    # u = -K x + kI xi with xi += Ts (r - y): after one sample from rest with y = 0.1, ydot = 0.2, r = 0.3.
    gains = LQRGains((33.1, 7.9), 50.0, 24.1).servo(1e9)
    out, _ = step(gains, LawState(), y=0.1, ydot=0.2, r=0.3, sample_time=0.01)
    xi = 0.01 * (0.3 - 0.1)
    assert out.u == pytest.approx(-33.1 * 0.1 - 7.9 * 0.2 + 50.0 * xi + 24.1 * 0.3, rel=1e-14)
