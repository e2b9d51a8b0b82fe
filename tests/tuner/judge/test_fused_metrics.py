"""The evaluator's metrics, computed inside its simulation loop, against the metrics of the stored trajectories.

Two references: the step metrics of :mod:`tuner.judge.metrics` (and the search's guarded settling) on the
trajectories the same call returns, which must agree bit for bit on every pair, the serial and the threaded
path alike; and python-control's ``forced_response`` of the loop assembled independently
(:mod:`tuner.judge.reference`), scored by ``control.step_info`` and by the metrics, on pairs that do not
saturate (python-control's loop is linear), which must agree to the precision of the trajectories.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.stats import qmc

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import LQRGains, PIDGains
from tuner.design.families import family
from tuner.judge import evaluator
from tuner.judge.evaluator import evaluate, gains_array, scenario_batch
from tuner.judge.metrics import guarded_settling, step_metrics, step_metrics_batch
from tuner.judge.reference import step_response
from tuner.judge.spec import load_spec

RIG = load_rig()
SPEC = load_spec()


def _candidates(controller: str, axis: str, n: int) -> np.ndarray:
    """``n`` scrambled-Sobol law rows of a family (seeded): fast, slow, saturating and unstable ones among them."""
    fam = family(controller, axis, RIG)
    rows = fam.servo_rows(fam.from_unit(qmc.Sobol(fam.dim, seed=3).random(n)))
    return rows[np.all(np.isfinite(rows), axis=1)]


@pytest.mark.parametrize("controller, axis", [("pid", "pitch"), ("lqr-ff", "pitch"), ("pi", "yaw")])
@pytest.mark.parametrize("guard", [1.0, 0.9])
@pytest.mark.parametrize("serial", [True, False])
def test_fused_metrics_equal_the_metrics_of_the_stored_trajectories(
    controller: str, axis: str, guard: float, serial: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(evaluator, "SERIAL_STEPS", 10**12 if serial else 0)
    req = SPEC.requirements(axis)
    cases = scenarios(RIG, axis, SPEC.robustness)
    batch = scenario_batch(cases, RIG.sample_time)
    rows = _candidates(controller, axis, 32)
    ev = evaluate(rows, batch, req.step, req.horizon, req.settling_band, guard=guard, trajectories=True)
    assert ev.y is not None and ev.u is not None
    c, s, n = ev.y.shape
    ref = step_metrics_batch(ev.t, ev.y.reshape(c * s, n), ev.u.reshape(c * s, n), req.step, req.settling_band).reshape(c, s, 5)
    if guard < 1.0:
        for i in range(c):
            for j in range(s):
                ref[i, j, 1] = guarded_settling(ev.t, ev.y[i, j], req.step, req.settling_band, guard)
    bare = evaluate(rows, batch, req.step, req.horizon, req.settling_band, guard=guard)  # no trajectories stored
    np.testing.assert_array_equal(ev.metrics, ref)
    np.testing.assert_array_equal(bare.metrics, ref)
    # the set is not trivial: settled and never-settled pairs, saturating ones, guarded settling that differs
    settling = ref[..., 1]
    assert np.isfinite(settling).any() and np.isinf(settling).any()
    assert (ref[..., 4] > req.u_max).any() and (ref[..., 4] < req.u_max).any()


LAWS = [
    ("pitch", PIDGains(18.0, 50.0, 7.9, tf=0.02).servo(1e9)),
    ("pitch", LQRGains((33.1, 7.9), 50.0, 24.1).servo(1e9)),
    ("yaw", PIDGains(10.0, 50.0, 0.0).servo(1e9)),
]


@pytest.mark.parametrize("axis, law", LAWS)
def test_fused_metrics_equal_those_of_control_forced_response(axis: str, law: object) -> None:
    req = SPEC.requirements(axis)
    cases = scenarios(RIG, axis, SPEC.robustness)[::3]
    ev = evaluate(gains_array([law]), scenario_batch(cases, RIG.sample_time), req.step, req.horizon, req.settling_band)  # type: ignore[list-item]
    for j, sc in enumerate(cases):
        t, y, u = step_response(law, sc, RIG.sample_time, req.step, req.horizon)  # type: ignore[arg-type]
        ours = ev.metrics[0, j]
        theirs = step_metrics(t, y, u, req.step, req.settling_band)
        np.testing.assert_allclose(ours, [*theirs.as_dict().values()], rtol=1e-7, atol=1e-7)
        info = control.step_info(y, t, yfinal=req.step, SettlingTimeThreshold=req.settling_band, RiseTimeLimits=(0.1, 0.9))
        # step_info does not interpolate: its times are on the samples, within one period of ours
        assert abs(info["SettlingTime"] - ours[1]) <= RIG.sample_time + 1e-9
        assert abs(info["RiseTime"] - ours[0]) <= RIG.sample_time + 1e-9
        assert info["Overshoot"] == pytest.approx(ours[2], abs=1e-6)
