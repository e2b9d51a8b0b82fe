"""Stability margins of the sampled loop against python-control, on a loop the test builds itself.

The reference loop: the paper's identified pitch model (Eq. 15) times the actuator lag (Eq. 22),
ZOH-discretised by ``control.c2d``, outputs [theta, theta_dot]; the LQR of §4.3.1 (K = [33.1, 7.9],
kI = 50) written as a discrete controller from the law's equations (integrate first); one sample of
computational delay; the loop broken at the actuator input. ``control.stability_margins`` and
``control.disk_margins`` (skew 0) judge it.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.optimize

from plant.rig import load_rig
from plant.uncertainty import nominal_scenario, scenarios
from runtime.laws import LQRGains, PIDGains
from tuner.judge.linear_law import linear_law
from tuner.judge.margins import loop_margins

TS = 0.01


def _reference_loop(kp: float, ki: float, kd: float, delay: int) -> ct.StateSpace:
    """L(z) of u = -(kp + ki Ts z/(z-1)) theta - kd theta_dot on the ZOH plant, built with python-control only."""
    s = ct.tf("s")
    plant = ct.ss(60.0 / (s**2 + 3.3 * s + 13.6) * 0.03 / (0.1 * s + 1.0))
    # outputs theta and theta_dot = C A x (the plant has relative degree 3, so C B = 0)
    both = ct.ss(plant.A, plant.B, np.vstack((plant.C, plant.C @ plant.A)), np.zeros((2, 1)))
    p = ct.c2d(both, TS, "zoh")
    z = ct.tf([1.0, 0.0], [1.0], TS)
    pi_part = ct.ss(kp + ki * TS * z / (z - 1))
    # -K P with u = -(kp + ki Ts z/(z-1)) theta - kd theta_dot; kept in state space: a polynomial form of this loop
    # loses digits near z = 1 (1e-4 relative at 1 rad/s), where its poles cluster
    loop = pi_part * p[0, 0] + kd * p[1, 0]
    return loop * ct.ss(z ** (-delay)) if delay else loop


def _ours(gains, delay: int):
    rig = load_rig("paper")
    sc = nominal_scenario(rig, "pitch")
    plant = sc.discrete(TS)
    plant = type(plant)(plant.phi, plant.gamma, plant.cy, plant.cd, delay, TS)
    return loop_margins(linear_law(gains, TS), [plant])


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.filterwarnings("ignore:stability_margins", "ignore:Badly conditioned")
def test_paper_lqr_margins_agree_with_python_control(delay: int) -> None:
    m = _ours(LQRGains((33.1, 7.9), 50.0).servo(50.0), delay)
    loop = _reference_loop(33.1, 50.0, 7.9, delay)
    gm, pm, _sm, _w180, wc, _ws = ct.stability_margins(loop, returnall=True)
    assert m.stable[0] and bool(ct.isdtime(loop))
    assert np.all(np.abs(ct.poles(ct.feedback(loop, 1))) < 1)  # the reference loop is stable too
    upper = min(g for g in gm if g > 1)
    assert 10 ** (m.gain_margin_upper_db[0] / 20) == pytest.approx(upper, rel=1e-6)
    assert m.gain_margin_lower_db[0] == np.inf and not any(0 < g < 1 for g in gm)
    assert m.phase_margin_deg[0] == pytest.approx(min(pm), abs=1e-6)
    # delay margin: the smallest PM_i / w_i over the gain crossovers, in ms
    assert m.delay_margin_ms[0] == pytest.approx(min(np.radians(np.remainder(pm, 360)) / wc) * 1e3, rel=1e-6)
    # disk margin: python-control evaluates on the grid it is given; a dense one around our peak, and ours
    w = np.concatenate((np.geomspace(1e-2, 0.999 * np.pi / TS, 20001), m.disk_freq[0] * (1 + np.linspace(-1e-3, 1e-3, 2001))))
    dm, _dgm, _dpm = ct.disk_margins(loop, np.sort(w), skew=0.0)
    assert m.disk_margin[0] == pytest.approx(dm, abs=1e-6)
    assert m.disk_margin[0] <= dm + 1e-9  # ours is the refined peak: never above a grid's


@pytest.mark.filterwarnings("ignore:stability_margins", "ignore:Badly conditioned")
def test_pid_margins_agree_with_python_control() -> None:
    m = _ours(PIDGains(40.0, 30.0, 8.0).servo(50.0), 1)
    loop = _reference_loop(40.0, 30.0, 8.0, 1)
    gm, pm, _sm, _w180, wc, _ws = ct.stability_margins(loop, returnall=True)
    assert 10 ** (m.gain_margin_upper_db[0] / 20) == pytest.approx(min(g for g in gm if g > 1), rel=1e-6)
    # stability_margins falls back to its interpolated FRD method on this loop ("chance of numerical inaccuracy"
    # in the polynomial one), good to ~1e-6 deg here; the crossing polished on python-control's own response decides
    assert m.phase_margin_deg[0] == pytest.approx(min(pm), abs=1e-5)
    w0 = scipy.optimize.brentq(lambda w: abs(loop(np.exp(1j * w * TS))) - 1, 0.99 * wc[0], 1.01 * wc[0], xtol=1e-14)
    assert m.phase_margin_deg[0] == pytest.approx(180 + np.angle(loop(np.exp(1j * w0 * TS)), deg=True), abs=1e-9)
    dm, _, _ = ct.disk_margins(loop, np.geomspace(1e-2, 0.999 * np.pi / TS, 200001), skew=0.0)
    assert m.disk_margin[0] == pytest.approx(dm, abs=1e-6)


def test_delay_margin_is_the_extra_delay_the_loop_survives() -> None:
    """A loop with k more samples of delay is stable while k Ts is below the delay margin, and unstable past it."""
    gains = LQRGains((33.1, 7.9), 50.0).servo(50.0)
    dm = _ours(gains, 0).delay_margin_ms[0] / 1e3
    loop = _reference_loop(33.1, 50.0, 7.9, 0)
    z = ct.tf([1.0, 0.0], [1.0], TS)
    below, above = int(np.floor(dm / TS)), int(np.ceil(dm / TS))
    assert np.abs(ct.poles(ct.feedback(loop * z ** (-below), 1))).max() < 1
    assert np.abs(ct.poles(ct.feedback(loop * z ** (-above), 1))).max() > 1


def test_an_unstable_scenario_has_no_margin() -> None:
    """(Its cost is measured in benchmarks/sweep_robustness.py, not timed here.)"""
    rig = load_rig("paper")
    plants = [c.discrete(TS) for c in scenarios(rig, "pitch")]
    hot = PIDGains(400.0, 30.0, 8.0).servo(50.0)  # kp far past the gain margin
    m = loop_margins(linear_law(hot, TS), plants)
    assert not m.stable.any()
    assert np.all(m.disk_margin == 0) and np.all(m.phase_margin_deg == 0)
