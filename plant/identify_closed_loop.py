"""Closed-loop identification of an axis model ``b0 / den(s)`` by instrumental variables (a direct method).

Under feedback the plant input ``u`` is correlated with the output noise: the law feeds the
measured (noisy) angle and rate back into the command. Output error (:func:`plant.identify.identify`)
is then biased unless the noise model is right, and on an open-loop unstable plant (the inverted
rig, a pole at +2.8 1/s) it cannot be used at all: simulating the model from ``u`` alone diverges.

This is the closed-loop instrumental-variable method for continuous-time models (CLIVC; Gilson and
Van den Hof, Automatica 41, 2005; Garnier and Young's state-variable filters):

1. The measured ``u`` and ``y`` are filtered by the state-variable filters
   ``lam^n s^i / (s + lam)^n`` (``n = order + 1``, ``i = 0..order``); the model's differential
   equation ``y^(n) + a_(n-1) y^(n-1) + ... + a_0 y = b0 u + a_0 offset`` holds for the filtered
   signals once the filters' start-up has died out, and is linear in the coefficients.
2. Least squares on it (the equation error) starts the iteration. It is biased by the noise on
   the regressors, open loop and closed.
3. The instruments are the same filtered regressors of the *noise-free* loop: the known law
   closed around the current estimate, driven by the record's external signals alone (its
   reference and any excitation added to the command), simulated by the caller
   (``noise_free``). They are correlated with the regressors and uncorrelated with the noise, so
   the IV estimate ``(Z^T Phi)^-1 Z^T y_f^(n)`` is consistent whatever the colour of the noise and
   although the loop feeds it back; each iteration brings the instruments closer to the optimal
   ones, the consistency does not depend on it. Only the closed loop is simulated, which is
   stable when the law stabilises the estimate, however unstable the plant.

The standard deviations are the sandwich ``M^-1 S M^-T`` (``M = Z^T Phi``, ``S`` the Newey-West
long-run covariance of ``z_k e_k``, as :func:`plant.identify.coloured_noise_std` has it), so
they allow for the coloured equation error that filtered IMU noise makes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from plant.errors import InputError
from plant.identify import (
    MIN_DURATION,
    SAMPLES_PER_PARAMETER,
    Identified,
    fit_percent,
    long_run_covariance,
)
from plant.identify import _delayed as delayed
from plant.identify import _record as record

__all__ = ["MAX_ITERATIONS", "NoiseFree", "identify_closed_loop", "svf_corner"]

FloatArray = NDArray[np.float64]

NoiseFree = Callable[[tuple[float, ...], tuple[float, ...], float], "tuple[FloatArray, FloatArray] | None"]
"""``noise_free(num, den, offset) -> (u, y)``: the loop's plant input and output per sample with the
law closed around ``num/den`` (and the output offset the law sees), driven by the record's reference
and excitation only; None when that loop diverges."""

MAX_ITERATIONS = 30
"""Most IV iterations; they stop when no coefficient moves by more than 1e-9 relative."""


def svf_corner(den: tuple[float, ...]) -> float:
    """The state-variable filters' corner [rad/s]: twice the pole speed of ``den``, at least 3 rad/s.

    The filters then pass the axis's modes and the loop's band (a few rad/s on the paper's rig) and
    cut the IMU noise above; the estimate is consistent for any corner, only its spread depends on it.
    """
    speed = abs(den[-1]) ** (1.0 / (len(den) - 1))
    return float(max(3.0, 2.0 * speed))


def identify_closed_loop(
    t: ArrayLike,
    u: ArrayLike,
    y: ArrayLike,
    order: int,
    noise_free: NoiseFree,
    start: tuple[tuple[float, ...], tuple[float, ...]],
    *,
    delay: int = 0,
    source: str = "data",
) -> Identified:
    """Estimate ``b0 / (s^2 + a1 s + a0)`` (order 2) or ``b0 / (s + a0)`` (order 1) from a closed-loop record.

    Parameters
    ----------
    t : sample times [s], uniformly spaced, at least 2 s long
    u : measured plant input held over each sample [N, N m: the actuator's output]
    y : measured output [rad, yaw rate rad/s], with its noise
    order : 2 (angle axis, Eq. 15) or 1 (rate axis, Eq. 20)
    noise_free : the noise-free loop for a candidate model (:data:`NoiseFree`), the instruments' source
    start : ``(num, den)`` of a model the law stabilises (the rig file's nominal model): the
        fallback instruments if the equation-error estimate is not stabilised by the law, and
        the corner of the filters (:func:`svf_corner`)
    delay : input delay [samples]: ``y`` responds to ``u[k - delay]``
    source : where the data came from, for error messages

    Returns
    -------
    Identified
        ``fit_estimation`` is the fit of the noise-free loop's output to ``y`` (the closed loop's
        simulation error); ``std`` allows for coloured noise.

    Raises
    ------
    InputError
        As :func:`plant.identify.identify` for a bad record; and when the law stabilises no
        candidate model, or the record does not excite the coefficients.
    """
    if order not in (1, 2):
        raise InputError("option", "order", order, "1 (rate axis, Eq. 20) or 2 (angle axis, Eq. 15)")
    tt, uu, yy, ts = record(t, u, y, source)
    n_params = order + 2
    if tt.size < SAMPLES_PER_PARAMETER * n_params or tt[-1] - tt[0] < MIN_DURATION:
        raise InputError(source, "t", f"{tt[-1] - tt[0]:g} s long", f"at least {MIN_DURATION:g} s of data")
    if np.ptp(uu) == 0.0 or np.ptp(yy) == 0.0:
        raise InputError(source, "u" if np.ptp(uu) == 0.0 else "y", "constant", "a record the excitation moves")
    lam = svf_corner(start[1])
    skip = min(math.ceil(5.0 / (lam * ts)), tt.size // 2)  # the filters' start-up, left out of every sum
    phi, target = _regression(delayed(uu, delay), yy, order, ts, lam)
    phi, target = phi[skip:], target[skip:]

    def instruments(theta: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        num, den, offset = _model(theta, order)
        signals = noise_free(num, den, offset)
        if signals is None:
            return None
        uh, yh = signals
        if not (np.all(np.isfinite(uh)) and np.all(np.isfinite(yh))):
            return None
        z, _ = _regression(delayed(np.asarray(uh, dtype=float), delay), np.asarray(yh, dtype=float) - offset, order, ts, lam)
        return z[skip:], np.asarray(yh, dtype=float)

    theta = np.asarray(np.linalg.lstsq(phi, target, rcond=None)[0], dtype=np.float64)  # equation error: biased, a start
    made = instruments(theta)
    if made is None:  # the law does not stabilise the equation-error estimate: instruments from the start model
        theta = _parameters(start, order)
        made = instruments(theta)
        if made is None:
            raise InputError(source, "(closed loop)", "diverges", "a law that stabilises the start model (the rig file's)")
    z, yhat = made
    for _ in range(MAX_ITERATIONS):
        moment = z.T @ phi
        if np.linalg.cond(moment) > 1e12:
            raise InputError(source, "u", "not exciting", "an excitation that moves every coefficient (a reference multistep)")
        new = np.asarray(np.linalg.solve(moment, z.T @ target), dtype=np.float64)
        made = instruments(new)
        if made is None:  # an IV step the law does not stabilise: keep the last estimate it did
            break
        moved = float(np.max(np.abs(new - theta) / np.maximum(np.abs(new), 1e-12)))
        theta, (z, yhat) = new, made
        if moved < 1e-9:
            break
    residual = target - phi @ theta
    cov = _sandwich(z, phi, residual)
    num, den, offset = _model(theta, order)
    std = _standard_deviations(theta, cov, order)
    return Identified(
        num=num,
        den=den,
        offset=offset,
        std=std,
        poles=tuple(complex(p) for p in np.roots(den)),
        fit_estimation=fit_percent(yy, yhat),
        sample_time=ts,
        residual_rms=float(np.sqrt(np.mean((yy - yhat) ** 2))),
        delay=delay,
    )


def _filtered(x: FloatArray, k: int, n: int, lam: float, ts: float, method: str) -> FloatArray:
    """``lam^n s^k / (s + lam)^n`` applied to ``x``: ``zoh`` for a held input, ``foh`` for a sampled output."""
    num = np.zeros(k + 1)
    num[0] = lam**n
    numd, dend, _ = scipy.signal.cont2discrete((num, np.poly(np.full(n, -lam))), ts, method=method)
    return np.asarray(scipy.signal.lfilter(np.ravel(numd), np.ravel(dend), x), dtype=np.float64)


def _regression(ud: FloatArray, y: FloatArray, order: int, ts: float, lam: float) -> tuple[FloatArray, FloatArray]:
    """Columns ``-y_f^(0..order-1), u_f, 1_f`` and the target ``y_f^(order)`` (coefficients ``a_0.., b0, a_0 offset``).

    The output is a sampled continuous signal, filtered with a first-order hold (a zero-order hold would
    lag it half a sample: some 1-2 % on the damping); the input is held, filtered exactly by the zero-order hold.
    """
    n = order + 1
    cols = [-_filtered(y, k, n, lam, ts, "foh") for k in range(order)]
    cols += [_filtered(ud, 0, n, lam, ts, "zoh"), _filtered(np.ones_like(y), 0, n, lam, ts, "zoh")]
    return np.column_stack(cols), _filtered(y, order, n, lam, ts, "foh")


def _model(theta: FloatArray, order: int) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """``(num, den, offset)`` of ``theta = (a_0, .., a_(order-1), b0, a_0 offset)``."""
    a = theta[:order]
    den = (1.0, *(float(c) for c in a[::-1]))
    offset = float(theta[-1] / a[0]) if a[0] != 0.0 else 0.0
    return (float(theta[order]),), den, offset


def _parameters(model: tuple[tuple[float, ...], tuple[float, ...]], order: int) -> FloatArray:
    num, den = model
    return np.array([*den[1:][::-1], num[0], 0.0], dtype=float)


def _sandwich(z: FloatArray, phi: FloatArray, residual: FloatArray) -> FloatArray:
    """``M^-1 S M^-T``, ``M = Z^T Phi``, ``S`` the long-run covariance of the scores ``z_k e_k``."""
    inverse = np.linalg.inv(z.T @ phi)
    return np.asarray(inverse @ long_run_covariance(z, residual) @ inverse.T, dtype=np.float64)


def _standard_deviations(theta: FloatArray, cov: FloatArray, order: int) -> tuple[float, ...]:
    """In :attr:`Identified.parameter_names` order: ``b0, a_(order-1)..a_0, offset`` (the offset by the delta method)."""
    var = np.diag(cov)
    a0, c = theta[0], theta[-1]
    if a0 != 0.0:
        grad = np.zeros(theta.size)
        grad[0], grad[-1] = -c / a0**2, 1.0 / a0
        offset_var = float(grad @ cov @ grad)
    else:
        offset_var = math.inf
    ordered = [var[order], *var[:order][::-1], offset_var]
    return tuple(float(math.sqrt(max(v, 0.0))) for v in ordered)
