"""The coarse grid misses no crossing and no peak (tuner.judge.loop_frequency): every margin of the judge against
python-control on loops the test builds itself, on the paper rig's 66 pitch vertices and on random interior plants.

The reference loops are python-control's: the pitch plant ``b / (s^2 + a1 s + a0)`` times the actuator
``ka / (tau s + 1)`` (Eq. 15 and 22 of the paper, each parameter drawn inside or on the spec's box), outputs
[theta, theta_dot], ZOH by ``control.c2d``, ``z^-D``; the law as a discrete state space (the servo law from
its equations, the MPC's unconstrained law from :func:`tuner.judge.linear_law.mpc_linear_law`). Gain and phase
margins from ``control.stability_margins`` (every crossing, ``returnall``), the disk margin from
``control.disk_margins`` on a dense grid (an upper bound on the true one) with our peak's neighbourhood added.
"""

from __future__ import annotations

import warnings

import control as ct
import numpy as np
import pytest
import scipy.optimize

from plant.models import TransferFunction, discretise
from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import LQRGains, PIDGains
from tuner.judge.linear_law import LinearLaw, linear_law
from tuner.judge.margins import W_MIN, loop_margins
from tuner.judge.spec import load_spec

TS = 0.01


def _plant(b: float, a1: float, a0: float, ka: float, tau: float, delay: int) -> ct.StateSpace:
    """``z^-D`` times the ZOH plant from u to [theta, theta_dot], built with python-control only."""
    s = ct.tf("s")
    p = ct.ss(b / (s**2 + a1 * s + a0) * ka / (tau * s + 1.0))
    both = ct.c2d(ct.ss(p.A, p.B, np.vstack((p.C, p.C @ p.A)), np.zeros((2, 1))), TS, "zoh")  # C B = 0
    z = ct.tf([1.0, 0.0], [1.0], TS)
    return both * ct.ss(z**-delay) if delay else both


def _reference(law: LinearLaw, plant: ct.StateSpace, w_peak: float) -> tuple[float, float, float, float]:
    """(upper gain margin [dB], lower [dB], phase margin [deg], disk margin) of the loop ``-K P`` broken at u."""
    k = ct.ss(law.a, law.b, law.c[None, :], law.d[None, :], TS)
    loop = -(k * plant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, _sm, _w180, _wc, _ws = ct.stability_margins(loop, returnall=True)

    # every crossing python-control finds, polished on its own response (its polynomial method loses digits on the
    # MPC's higher-order loop; the FRD fallback interpolates)
    def at(w: float) -> complex:
        return complex(loop(np.exp(1j * w * TS)))

    def polished(f, w0: float) -> float | None:  # type: ignore[no-untyped-def]
        """The root of ``f`` nearest python-control's ``w0``: the narrowest of a few brackets that holds a sign change;
        None if none does (python-control reports a spurious crossing on the MPC's loop, at |L| = 22)."""
        for rel in (1e-6, 1e-4, 1e-2, 3e-2):
            lo, hi = w0 * (1 - rel), min(w0 * (1 + rel), np.pi / TS)
            if f(lo) * f(hi) < 0:
                return float(scipy.optimize.brentq(f, lo, hi, xtol=1e-13, rtol=1e-15))
        return None

    # the crossings: python-control's, and every sign change on a dense grid of its frequency response (8,000
    # log-spaced points: python-control's polynomial method misses and invents crossings on the MPC's loop)
    dense = np.geomspace(W_MIN, np.pi / TS, 8001)[:-1]
    resp = np.asarray(loop.frequency_response(dense).complex).ravel()
    mag, im = np.log(np.abs(resp)), resp.imag

    def union(theirs: list[float], grid: list[float]) -> list[float]:  # python-control's, where not on the grid's
        return grid + [w for w in theirs if not any(abs(w - v) < 2e-3 * v for v in grid)]

    ws180 = union(
        [float(w) for g, w in zip(np.atleast_1d(gm), np.atleast_1d(_w180), strict=True) if np.isfinite(g) and g > 0],
        [float(dense[i]) for i in np.flatnonzero(im[:-1] * im[1:] < 0)],
    )
    wsc = union([float(w) for w in np.atleast_1d(_wc)], [float(dense[i]) for i in np.flatnonzero(mag[:-1] * mag[1:] < 0)])
    db = []
    for w180 in ws180:
        w = polished(lambda w: at(w).imag, w180) if w180 >= W_MIN else None
        if w is not None and at(w).real < 0:
            db.append(-20.0 * np.log10(-at(w).real))
    nyquist = at(np.pi / TS).real
    if nyquist < 0:
        db.append(-20.0 * np.log10(-nyquist))
    found = [polished(lambda w: abs(at(w)) - 1.0, wc) for wc in wsc]
    pms = [180.0 + np.angle(at(w), deg=True) for w in found if w is not None]
    upper = min((g for g in db if g > 0), default=np.inf)
    lower = min((-g for g in db if g < 0), default=np.inf)
    pm = np.array(pms)
    w = np.concatenate((np.geomspace(1e-2, 0.9999 * np.pi / TS, 4001), w_peak * (1 + np.linspace(-1e-3, 1e-3, 201))))
    disk, _, _ = ct.disk_margins(loop, np.sort(w[w < np.pi / TS]), skew=0.0)
    return float(upper), float(lower), float(np.min(pm)) if pm.size else np.inf, float(disk)


def _check(law: LinearLaw, ours, i: int, plant: ct.StateSpace) -> None:  # type: ignore[no-untyped-def]
    upper, lower, pm, disk = _reference(law, plant, float(ours.disk_freq[i]))
    assert ours.stable[i]
    assert ours.gain_margin_upper_db[i] == pytest.approx(upper, rel=1e-6), i
    assert ours.gain_margin_lower_db[i] == pytest.approx(lower, rel=1e-6), i
    assert ours.phase_margin_deg[i] == pytest.approx(pm, rel=1e-6, abs=1e-6), i
    # the refined peak: never above a grid's value, and within 1e-6 of a dense one
    assert disk - 1e-6 <= ours.disk_margin[i] <= disk + 1e-9, i


def _vertex(case) -> tuple[float, float, float, float, float, int]:  # type: ignore[no-untyped-def]
    """A vertex's numbers: the rig's models (Eq. 15; the first-principles one from the rig's parameters, Eq. 13-14),
    perturbed as its label says, and its actuator and delay."""
    num, den = case.plant.num, case.plant.den
    assert len(num) == 1 and len(den) == 3 and den[0] == 1.0
    return num[0], den[1], den[2], case.actuator.gain, case.actuator.tau, case.delay


def test_every_margin_on_the_66_pitch_vertices_agrees_with_python_control() -> None:
    rig, spec = load_rig("paper"), load_spec()
    cases = scenarios(rig, "pitch", spec.robustness)
    assert len(cases) == 66
    law = linear_law(LQRGains((33.1, 7.9), 50.0).servo(50.0), TS)
    ours = loop_margins(law, [c.discrete(TS) for c in cases])
    for i, c in enumerate(cases):
        _check(law, ours, i, _plant(*_vertex(c)))


def _interior(n: int, seed: int) -> list[tuple[float, float, float, float, float, int]]:
    """``n`` plants drawn uniformly in a box ±30 % around Eq. 15 (wider than the spec's ±20 %), tau 0.05-0.2 s."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.7, 1.3, size=(n, 4))
    tau = rng.uniform(0.05, 0.2, size=n)
    delay = rng.integers(0, 3, size=n)
    return [(60.0 * a, 3.3 * b, 13.6 * c, 0.03 * d, t, int(k)) for (a, b, c, d), t, k in zip(f, tau, delay, strict=True)]


def _mpc_law() -> LinearLaw:
    """An MPC's unconstrained law on the paper's pitch model (a law with a delay line: nearly defective, solved)."""
    from tuner.design.mpc_search import BOUNDS, MpcJudge
    from tuner.judge.evaluator import scenario_batch
    from tuner.judge.linear_law import mpc_linear_law
    from tuner.judge.mpc_twin import prediction_model

    rig, spec = load_rig("paper"), load_spec()
    batch = scenario_batch(scenarios(rig, "pitch", spec.robustness)[:1], TS)
    judge = MpcJudge(prediction_model(rig, "pitch"), batch, spec.requirements("pitch"), rig.u_max)
    built = judge.built(BOUNDS.mean(axis=1))
    assert built is not None
    return mpc_linear_law(built)


@pytest.mark.parametrize("which", ["aggressive-lqr", "pid", "mpc"])
def test_every_margin_on_random_interior_plants_agrees_with_python_control(which: str) -> None:
    """20 seeded plants inside a box wider than the spec's, with delays 0-2, for three kinds of law: an LQR
    past the paper's (its gain margin down to a few dB), a PID and an MPC's linear law."""
    if which == "mpc":
        law = _mpc_law()
    else:
        gains = LQRGains((50.0, 11.0), 75.0).servo(50.0) if which == "aggressive-lqr" else PIDGains(40.0, 30.0, 8.0).servo(50.0)
        law = linear_law(gains, TS)
    params = _interior(20, seed={"aggressive-lqr": 1, "pid": 2, "mpc": 3}[which])
    plants = [discretise(TransferFunction((b,), (1.0, a1, a0)), ka, tau, TS, d) for b, a1, a0, ka, tau, d in params]
    ours = loop_margins(law, plants)
    checked = 0
    for i, p in enumerate(params):
        if not ours.stable[i]:  # no margins to compare; python-control agrees it is unstable
            k = ct.ss(law.a, law.b, law.c[None, :], law.d[None, :], TS)
            assert np.abs(ct.poles(ct.feedback(-(k * _plant(*p)), 1))).max() > 1
            continue
        _check(law, ours, i, _plant(*p))
        checked += 1
    assert checked >= 12
