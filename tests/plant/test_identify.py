"""System identification recovers the paper's identified models (Eq. 15, 20) from their own input/output data.

The "rig" here is python-control: ``control.forced_response`` of ``control.c2d(tf, Ts, "zoh")``, an
implementation independent of ``plant.identify``'s simulator.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from plant.errors import InputError
from plant.excitation import chirp, multistep, prbs, pulse
from plant.identify import Identified, fit_percent, identify, relative_uncertainty, simulate
from plant.models import TransferFunction

FloatArray = NDArray[np.float64]

TS = 0.01  # s, the rig's 100 Hz loop
PITCH = ((60.0,), (1.0, 3.3, 13.6))  # theta(s)/F(s), Eq. 15
PITCH_POLE = complex(-1.65, 3.2981)  # §3.1.1
YAW = ((306.0,), (1.0, 1.196))  # r(s)/tau(s), Eq. 20
THRUST_GAIN = 0.03  # N per PWM, static gain of Eq. 22: the identified models take F, not PWM
TORQUE_GAIN = 0.0006  # N m per PWM, Eq. 23
ANGLE_NOISE = math.radians(0.5)  # rad, IMU-like white noise on theta
RATE_NOISE = math.radians(0.5)  # rad/s, gyro-like white noise on the yaw rate


def rig(model: tuple[tuple[float, ...], tuple[float, ...]], t: FloatArray, f: FloatArray, delay: int = 0) -> FloatArray:
    """Exact ZOH response of ``model`` to ``f`` delayed by ``delay`` samples, by python-control."""
    sysd = control.c2d(control.tf(list(model[0]), list(model[1])), TS, "zoh")
    shifted = np.concatenate((np.zeros(delay), f[: f.size - delay]))
    return np.asarray(control.forced_response(sysd, t, shifted).outputs, dtype=float)


def coefficients(m: Identified) -> FloatArray:
    return np.array([*m.num, *m.den[1:]], dtype=np.float64)


def relative_errors(m: Identified, model: tuple[tuple[float, ...], tuple[float, ...]]) -> FloatArray:
    true = np.array([*model[0], *model[1][1:]])
    return np.asarray(np.abs(coefficients(m) - true) / np.abs(true), dtype=np.float64)


def z_scores(m: Identified, model: tuple[tuple[float, ...], tuple[float, ...]], offset: float) -> FloatArray:
    true = np.array([*model[0], *model[1][1:], offset])
    return np.asarray(np.abs(np.array(m.parameters) - true) / np.array(m.std), dtype=np.float64)


# ---------------------------------------------------------------- pitch/roll, Eq. 15


def test_pitch_noise_free_recovers_eq15() -> None:
    t, u = prbs(60.0, TS, 5.0, seed=1, min_hold=0.1)
    f = THRUST_GAIN * u
    m = identify(t, f, rig(PITCH, t, f), order=2)
    assert m.fit_estimation >= 95.0
    assert np.all(relative_errors(m, PITCH) < 0.02)
    assert m.den[0] == 1.0
    assert m.order == 2
    assert m.sample_time == pytest.approx(TS)
    assert sorted(m.poles, key=lambda p: p.imag)[-1] == pytest.approx(PITCH_POLE, abs=1e-3)
    assert m.model == TransferFunction(m.num, m.den)


def test_pitch_white_noise_cross_validates() -> None:
    rng = np.random.default_rng(11)
    offset = 0.03  # rad, rest angle / sensor bias
    t, u = prbs(60.0, TS, 2.0, seed=2, min_hold=0.1)
    f = THRUST_GAIN * u
    y = rig(PITCH, t, f) + offset + ANGLE_NOISE * rng.standard_normal(t.size)
    m = identify(t, f, y, order=2)

    tv, uv = multistep(60.0, TS, 2.0, seed=3, hold=(0.5, 3.0))
    fv = THRUST_GAIN * uv
    yv = rig(PITCH, tv, fv) + offset + ANGLE_NOISE * rng.standard_normal(tv.size)
    assert fit_percent(yv, simulate(m, tv, fv)) >= 70.0
    assert np.all(relative_errors(m, PITCH) < 0.10)
    assert np.all(z_scores(m, PITCH, offset) < 4.0)
    assert m.residual_rms == pytest.approx(ANGLE_NOISE, rel=0.1)


def complementary_filter(theta: FloatArray, rate: FloatArray, rng: np.random.Generator) -> FloatArray:
    """theta_n = a (theta_{n-1} + gyro dt) + (1 - a) accel, a = tc / (tc + dt) (Eq. 1-2).

    The paper prints Eq. 1 with the weights swapped; with a close to 1 the gyro path must carry it.
    Noisy accelerometer angle, noisy gyro with a bias (which the filter turns into an angle offset).
    """
    a = 0.5 / (0.5 + TS)
    accel = theta + math.radians(2.0) * rng.standard_normal(theta.size)
    gyro = rate + math.radians(1.0) * rng.standard_normal(theta.size) + math.radians(0.2)
    drive = a * TS * gyro + (1.0 - a) * accel
    return np.asarray(scipy.signal.lfilter([1.0], [1.0, -a], drive), dtype=float)


def test_pitch_through_complementary_filter_cross_validates() -> None:
    rng = np.random.default_rng(12)
    rate_model = ((*PITCH[0], 0.0), PITCH[1])  # s theta(s) / F(s)

    def measured(t: FloatArray, f: FloatArray) -> FloatArray:
        return complementary_filter(rig(PITCH, t, f), rig(rate_model, t, f), rng)

    t, u = prbs(60.0, TS, 2.0, seed=4, min_hold=0.1)
    m = identify(t, THRUST_GAIN * u, measured(t, THRUST_GAIN * u), order=2)
    tv, uv = multistep(60.0, TS, 2.0, seed=5, hold=(0.5, 3.0))
    fv = THRUST_GAIN * uv
    assert fit_percent(measured(tv, fv), simulate(m, tv, fv)) >= 70.0
    assert np.all(relative_errors(m, PITCH) < 0.10)
    assert m.offset == pytest.approx(math.radians(0.2) * 0.5, abs=1e-3)  # gyro bias x tc


def test_known_delay_is_honoured() -> None:
    t, u = chirp(30.0, TS, 5.0, 0.05, 3.0)
    f = THRUST_GAIN * u
    y = rig(PITCH, t, f, delay=5)
    m = identify(t, f, y, order=2, delay=5)
    assert np.all(relative_errors(m, PITCH) < 0.02)
    assert m.delay == 5
    assert np.max(np.abs(simulate(m, t, f) - y)) < 1e-6
    assert identify(t, f, y, order=2).fit_estimation < m.fit_estimation


# ---------------------------------------------------------------- yaw rate, Eq. 20


def test_yaw_noise_free_recovers_eq20() -> None:
    t, u = pulse(30.0, TS, 20.0, start=2.0, width=10.0)
    tau = TORQUE_GAIN * u
    m = identify(t, tau, rig(YAW, t, tau), order=1)
    assert m.fit_estimation >= 95.0
    assert np.all(relative_errors(m, YAW) < 0.02)
    assert m.poles == pytest.approx((-1.196,), abs=1e-3)


def test_yaw_pulse_identifies_and_multistep_cross_validates() -> None:
    """The paper's yaw procedure: estimate on a pulse (Fig. 7), cross-validate on a multistep (Fig. 9)."""
    rng = np.random.default_rng(13)
    t, u = pulse(30.0, TS, 10.0, start=2.0, width=10.0)
    tau = TORQUE_GAIN * u
    m = identify(t, tau, rig(YAW, t, tau) + RATE_NOISE * rng.standard_normal(t.size), order=1)
    tv, uv = multistep(60.0, TS, 10.0, seed=6)
    tauv = TORQUE_GAIN * uv
    yv = rig(YAW, tv, tauv) + RATE_NOISE * rng.standard_normal(tv.size)
    assert fit_percent(yv, simulate(m, tv, tauv)) >= 70.0
    assert np.all(relative_errors(m, YAW) < 0.10)
    assert np.all(z_scores(m, YAW, 0.0) < 4.0)


# ---------------------------------------------------------------- uncertainty


@pytest.mark.parametrize(
    ("model", "order", "gain", "noise"),
    [(PITCH, 2, THRUST_GAIN, ANGLE_NOISE), (YAW, 1, TORQUE_GAIN, RATE_NOISE)],
    ids=["pitch", "yaw"],
)
def test_std_matches_monte_carlo_spread(
    model: tuple[tuple[float, ...], tuple[float, ...]], order: int, gain: float, noise: float
) -> None:
    rng = np.random.default_rng(14)
    t, u = prbs(20.0, TS, 1.0, seed=7, min_hold=0.2)
    f = gain * u
    clean = rig(model, t, f)
    fits = [identify(t, f, clean + noise * rng.standard_normal(t.size), order=order) for _ in range(30)]
    spread = np.std([m.parameters for m in fits], axis=0, ddof=1)
    reported = np.mean([m.std for m in fits], axis=0)
    assert np.all((spread > 0.6 * reported) & (spread < 1.6 * reported))


def test_relative_uncertainty_is_k_sigma_over_value() -> None:
    second = Identified((60.0,), (1.0, 3.0, 12.0), 0.1, (1.2, 0.3, 0.6, 0.01), (), 90.0, TS, 0.01)
    assert relative_uncertainty(second) == pytest.approx({"gain": 0.06, "damping": 0.3, "stiffness": 0.15})
    assert relative_uncertainty(second, k_sigma=1.0) == pytest.approx({"gain": 0.02, "damping": 0.1, "stiffness": 0.05})
    first = Identified((300.0,), (1.0, 1.2), 0.0, (3.0, 0.012, 0.01), (), 90.0, TS, 0.01)
    assert relative_uncertainty(first, k_sigma=2.0) == pytest.approx({"gain": 0.02, "pole": 0.02})
    with pytest.raises(InputError) as err:
        relative_uncertainty(first, k_sigma=-1.0)
    assert err.value.field == "k_sigma"


# ---------------------------------------------------------------- simulator and fit


def test_simulate_matches_python_control() -> None:
    t, u = chirp(20.0, TS, 5.0, 0.1, 5.0)
    m = Identified(PITCH[0], PITCH[1], 0.0, (0.0,) * 4, (), 100.0, TS, 0.0, delay=3)
    assert np.max(np.abs(simulate(m, t, u) - rig(PITCH, t, u, delay=3))) < 1e-9
    # At another sample time the same continuous model is discretised afresh.
    t2 = t[::3]
    expected = control.forced_response(control.c2d(control.tf(*PITCH), 3 * TS, "zoh"), t2, np.r_[0.0, u[::3][:-1]]).outputs
    assert np.max(np.abs(simulate(m, t2, u[::3]) - expected)) < 1e-9


def test_fit_percent_by_hand() -> None:
    y = [1.0, 2.0, 3.0, 4.0]
    # ||y - yhat|| = 1, ||y - mean|| = sqrt(2.25 + 0.25 + 0.25 + 2.25) = sqrt(5)
    assert fit_percent(y, [1.0, 2.0, 3.0, 5.0]) == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(5.0)))
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, [2.5] * 4) == 0.0
    with pytest.raises(InputError):
        fit_percent([1.0, 1.0], [1.0, 2.0])


@settings(max_examples=12, deadline=None)
@given(
    wn=st.floats(0.5, 10.0),
    zeta=st.floats(0.1, 1.5),
    b0=st.floats(0.5, 500.0),
)
def test_any_stable_second_order_is_recovered(wn: float, zeta: float, b0: float) -> None:
    model = ((b0,), (1.0, 2.0 * zeta * wn, wn**2))
    t, u = prbs(30.0, TS, 1.0, seed=8, min_hold=0.1)
    m = identify(t, u, rig(model, t, u), order=2)
    assert np.all(relative_errors(m, model) < 1e-3)


# ---------------------------------------------------------------- bad data


def _good() -> tuple[FloatArray, FloatArray, FloatArray]:
    t, u = prbs(5.0, TS, 1.0, seed=9)
    return t, u, rig(YAW, t, TORQUE_GAIN * u)


def _with(a: FloatArray, index: int, value: float) -> FloatArray:
    b = a.copy()
    b[index] = value
    return b


def _jittered(t: FloatArray) -> FloatArray:
    return _with(t, 10, t[10] + 0.02 * TS)


@pytest.mark.parametrize(
    ("case", "field"),
    [
        ("nan in y", "y"),
        ("inf in u", "u"),
        ("nan in t", "t"),
        ("short u", "u"),
        ("short y", "y"),
        ("t not increasing", "t"),
        ("t not uniform", "t"),
        ("under 2 s", "t"),
        ("too few samples", "t"),
        ("constant u", "u"),
        ("constant y", "y"),
        ("2-d y", "y"),
        ("order 3", "order"),
        ("order 2.0", "order"),
        ("negative delay", "delay"),
    ],
)
def test_bad_data_names_the_field(case: str, field: str) -> None:
    t, u, y = _good()
    order, delay = 1, 0
    if case == "nan in y":
        y = _with(y, 7, math.nan)
    elif case == "inf in u":
        u = _with(u, 3, math.inf)
    elif case == "nan in t":
        t = _with(t, 3, math.nan)
    elif case == "short u":
        u = u[:-1]
    elif case == "short y":
        y = y[1:]
    elif case == "t not increasing":
        t = _with(t, 50, t[48])
    elif case == "t not uniform":
        t = _jittered(t)
    elif case == "under 2 s":
        t, u, y = t[:150], u[:150], y[:150]
    elif case == "too few samples":
        t = np.linspace(0.0, 10.0, 25)
        u, y = np.sin(t), np.cos(t)
    elif case == "constant u":
        u = np.full_like(u, 3.0)
    elif case == "constant y":
        y = np.zeros_like(y)
    elif case == "2-d y":
        y = np.column_stack((y, y))
    elif case == "order 3":
        order = 3
    elif case == "order 2.0":
        order = 2.0  # type: ignore[assignment]
    elif case == "negative delay":
        delay = -1
    with pytest.raises(InputError) as err:
        identify(t, u, y, order, delay=delay, source="run.csv")
    assert err.value.field == field
    assert str(err.value).startswith(("run.csv: ", "option: "))


def test_one_percent_jitter_is_accepted() -> None:
    t, u, y = _good()
    identify(_with(t, 10, t[10] + 0.005 * TS), u, y, order=1)


# ---------------------------------------------------------------- excitation signals


def test_time_vector_spans_the_duration() -> None:
    t, u = prbs(60.0, TS, 5.0)
    assert t.size == u.size == 6001
    assert t[0] == 0.0
    assert t[-1] == pytest.approx(60.0)
    assert np.allclose(np.diff(t), TS)


@given(seed=st.integers(0, 2**32 - 1), hold_samples=st.integers(1, 50))
def test_prbs_is_binary_and_holds_each_level(seed: int, hold_samples: int) -> None:
    _, u = prbs(20.0, TS, 4.0, seed=seed, min_hold=hold_samples * TS)
    assert set(np.unique(u)) <= {-4.0, 4.0}
    switches = np.flatnonzero(np.diff(u)) + 1
    assert np.all(switches % hold_samples == 0)
    assert np.array_equal(u, prbs(20.0, TS, 4.0, seed=seed, min_hold=hold_samples * TS)[1])


def test_prbs_seeds_differ() -> None:
    assert not np.array_equal(prbs(10.0, TS, 1.0, seed=1)[1], prbs(10.0, TS, 1.0, seed=2)[1])


def test_chirp_sweeps_from_f0_to_f1() -> None:
    t, u = chirp(50.0, TS, 3.0, 0.1, 2.0)
    assert u[0] == 0.0
    assert np.max(np.abs(u)) <= 3.0
    # Local frequency from the spacing of zero crossings (half a period each) against the linear law.
    i = np.flatnonzero(np.signbit(u[1:-1]) != np.signbit(u[2:])) + 1
    crossings = t[i] - u[i] * TS / (u[i + 1] - u[i])
    middle = 0.5 * (crossings[1:] + crossings[:-1])
    assert 0.5 / np.diff(crossings) == pytest.approx(0.1 + 1.9 * middle / 50.0, rel=0.02)


def test_multistep_levels_and_holds() -> None:
    _, u = multistep(60.0, TS, 10.0, seed=3, hold=(1.0, 4.0))
    assert np.max(np.abs(u)) <= 10.0
    edges = np.r_[0, np.flatnonzero(np.diff(u)) + 1]
    holds = np.diff(edges) * TS
    assert np.all((holds > 1.0 - 1e-9) & (holds < 4.0 + 1e-9))
    assert len(np.unique(u)) >= 10


def test_pulse_shape() -> None:
    _, u = pulse(10.0, TS, 20.0, start=1.0, width=5.0)
    assert np.array_equal(np.flatnonzero(u), np.arange(100, 600))
    assert np.all(u[100:600] == 20.0)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: prbs(10.0, 0.0, 1.0), "sample_time"),
        (lambda: prbs(0.0, TS, 1.0), "duration"),
        (lambda: prbs(10.0, TS, -1.0), "amplitude"),
        (lambda: prbs(10.0, TS, 1.0, min_hold=0.001), "min_hold"),
        (lambda: chirp(10.0, TS, 1.0, 2.0, 1.0), "f1"),
        (lambda: chirp(10.0, TS, 1.0, 0.1, 60.0), "f1"),
        (lambda: chirp(10.0, TS, 1.0, -0.1, 1.0), "f0"),
        (lambda: multistep(10.0, TS, 1.0, hold=(2.0, 1.0)), "hold"),
        (lambda: pulse(10.0, TS, 1.0, start=8.0, width=5.0), "width"),
        (lambda: pulse(10.0, TS, 1.0, start=-1.0), "start"),
    ],
)
def test_bad_excitation_names_the_field(call: object, field: str) -> None:
    assert callable(call)
    with pytest.raises(InputError) as err:
        call()
    assert err.value.field == field
    assert err.value.source == "excitation"
