"""The sweep's compiled robustness judge (:mod:`tuner.sweep.robust_kernel`) against references built without it.

Margins against ``control.stability_margins`` / ``control.disk_margins`` on loops python-control builds
itself (``reference_loop``), on seeded draws of the paper rig at ±20 % and at ±60 % (where the plant's poles
come close to the unit circle); stability against the closed loop's eigenvalues; the command noise against
the Lyapunov sums of :func:`tuner.judge.loop_stability.command_noise_batch` and a direct simulation of the
noise through the loop; Åström's variance against a hand-derived case. Tolerances: margins 1e-6 relative
(the grid refinements differ, both converge to 1e-12 in log frequency), noise 1e-5 relative (the two sums
round differently: Åström's recursion and the doubling Lyapunov sum agree to 2e-8 on the attitude
loops, 1e-6 on the slow yaw-rate loop whose poles sit near z = 1).
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.optimize
from scipy import signal

from plant.rig import load_rig
from reference_loop import attitude_loop
from runtime.laws import LQRGains, PIDGains, ServoGains
from tuner.judge.evaluator import gains_array
from tuner.judge.linear_law import linear_law
from tuner.judge.loop_polynomials import variance
from tuner.judge.loop_stability import command_noise_batch
from tuner.judge.spec import load_spec
from tuner.sweep.noise import default_noise
from tuner.sweep.robust_kernel import judge_batch, loop_tables
from tuner.sweep.sampling import Space, draw
from tuner.sweep.zoh import scenario_batch

TS = 0.01
LQR = LQRGains((33.1, 7.9), 50.0).servo(50.0)
PID = PIDGains(40.0, 30.0, 8.0).servo(50.0)
NOISE = default_noise()
VAR = ((NOISE.imu.accel / NOISE.gravity) ** 2, NOISE.imu.gyro**2)


def _space(axis: str, spread: float) -> Space:
    rig = load_rig("paper")
    model, tf = rig.nominal_model(axis)
    spec = load_spec()
    return Space(axis, model, tf, rig.actuator(axis), spec.robustness.delay, spec.requirements(axis).step, spread, "uniform")


def _judged(law: ServoGains, space: Space, n: int, seed: int = 3):
    draws = draw(space, seed, 0, n)
    batch = scenario_batch(draws, space, TS)
    angle = space.axis != "yaw"
    tables = loop_tables(linear_law(law, TS), gains_array([law])[0], TS, VAR, NOISE.time_constant, angle)
    return draws, batch, judge_batch(tables, batch)


def _reference(space: Space, draws, j: int, kp: float, ki: float, kd: float) -> ct.StateSpace:
    den = np.asarray(space.plant.den, dtype=float).copy()
    den[1] *= draws.damping[j]
    den[2] *= draws.stiffness[j]
    return attitude_loop(
        np.asarray(space.plant.num, dtype=float) * draws.gain[j], den, space.actuator.gain * draws.actuator_gain[j],
        draws.actuator_tau[j], int(draws.delay[j]), kp, ki, kd, TS,
    )  # fmt: skip


@pytest.mark.parametrize("spread", [0.2, 0.6])
@pytest.mark.filterwarnings("ignore:stability_margins", "ignore:Badly conditioned")
def test_margins_agree_with_python_control_on_seeded_scenarios(spread: float) -> None:
    space = _space("pitch", spread)
    draws, _, out = _judged(LQR, space, 12)
    compared = 0
    for j in range(12):
        loop = _reference(space, draws, j, 33.1, 50.0, 7.9)
        stable = bool(np.all(np.abs(ct.poles(ct.feedback(loop, 1))) < 1))
        assert bool(out[j, 6]) == stable
        if not stable:
            assert np.all(out[j, :5] == 0.0)  # an unstable loop has no margin
            continue
        compared += 1
        gm, _pm, _sm, _w180, wc, _ws = ct.stability_margins(loop, returnall=True)
        up = [g for g in gm if g > 1]
        assert out[j, 0] == (pytest.approx(20 * np.log10(min(up)), rel=1e-6) if up else np.inf)

        # each gain crossover polished on python-control's own response (its stability_margins may interpolate)
        def gain_minus_one(w: float, loop: ct.StateSpace = loop) -> float:
            return float(abs(loop(np.exp(1j * w * TS)))) - 1.0

        crossings = [scipy.optimize.brentq(gain_minus_one, 0.99 * w0, 1.01 * w0, xtol=1e-14) for w0 in wc]
        pms = [180 + np.angle(loop(np.exp(1j * w * TS)), deg=True) for w in crossings]
        assert out[j, 2] == pytest.approx(min(pms), abs=1e-7)
        dms = [np.radians(np.remainder(p, 360)) / w * 1e3 for p, w in zip(pms, crossings, strict=True)]
        assert out[j, 3] == pytest.approx(min(dms), rel=1e-6)
        dm, _, _ = ct.disk_margins(loop, np.geomspace(1e-2, 0.999 * np.pi / TS, 100001), skew=0.0)
        assert out[j, 4] == pytest.approx(dm, abs=1e-5)
        assert out[j, 4] <= dm + 1e-9  # the refined peak: never above a grid's
    assert compared >= 6


def test_stability_agrees_with_the_closed_loops_eigenvalues() -> None:
    """A PID pushed near its gain margin, on a wide spread: some scenarios stable, some not."""
    space = _space("pitch", 0.9)
    hot = PIDGains(150.0, 30.0, 8.0).servo(50.0)
    draws, _, out = _judged(hot, space, 120)
    stable = []
    for j in range(120):
        loop = _reference(space, draws, j, 150.0, 30.0, 8.0)
        stable.append(bool(np.all(np.abs(ct.poles(ct.feedback(loop, 1))) < 1)))
    assert 0 < sum(stable) < 120
    assert list(out[:, 6] > 0.5) == stable


@pytest.mark.parametrize(("axis", "law"), [("pitch", PID), ("pitch", LQR), ("yaw", PIDGains(0.05, 0.04, 0.0).servo(50.0))])
def test_command_noise_agrees_with_the_lyapunov_sums(axis: str, law: ServoGains) -> None:
    space = _space(axis, 0.5)
    _, batch, out = _judged(law, space, 300)
    angle = axis != "yaw"
    ref = command_noise_batch(gains_array([law]), batch, VAR, NOISE.time_constant, angle=angle)[0]
    assert np.array_equal(np.isinf(ref), np.isinf(out[:, 5]))
    finite = np.isfinite(ref)
    assert finite.sum() > 200
    np.testing.assert_allclose(out[finite, 5], ref[finite], rtol=1e-5)


def test_command_noise_agrees_with_a_simulation_of_the_loop() -> None:
    """The loop's noise-to-u transfer simulated on a long seeded white-noise record: its RMS within 3 %."""
    space = _space("pitch", 0.2)
    _, batch, out = _judged(PID, space, 1)
    from tuner.judge.loop_stability import loop_batch

    a, b, cu, du = (x[0, 0] for x in loop_batch(gains_array([PID]), batch, NOISE.time_constant))
    rng = np.random.default_rng(7)
    n = 100_000
    w = rng.standard_normal((n, 2)) * np.sqrt(VAR)
    x = np.zeros(a.shape[0])
    u = np.empty(n)
    for k in range(n):
        u[k] = cu @ x + du @ w[k]
        x = a @ x + b @ w[k]
    assert np.sqrt(np.mean(u[1000:] ** 2)) == pytest.approx(out[0, 5], rel=0.03)


def test_astrom_variance_of_hand_derived_filters() -> None:
    # h_k = 0.5^k: sum 1 / (1 - 0.25) = 4/3; stable
    ok, v = variance(np.array([-0.5, 1.0]), np.array([0.0, 1.0]))
    assert ok and v == pytest.approx(4.0 / 3.0, rel=1e-14)
    # a second-order filter against its impulse response summed by scipy
    a, b = np.array([0.72, -1.5, 1.0]), np.array([0.3, -0.2, 1.0])  # ascending: z^2 - 1.5 z + 0.72 (|p| = 0.85)
    h = signal.lfilter(b[::-1], a[::-1], np.r_[1.0, np.zeros(5000)])
    ok, v = variance(a, b)
    assert ok and v == pytest.approx(float(np.sum(h**2)), rel=1e-12)
    assert not variance(np.array([-1.1, 1.0]), np.array([1.0]))[0]  # a pole at 1.1
    assert not variance(np.array([-1.0, 1.0]), np.array([1.0]))[0]  # on the circle
