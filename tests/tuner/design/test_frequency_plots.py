"""The design's frequency and push plots draw what the judge judged (issue 23): the loop by the margins' own kernel,
checked against python-control, the disk-margin circle hand-derived, the torque-step responses the judge scores; and
a design job writes <axis>-loop.png and <axis>-disturbance.png."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import LQRGains, PIDGains
from tuner.design.loop_plot import disk_circle
from tuner.judge.disturbance import input_per_torque, reject, trajectories
from tuner.judge.evaluator import scenario_batch
from tuner.judge.linear_law import linear_law
from tuner.judge.loop_frequency import loop_response
from tuner.judge.margins import Plants, loop_margins
from tuner.judge.spec import load_spec

TS = 0.01


def _reference_loop(case, law) -> ct.StateSpace:  # type: ignore[no-untyped-def]
    """``-K P z^-D`` built with python-control alone from the vertex's numbers (Eq. 15 or 13-14, Eq. 22)."""
    num, den = case.plant.num, case.plant.den
    s = ct.tf("s")
    p = ct.ss(num[0] / (s**2 + den[1] * s + den[2]) * case.actuator.gain / (case.actuator.tau * s + 1.0))
    both = ct.c2d(ct.ss(p.A, p.B, np.vstack((p.C, p.C @ p.A)), np.zeros((2, 1))), TS, "zoh")
    if case.delay:
        both = both * ct.ss(ct.tf([1.0, 0.0], [1.0], TS) ** -case.delay)
    k = ct.ss(law.a, law.b, law.c[None, :], law.d[None, :], TS)
    return -(k * both)


@pytest.mark.parametrize("gains", [LQRGains((33.1, 7.9), 50.0), PIDGains(4.0, 3.0, 0.6, 0.02)])
def test_the_plotted_loop_is_python_controls_and_passes_through_the_judges_margins(gains) -> None:  # type: ignore[no-untyped-def]
    rig, spec = load_rig("paper"), load_spec()
    cases = scenarios(rig, "pitch", spec.robustness)
    batch = scenario_batch(cases, TS)
    law = linear_law(gains.servo(50.0), TS)
    m = loop_margins(law, batch)
    worst = int(np.argmin(m.disk_margin))  # the scenario the plot draws
    p = Plants.of(batch)
    w = np.geomspace(0.05, math.pi / TS, 400)[:-1]
    ours = loop_response(law, p.phi[worst], p.gamma[worst], p.cm[worst], int(p.delay[worst]), TS, w)
    theirs = np.asarray(_reference_loop(cases[worst], law).frequency_response(w).complex).ravel()
    assert np.allclose(ours, theirs, rtol=1e-8, atol=1e-10)
    # the marks: |L| = 1 at the phase margin's frequency and 180 + arg L there is the margin; -20 log|L| at the
    # phase crossover is the gain margin; the disk margin is 1 / max |S - 1/2| on a dense grid (an upper bound)
    at = loop_response(law, p.phi[worst], p.gamma[worst], p.cm[worst], int(p.delay[worst]), TS,
                       np.array([m.phase_freq[worst], m.gain_freq[worst]]))  # fmt: skip
    assert abs(at[0]) == pytest.approx(1.0, abs=1e-9)
    assert 180.0 + math.degrees(np.angle(at[0])) == pytest.approx(m.phase_margin_deg[worst], abs=1e-6)
    assert -20 * math.log10(abs(at[1])) == pytest.approx(m.gain_margin_upper_db[worst], abs=1e-6)
    dense = np.geomspace(0.05, 0.9999 * math.pi / TS, 20001)
    lw = loop_response(law, p.phi[worst], p.gamma[worst], p.cm[worst], int(p.delay[worst]), TS, dense)
    assert 1.0 / np.max(np.abs(1.0 / (1.0 + lw) - 0.5)) == pytest.approx(m.disk_margin[worst], rel=1e-3)


@pytest.mark.parametrize("alpha", [0.2, 0.5, 1.0, 1.5])
def test_the_disk_circle_is_where_the_disk_margin_is_reached(alpha: float) -> None:
    """On the circle |S - 1/2| = 1/alpha exactly, S = 1/(1 + L) (hand-derived: |L - 1| = (2/alpha)|L + 1|); -1 inside."""
    c, r = disk_circle(alpha)
    for th in np.linspace(0, 2 * math.pi, 13):
        lv = complex(c + r * math.cos(th), r * math.sin(th))
        assert abs(1.0 / (1.0 + lv) - 0.5) == pytest.approx(1.0 / alpha, rel=1e-12)
    assert abs(-1.0 - c) < r


def test_the_plotted_push_responses_are_the_ones_the_judge_scores() -> None:
    rig, spec = load_rig("paper"), load_spec()
    req = spec.requirements("pitch")
    cases = scenarios(rig, "pitch", spec.robustness)
    gains = LQRGains((33.1, 7.9), 50.0).servo(50.0)
    per = input_per_torque(rig, "pitch")
    band = req.settling_band * req.step
    scored = reject(gains, cases, TS, req.disturbance_torque, per, band, req.horizon)
    t, y, u = trajectories(gains, cases, TS, req.disturbance_torque, per, req.horizon)
    assert y.shape == u.shape == (len(cases), t.size) and t[1] - t[0] == pytest.approx(TS)
    assert np.array_equal(np.abs(y).max(axis=1), scored.peak)
    assert np.array_equal(np.abs(u).max(axis=1), scored.peak_u)
    # the loop ends holding the torque: the demand settles on the command that cancels it (F_d / k_actuator, Eq. 22)
    assert u[0, -1] == pytest.approx(-req.disturbance_torque * per / rig.actuator("pitch").gain, rel=1e-3)
