"""Sweep scenarios: reproducible draws, their distributions, and the bulk ZOH against plant.models.discretise."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.stats

from plant.models import TransferFunction, discretise
from plant.rig import load_rig
from runtime.laws import LQRGains
from tuner.judge.evaluator import evaluate, gains_array
from tuner.sweep.sampling import BLOCK, Space, draw
from tuner.sweep.zoh import expm_batch, scenario_batch

RIG = load_rig("paper")


def space(
    axis: str = "pitch", spread: float = 0.3, distribution: str = "uniform", plant: TransferFunction | None = None
) -> Space:
    name, tf = RIG.nominal_model(axis)
    return Space(axis, name, plant or tf, RIG.actuator(axis), (0, 1), 0.1745, spread, distribution)  # type: ignore[arg-type]


def test_a_scenario_is_the_same_whatever_the_range_it_is_drawn_in() -> None:
    sp = space()
    whole = draw(sp, 42, 0, 3 * BLOCK + 17).table()
    pieces = np.vstack([draw(sp, 42, a, b).table() for a, b in ((0, 5), (5, BLOCK + 3), (BLOCK + 3, 3 * BLOCK + 17))])
    np.testing.assert_array_equal(whole, pieces)
    np.testing.assert_array_equal(draw(sp, 42, 2 * BLOCK - 1, 2 * BLOCK + 1).table(), whole[2 * BLOCK - 1 : 2 * BLOCK + 1])
    assert not np.array_equal(draw(sp, 43, 0, 10).table(), whole[:10])


def test_every_spread_scales_the_same_uniforms() -> None:
    """Common random numbers: factor - 1 is proportional to the spread, scenario by scenario."""
    narrow, wide = draw(space(spread=0.1), 7, 0, 500), draw(space(spread=0.4), 7, 0, 500)
    np.testing.assert_allclose((wide.gain - 1.0), 4.0 * (narrow.gain - 1.0), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(wide.delay, narrow.delay)


def test_uniform_factors_fill_one_plus_minus_spread() -> None:
    d = draw(space(spread=0.3), 1, 0, 20_000)
    for f in (d.gain, d.damping, d.stiffness, d.actuator_gain, d.actuator_tau / 0.1, d.step / 0.1745):
        assert f.min() >= 0.7 and f.max() <= 1.3
        # a uniform on [0.7, 1.3] has standard deviation 0.6 / sqrt(12)
        assert abs(f.std() - 0.6 / np.sqrt(12)) < 0.005
    assert set(np.unique(d.delay)) == {0, 1}
    assert abs(np.mean(d.delay) - 0.5) < 0.02


def test_normal_factors_are_a_normal_truncated_at_two_sigma() -> None:
    d = draw(space(spread=0.3, distribution="normal"), 1, 0, 40_000)
    reference = scipy.stats.truncnorm(-2.0, 2.0, loc=1.0, scale=0.15)
    assert d.gain.min() >= 0.7 and d.gain.max() <= 1.3
    assert abs(d.gain.std() - reference.std()) < 0.003
    assert scipy.stats.kstest(d.damping, reference.cdf).pvalue > 0.001


def test_batched_expm_matches_scipy_also_for_large_norms() -> None:
    rng = np.random.default_rng(0)
    m = rng.standard_normal((40, 4, 4)) * np.array([0.01, 1.0, 10.0, 40.0]).repeat(10)[:, None, None]
    for got, a in zip(expm_batch(m), m, strict=True):
        want = scipy.linalg.expm(a)
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-13 * np.abs(want).max())


@pytest.mark.parametrize(
    ("axis", "plant"),
    [("pitch", None), ("yaw", None), ("pitch", TransferFunction((2.0, 55.0), (1.0, 2.0, 14.0)))],
    ids=["pitch", "yaw", "pitch-with-zero"],
)
def test_bulk_zoh_equals_plant_discretise(axis: str, plant: TransferFunction | None) -> None:
    sp = space(axis, spread=0.5, plant=plant)
    d = draw(sp, 3, 0, 300)
    batch = scenario_batch(d, sp, RIG.sample_time)
    for j in (0, 17, 123, 299):
        tf = sp.plant.scaled(d.gain[j], d.damping[j] if sp.plant.order == 2 else 1.0, d.stiffness[j])
        ref = discretise(tf, sp.actuator.gain * d.actuator_gain[j], d.actuator_tau[j], RIG.sample_time, int(d.delay[j]))
        n = ref.phi.shape[0]
        np.testing.assert_allclose(batch.phi[j, :n, :n], ref.phi, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(batch.gamma[j, :n], ref.gamma, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(batch.cy[j, :n], ref.cy, rtol=1e-14)
        np.testing.assert_allclose(batch.cd[j, :n], ref.cd, rtol=1e-14)
        assert batch.delay[j] == ref.delay
        assert not batch.phi[j, n:, :].any() and not batch.gamma[j, n:].any()


def test_a_drawn_scenario_responds_as_a_hand_built_closed_loop_in_python_control() -> None:
    """Without delay and below the clamp the sampled LQR loop is LTI; build it by hand and step it with python-control.

    With ``z[k] = I[k-1]``: ``I[k] = z[k] + ki Ts (r - Cy x[k])`` and ``u[k] = (kr + ki Ts) r - (ky + ki Ts) Cy x[k]
    - kd Cd x[k] + z[k]`` (runtime.laws: the integral is updated before the demand is formed).
    """
    sp = Space("pitch", "identified", RIG.nominal_model("pitch")[1], RIG.thrust, (0,), 0.05, 0.3, "uniform")
    d = draw(sp, 11, 0, 5)
    ts = RIG.sample_time
    g = LQRGains((33.1, 7.9), 50.0, 24.1).servo(50.0)
    ev = evaluate(gains_array([g]), scenario_batch(d, sp, ts), d.step, 5.0, 0.05, trajectories=True)
    assert ev.y is not None and ev.u is not None
    for j in range(len(d)):
        tf = sp.plant.scaled(d.gain[j], d.damping[j], d.stiffness[j])
        p = discretise(tf, sp.actuator.gain * d.actuator_gain[j], d.actuator_tau[j], ts, 0)
        feedback = (g.ky + g.ki * ts) * p.cy + g.kd * p.cd
        a = np.block([[p.phi - np.outer(p.gamma, feedback), p.gamma[:, None]], [-g.ki * ts * p.cy[None, :], np.ones((1, 1))]])
        b = np.concatenate([p.gamma * (g.kr + g.ki * ts), [g.ki * ts]])
        c = np.concatenate([p.cy, [0.0]])
        loop = control.ss(a, b[:, None], c[None, :], [[0.0]], dt=ts)
        response = control.forced_response(loop, T=ev.t, U=np.full(ev.t.size, d.step[j]))
        assert np.abs(ev.u[0, j]).max() < 50.0  # below the clamp, so the loop is linear
        np.testing.assert_allclose(ev.y[0, j], np.ravel(response.outputs), rtol=0, atol=1e-12)
