"""The robust-ff law: the runtime's tick against its compiled twin, and hand-derived facts of its two degrees of freedom.

- on the nominal plant (the law's own model) the tracking error stays zero, so the command is the
  feedforward itself: ``r f[k]`` for k < N, then ``r / G`` (module docstring of :mod:`runtime.robust_ff`);
- about rest (r = 0) the law is the MPC's unconstrained law of the same model and weights, so the margins,
  command noise and torque step judged through the MPC's linear law are this law's;
- the twin's commands equal :class:`runtime.robust_ff.RobustFfLaw`'s to 1e-9 on vertices with delay 0 and 1,
  with the clamp active;
- a reference that changes twice is the superposition of two steps (the FIR form).
"""

from __future__ import annotations

import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from runtime.mpc_model import MpcTuning, build
from runtime.robust_ff import RobustFfGains, RobustFfLaw, fir_taps
from tuner.judge.evaluator import scenario_batch
from tuner.judge.mpc_twin import prediction_model
from tuner.judge.robust_ff_twin import evaluate_robust_ff

RIG = load_rig()
TS = RIG.sample_time
R = np.radians(10.0)
MODEL = prediction_model(RIG, "pitch")
TUNING = MpcTuning(q_y=1e4, q_v=250.0, r_u=1.0, r_du=0.25, horizon=1, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=30.0, sigma_d=0.7)
PITCH = scenarios(RIG, "pitch")
INV_GAIN = build(MODEL, TUNING, RIG.u_max, TS).inv_gain
# a table with structure: a push, a brake, then the DC inverse (PWM/rad), 30 samples
TABLE = tuple(float(v) for v in np.concatenate((np.full(8, 200.0), np.full(6, -80.0), np.full(16, INV_GAIN))))


def run(law: RobustFfLaw, scenario: Scenario, references: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Commands and outputs of the sampled loop under ``law`` for the reference sequence given."""
    d = scenario.discrete(TS)
    x = np.zeros(d.phi.shape[0])
    n = references.shape[0]
    us, ys = np.empty(n), np.empty(n)
    law.reset()
    for k in range(n):
        ys[k] = float(d.cy @ x)
        us[k] = law.step(ys[k], float(d.cd @ x), float(references[k])).u
        x = d.phi @ x + d.gamma * (us[k - d.delay] if k >= d.delay else 0.0)
    return us, ys


def test_on_the_nominal_plant_the_command_is_the_feedforward() -> None:
    law = RobustFfGains(MODEL, TUNING, RIG.u_max, TABLE).law(TS)
    us, _ = run(law, PITCH[0], np.full(120, R))
    expected = R * np.concatenate((np.array(TABLE), np.full(120 - len(TABLE), INV_GAIN)))
    np.testing.assert_allclose(us, expected, rtol=0, atol=1e-9)


def test_about_rest_it_is_the_mpc_unconstrained_law() -> None:
    from runtime.mpc import MpcGains

    wide = 1e6  # PWM: neither law's clamp nor the MPC's box binds, so the MPC takes its interior path
    ours = RobustFfGains(MODEL, TUNING, wide, TABLE).law(TS)
    mpc = MpcGains(MODEL, MpcTuning(**{**TUNING.__dict__, "horizon": 20}), wide).law(TS)
    rng = np.random.default_rng(19)
    for y, ydot in rng.normal(0.0, [0.05, 0.3], size=(200, 2)):  # any measurements, the reference at rest (r = 0)
        a, b = ours.step(float(y), float(ydot), 0.0), mpc.step(float(y), float(ydot), 0.0)
        assert a.u == pytest.approx(b.u, abs=1e-6)  # K from the Riccati gain, the MPC's from its QP's first row
    assert mpc.counters["interior"] == 200


@pytest.mark.parametrize("index", [0, 3, 20, 41, 64])
def test_twin_equals_runtime_law_to_1e_9(index: int) -> None:
    small = 12.0  # PWM: a clamp that binds on the push of the table
    gains = RobustFfGains(MODEL, TUNING, small, TABLE)
    sc = PITCH[index]
    us, _ = run(gains.law(TS), sc, np.full(301, R))
    ev = evaluate_robust_ff([gains], scenario_batch([sc], TS), R, 3.0, trajectories=True)
    assert ev.command is not None
    assert np.abs(us).max() == pytest.approx(small)  # the clamp was active
    np.testing.assert_allclose(ev.command[0, 0], us, rtol=0, atol=1e-9)


def test_two_reference_changes_superpose() -> None:
    gains = RobustFfGains(MODEL, TUNING, 1e6, TABLE)
    refs = np.concatenate((np.zeros(5), np.full(40, R), np.full(80, -0.5 * R)))
    both, _ = run(gains.law(TS), PITCH[20], refs)
    first, _ = run(gains.law(TS), PITCH[20], np.concatenate((np.zeros(5), np.full(120, R))))
    second, _ = run(gains.law(TS), PITCH[20], np.concatenate((np.zeros(45), np.full(80, -1.5 * R))))
    np.testing.assert_allclose(both, first + second, rtol=0, atol=1e-9)


def test_fir_taps_of_a_step_give_the_table_then_the_dc_inverse() -> None:
    taps = fir_taps(np.array(TABLE), INV_GAIN)
    assert taps.shape == (len(TABLE) + 1,)
    np.testing.assert_allclose(np.cumsum(taps)[:-1], TABLE, atol=1e-12)
    assert np.sum(taps) == pytest.approx(INV_GAIN)


def test_a_bad_table_is_refused_naming_the_field() -> None:
    with pytest.raises(InputError) as err:
        RobustFfLaw(RobustFfGains(MODEL, TUNING, RIG.u_max, (1.0, float("nan"))), TS)
    assert err.value.field == "feedforward"
