"""Step metrics against ``control.step_info`` on random settling responses, a hand-derived case, responses that never settle."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.optimize import brentq

from tuner.judge.metrics import METRICS, guarded_settling, step_metrics, step_metrics_batch
from tuner.judge.spec import load_spec
from tuner.judge.verdict import margins, passes

FloatArray = NDArray[np.float64]


def settling_case(
    wn: float, zeta: float, pole: float | None, zero: float | None, band: float, n: int, stretch: float, r: float
) -> tuple[FloatArray, FloatArray, float, float]:
    """(t, y, r, band): ``n`` samples of the step response of a stable 2nd/3rd-order system with unit DC gain.

    ``wn`` [rad/s] and ``zeta`` set the complex pair; ``pole`` and ``zero`` (multiples of ``wn``, or None)
    add a real pole and a minimum-phase zero. The horizon is ``stretch`` (> 1) times the continuous
    settling time into the band, or into ±10 % if the band is wider, so every sampled response ends
    inside the band and above 90 % of r whatever the sampling: a response that stays short of 90 %
    (a slow creep inside a wide band) has no rise time in ``control.step_info``, which raises on it.
    """
    den = np.array([1.0, 2 * zeta * wn, wn**2])
    num = np.array([wn**2])
    if pole is not None:  # a third, real pole
        p = wn * pole
        den, num = np.polymul(den, [1.0, p]), num * p
    if zero is not None:  # a minimum-phase zero: more overshoot, or a slow creep when it is near the real pole
        z = wn * zero
        num = np.polymul(num, [1.0 / z, 1.0])
    system = control.tf(num.tolist(), den.tolist())
    # Continuous settling time into the band (at most ±10 %: above 90 % for good), on a fine grid long
    # enough for e^-40 of the slowest mode.
    fine = np.linspace(0.0, 40.0 / np.min(np.abs(np.roots(den).real)), 4001)
    outside = np.nonzero(np.abs(np.asarray(control.step_response(system, fine).outputs) - 1.0) >= min(band, 0.1))[0]
    settled = fine[outside[-1] + 1] if outside.size else fine[1]
    dt = settled * stretch / (n - 1)
    t = np.arange(n) * dt
    y = r * np.asarray(control.step_response(system, t).outputs, dtype=float)
    return t, y, r, band


@st.composite
def settling_responses(draw: st.DrawFn) -> tuple[FloatArray, FloatArray, float, float]:
    """A random :func:`settling_case`."""
    return settling_case(
        wn=draw(st.floats(0.3, 30.0)),
        zeta=draw(st.floats(0.1, 2.5)),
        pole=draw(st.floats(0.2, 5.0)) if draw(st.booleans()) else None,
        zero=draw(st.floats(0.3, 10.0)) if draw(st.booleans()) else None,
        band=draw(st.floats(0.01, 0.15)),
        n=draw(st.integers(40, 3000)),
        stretch=draw(st.floats(1.3, 4.0)),
        r=draw(st.floats(0.01, 10.0)) * draw(st.sampled_from((-1.0, 1.0))),
    )


def test_a_slow_creep_inside_a_wide_band_is_still_a_case_both_sides_define() -> None:
    # A zero at 1.5 times the real pole leaves a third of the step to a slow creep, e^(-0.2 t): the
    # response enters ±15 % at about 4 s, still short of 90 %, where control.step_info has no rise time
    # (it indexes the first sample at 90 % and raises IndexError). Every drawn case must reach 90 %.
    t, y, r, _ = settling_case(wn=1.0, zeta=0.7, pole=0.2, zero=0.3, band=0.15, n=400, stretch=1.3, r=1.0)
    assert np.max(y / r) >= 0.9
    control.step_info(y, t, yfinal=r, SettlingTimeThreshold=0.15, RiseTimeLimits=(0.1, 0.9))


@settings(max_examples=250, deadline=None)
@given(settling_responses())
def test_step_metrics_agree_with_control_step_info(case: tuple[FloatArray, FloatArray, float, float]) -> None:
    t, y, r, band = case
    u = np.random.default_rng(len(t)).normal(size=t.size)
    m = step_metrics(t, y, u, r, band)
    info = control.step_info(y, t, yfinal=r, SettlingTimeThreshold=band, RiseTimeLimits=(0.1, 0.9))
    dt = t[1] - t[0]
    # step_info reports sample instants, the metrics interpolate between them: one sample apart at most.
    assert abs(m.rise_time - info["RiseTime"]) <= dt * (1 + 1e-9)
    assert abs(m.settling_time - info["SettlingTime"]) <= dt * (1 + 1e-9)
    assert abs(m.overshoot - info["Overshoot"]) <= 1e-9
    final = t[-1] - t <= 0.5  # the last half second
    assert m.steady_state_error == pytest.approx(abs(r - y[final].mean()) / abs(r) * 100.0, rel=1e-9, abs=1e-12)
    assert m.peak_u == np.abs(u).max()


def test_first_order_response_by_hand() -> None:
    # 1 - exp(-t) reaches 10 % at ln(10/9), 90 % at ln 10 (rise ln 9) and enters ±5 % at ln 20.
    dt = 0.01
    t = np.arange(0.0, 8.0 + dt / 2, dt)
    m = step_metrics(t, 1.0 - np.exp(-t), np.zeros_like(t), 1.0, 0.05)
    # Linear interpolation misplaces a crossing by at most dt²/8 · |y''|/|y'| = dt²/8 here (y'' = -y').
    tol = dt**2 / 8 * math.exp(dt)
    assert abs(m.rise_time - math.log(9.0)) <= 2 * tol
    assert abs(m.settling_time - math.log(20.0)) <= tol
    assert m.overshoot == 0.0
    assert m.steady_state_error == pytest.approx(100.0 * np.exp(-t[t[-1] - t <= 0.5]).mean(), rel=1e-9)


def test_step_metrics_of_a_negative_step_mirror_the_positive() -> None:
    t = np.linspace(0.0, 6.0, 601)
    y = 1.0 - np.exp(-1.2 * t) * (np.cos(3.0 * t) + 0.4 * np.sin(3.0 * t))
    up = step_metrics(t, 0.3 * y, 10.0 * y, 0.3)
    down = step_metrics(t, -0.3 * y, -10.0 * y, -0.3)
    assert up == down and up.overshoot > 0


REQ = load_spec().requirements("pitch")


@pytest.mark.parametrize(
    "shape",
    [
        lambda t: 1.0 - np.cos(2.0 * np.pi * t),  # sustained oscillation about the reference
        lambda t: t / 2.0,  # a ramp: through the band and out
        lambda t: 0.9 * (1.0 - np.exp(-3.0 * t)),  # settles, but 10 % short of the reference
    ],
    ids=["oscillation", "ramp", "settles-short"],
)
def test_a_response_that_never_settles_has_inf_settling_and_fails(shape: object) -> None:
    t = np.arange(0.0, REQ.horizon + 0.005, 0.01)
    y = REQ.step * shape(t)  # type: ignore[operator]
    m = step_metrics(t, y, np.zeros_like(t), REQ.step, REQ.settling_band)
    assert m.settling_time == math.inf
    assert not passes(np.array([getattr(m, k) for k in METRICS]), REQ)


@pytest.mark.parametrize("level", [0.5, 0.0, -0.3], ids=["stalls-at-half", "never-moves", "goes-the-wrong-way"])
def test_never_rising_has_inf_rise_time(level: float) -> None:
    t = np.linspace(0.0, 5.0, 501)
    m = step_metrics(t, level * (1 - np.exp(-t)), np.zeros_like(t), 1.0)
    assert m.rise_time == math.inf and m.settling_time == math.inf  # inf, not nan: a verdict can be drawn
    assert not passes(np.array([getattr(m, k) for k in METRICS]), REQ)


def test_settling_inside_a_wide_band_without_reaching_90_percent_by_hand() -> None:
    # 0.88 (1 - exp(-t)) never reaches 90 % (rise inf) but enters a ±15 % band at 0.85, when
    # exp(-t) = 0.03 / 0.88: settling ln(0.88 / 0.03). control.step_info has no rise time here (the
    # case the random comparison above leaves out), so it is checked by hand.
    dt = 0.01
    t = np.arange(0.0, 10.0 + dt / 2, dt)
    m = step_metrics(t, 0.88 * (1.0 - np.exp(-t)), np.zeros_like(t), 1.0, 0.15)
    assert m.rise_time == math.inf
    assert abs(m.settling_time - math.log(0.88 / 0.03)) <= dt**2 / 8 * math.exp(dt)  # as in the first-order case
    assert m.overshoot == 0.0
    assert m.steady_state_error == pytest.approx(100.0 * (1.0 - 0.88 * (1.0 - np.exp(-t[t[-1] - t <= 0.5]))).mean(), rel=1e-9)
    assert not passes(np.array([getattr(m, k) for k in METRICS]), REQ)


def test_batch_equals_single() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 5.0, 501)
    responses, efforts, refs = [], [], []
    for _ in range(40):
        zeta, wn, r = rng.uniform(0.1, 1.5), rng.uniform(1.0, 10.0), rng.choice((-1.0, 1.0)) * rng.uniform(0.05, 2.0)
        y = r * np.asarray(control.step_response(control.tf([wn**2], [1.0, 2 * zeta * wn, wn**2]), t).outputs)
        responses.append(y)
        efforts.append(rng.normal(size=t.size))
        refs.append(r)
    batch = step_metrics_batch(t, np.array(responses), np.array(efforts), np.array(refs), 0.05)
    assert batch.shape == (40, len(METRICS))
    for row, y, u, r in zip(batch, responses, efforts, refs, strict=True):
        single = step_metrics(t, y, u, r, 0.05)
        np.testing.assert_array_equal(row, [getattr(single, k) for k in METRICS])
    # A scalar reference broadcasts.
    same = step_metrics_batch(t, np.array(responses), np.array(efforts), 0.5, 0.05)
    np.testing.assert_array_equal(same[0], list(step_metrics(t, responses[0], efforts[0], 0.5).as_dict().values()))


def test_bad_shapes_and_zero_reference() -> None:
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match="reference"):
        step_metrics(t, t, t, 0.0)
    with pytest.raises(ValueError):
        step_metrics_batch(t, np.ones((2, 5)), np.ones((2, 5)), 1.0)


def test_a_diverged_response_has_no_margin_and_fails() -> None:
    metrics = np.array([0.1, math.nan, math.nan, math.nan, 1e30])  # an unstable loop overflows to NaN
    assert np.all(np.isneginf(margins(metrics, REQ)[1:4]))
    assert not passes(metrics, REQ)


def _underdamped(overshoot: float) -> tuple[float, float]:
    """(sigma, omega_d) [1/s] of a unit-DC 2nd-order step response with ``overshoot`` (fraction) peaking at t = 1 s."""
    omega_d = math.pi  # the peak is at pi / omega_d
    return -math.log(overshoot) * omega_d / math.pi, omega_d


@pytest.mark.parametrize("overshoot", [0.040, 0.047])
def test_guarded_settling_by_hand(overshoot: float) -> None:
    # y = 1 - exp(-sigma t) (cos wd t + sigma/wd sin wd t) peaks at 1 + overshoot at t = 1 s. Plainly it
    # settles into ±5 % when it first rises through 0.95. With a guard of 0.9, a peak beyond 4.5 % means it
    # settles only on its way back down through 1.045; a peak inside 4.5 % leaves the plain time alone.
    sigma, wd = _underdamped(overshoot)

    def y(t: float) -> float:
        return 1.0 - math.exp(-sigma * t) * (math.cos(wd * t) + sigma / wd * math.sin(wd * t))

    dt = 0.001
    t = np.arange(0.0, 10.0 + dt / 2, dt)
    response = np.array([y(v) for v in t])
    rising = brentq(lambda v: y(v) - 0.95, 0.1, 1.0)
    plain = step_metrics(t, response, np.zeros_like(t), 1.0, 0.05).settling_time
    assert plain == pytest.approx(rising, abs=1e-5)
    guarded = guarded_settling(t, response, 1.0, 0.05, 0.9)
    falling = brentq(lambda v: y(v) - 1.045, 1.0, 2.0) if overshoot > 0.045 else rising
    assert guarded == pytest.approx(falling, abs=1e-5)
    assert guarded_settling(t, response, 1.0, 0.05, 1.0) == plain  # guard 1: the plain settling time


def test_guarded_settling_of_a_monotone_response_is_the_plain_one() -> None:
    t = np.arange(0.0, 8.0 + 0.005, 0.01)
    y = 1.0 - np.exp(-t)  # enters ±5 % at ln 20 and never turns back
    assert guarded_settling(t, y, 1.0, 0.05, 0.9) == step_metrics(t, y, np.zeros_like(t), 1.0, 0.05).settling_time
    assert guarded_settling(t, 2.0 * y, 2.0, 0.05, 0.9) == pytest.approx(math.log(20.0), abs=2e-5)
