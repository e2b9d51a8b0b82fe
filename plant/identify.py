"""System identification of an axis model ``b0 / den(s)`` from a recorded input/output pair (paper §3.1.1, §3.2.1).

The model is continuous and strictly proper with a constant numerator, the structure of the paper's
identified models: ``b0 / (s^2 + a1 s + a0)`` for pitch and roll (Eq. 15) and ``b0 / (s + a0)`` for
the yaw rate (Eq. 20). The measured output is ``y = G(s) u + offset + noise``: the output offset
(sensor bias, the rest angle of the rig) is estimated as an extra parameter rather than by removing
means, because a mean of ``y`` also contains the response to the mean of ``u``.

The input is held constant between samples (zero-order hold, as the rig's loop applies it), so
the model is simulated by its exact ZOH discretisation and fits a 100 Hz record without the bias
of an Euler or Tustin approximation. The record is assumed to start at rest: the system's state
is zero and ``u`` is zero (hover) before the first sample.

Estimation is in two steps: a linear state-variable-filter least-squares estimate of the
continuous coefficients (tried at a few filter bandwidths, the best kept) starts an output-error
refinement with :func:`scipy.optimize.least_squares` on the simulated output, whose Jacobian is
the exact ZOH response of the parameter sensitivities. Output error is consistent for any noise
on ``y`` that is independent of ``u``; the reported standard deviations assume that noise white.
:func:`coloured_noise_std` gives them for coloured noise, such as an angle from a complementary filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from plant.errors import InputError
from plant.models import TransferFunction

__all__ = [
    "Identified",
    "coloured_noise_std",
    "fit_percent",
    "identify",
    "long_run_covariance",
    "relative_uncertainty",
    "simulate",
]

FloatArray = NDArray[np.float64]

SAMPLE_TIME_TOLERANCE = 0.01
"""Largest relative deviation of one sample interval from the mean interval accepted as uniform."""

MIN_DURATION = 2.0
"""Shortest record [s] :func:`identify` accepts."""

SAMPLES_PER_PARAMETER = 10
"""Fewest samples per estimated parameter :func:`identify` accepts."""

# Corners [rad/s] of the state-variable filters (s + lam)^-n tried for the initial estimate; the
# paper's axes have their modes between 1 and 4 rad/s, a rig file's may be anywhere in this range.
_SVF_BANDWIDTHS = (0.3, 1.0, 3.0, 10.0, 30.0)


@dataclass(frozen=True)
class Identified:
    """An identified axis model ``num(s)/den(s)`` with its output offset and uncertainty.

    ``num`` is ``(b0,)`` and ``den`` is monic, ``(1, a1, a0)`` or ``(1, a0)``, highest power first:
    input in servo PWM (or N, N m: whatever unit ``u`` had), output in rad or rad/s.
    ``std`` holds the standard deviations of the free parameters in :attr:`parameter_names` order,
    ``sigma^2 (J^T J)^-1`` at the optimum with ``sigma^2`` the residual variance.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    offset: float  #: output offset [rad or rad/s]
    std: tuple[float, ...]
    poles: tuple[complex, ...]  #: roots of ``den`` [1/s]
    fit_estimation: float  #: NRMSE fit on the estimation record [%], see :func:`fit_percent`
    sample_time: float  #: sample period of the estimation record [s]
    residual_rms: float  #: RMS of the output error on the estimation record [rad or rad/s]
    delay: int = 0  #: known input delay [samples of ``sample_time``]

    @property
    def order(self) -> int:
        """Order of the denominator, 1 or 2."""
        return len(self.den) - 1

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the free parameters: ``("b0", "a1", "a0", "offset")`` or ``("b0", "a0", "offset")``."""
        return _names(self.order)

    @property
    def parameters(self) -> tuple[float, ...]:
        """Values of the free parameters in :attr:`parameter_names` order."""
        return (*self.num, *self.den[1:], self.offset)

    @property
    def model(self) -> TransferFunction:
        """The transfer function alone, as a rig file's ``[models.<axis>] identified`` entry holds it."""
        return TransferFunction(self.num, self.den)


def check_order(order: object) -> None:
    """The model order: 1 (a rate axis, Eq. 20) or 2 (an angle axis, Eq. 15); else InputError."""
    if not _whole(order) or order not in (1, 2):
        raise InputError("option", "order", order, "1 (rate axis, Eq. 20) or 2 (angle axis, Eq. 15)")


def identify(t: ArrayLike, u: ArrayLike, y: ArrayLike, order: int, *, delay: int = 0, source: str = "data") -> Identified:
    """Estimate ``b0 / (s^2 + a1 s + a0)`` (order 2, Eq. 15) or ``b0 / (s + a0)`` (order 1, Eq. 20).

    Parameters
    ----------
    t : sample times [s], uniformly spaced (within 1 %), at least 2 s long
    u : input held between samples [servo PWM around hover, or the N / N m it produces]
    y : measured output [rad for pitch/roll, rad/s for the yaw rate]
    order : 2 for an angle axis, 1 for a rate axis
    delay : known input delay [samples]: ``y`` responds to ``u[k - delay]``
    source : where the data came from (a file name), for error messages

    Returns
    -------
    Identified
        The model, its output offset, parameter standard deviations and estimation fit.

    Raises
    ------
    InputError
        On NaN/inf, mismatched lengths, non-monotonic or non-uniform times, a record shorter
        than 2 s or than 10 samples per parameter, or a constant input or output.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0.0, 10.0, 0.01)
    >>> u = np.where(t < 5.0, 1.0, 0.0)  # a 5 s pulse into 2 / (s + 1), whose response is known
    >>> y = 2.0 * (1.0 - np.exp(-np.minimum(t, 5.0))) * np.exp(-np.maximum(t - 5.0, 0.0))
    >>> m = identify(t, u, y, order=1)
    >>> [round(c, 6) for c in (*m.num, *m.den)]
    [2.0, 1.0, 1.0]
    """
    check_order(order)
    n_params = order + 2
    tt, uu, yy, ts = _record(t, u, y, source)
    n = tt.size
    if n < SAMPLES_PER_PARAMETER * n_params:
        raise InputError(
            source,
            "t",
            f"{n} samples",
            f"at least {SAMPLES_PER_PARAMETER * n_params} ({SAMPLES_PER_PARAMETER} per parameter)",
        )
    if tt[-1] - tt[0] < MIN_DURATION:
        raise InputError(source, "t", f"{tt[-1] - tt[0]:g} s long", f"at least {MIN_DURATION:g} s of data")
    if not _whole(delay) or not 0 <= delay < n // 2:
        raise InputError("option", "delay", delay, f"a whole number of samples in [0, {n // 2})")
    if np.ptp(uu) == 0.0:
        raise InputError(source, "u", f"constant {uu[0]:g}", "a varying excitation signal (prbs, chirp, multistep)")
    if np.ptp(yy) == 0.0:
        raise InputError(source, "y", f"constant {yy[0]:g}", "an output that responds to the input")

    delay = int(delay)
    ud = _delayed(uu, delay)
    den0 = _initial_denominator(ud, yy, order, ts)
    b0, offset = _gain_and_offset(den0, ud, yy, ts)
    x0 = np.array([b0, *den0[1:], offset])

    def residual(x: FloatArray) -> FloatArray:
        return yy - _output(x, ud, ts)

    def jacobian(x: FloatArray) -> FloatArray:
        return -_sensitivities(x, ud, ts)

    with np.errstate(over="ignore", invalid="ignore"):
        sol = scipy.optimize.least_squares(residual, x0, jac=jacobian, method="trf", x_scale="jac")
    x = np.asarray(sol.x, dtype=float)
    r = np.asarray(sol.fun, dtype=float)
    std = _standard_deviations(np.asarray(sol.jac, dtype=float), r, n_params)
    den = (1.0, *(float(c) for c in x[1:-1]))
    return Identified(
        num=(float(x[0]),),
        den=den,
        offset=float(x[-1]),
        std=tuple(float(s) for s in std),
        poles=tuple(complex(p) for p in np.roots(den)),
        fit_estimation=fit_percent(yy, yy - r),
        sample_time=ts,
        residual_rms=float(np.sqrt(np.mean(r**2))),
        delay=delay,
    )


def simulate(model: Identified, t: ArrayLike, u: ArrayLike, *, source: str = "data") -> FloatArray:
    """Predicted output [rad or rad/s] of ``model`` (with its offset and delay) for input ``u``.

    The exact ZOH response from rest at the sample time of ``t``, which may differ from the
    estimation record's as long as the model's delay is a whole number of the new samples.

    Parameters
    ----------
    model : an identified model
    t : sample times [s], uniformly spaced
    u : input held between samples, in the unit of the estimation record [servo PWM around hover]
    source : where the data came from (a file name), for error messages
    """
    _, uu, _, ts = _record(t, u, None, source)
    delay_time = model.delay * model.sample_time
    delay = round(delay_time / ts)
    if abs(delay * ts - delay_time) > SAMPLE_TIME_TOLERANCE * ts:
        raise InputError(source, "t", f"sample time {ts:g} s", f"a multiple of the model's delay ({delay_time:g} s)")
    return _output(np.array(model.parameters), _delayed(uu, delay), ts)


def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    """NRMSE fit ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%], as MATLAB's ``compare`` reports it.

    100 % is a perfect prediction, 0 % is no better than the mean of ``y``; it can be negative.

    Examples
    --------
    >>> round(fit_percent([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 5.0]), 2)
    55.28
    """
    ya = np.asarray(y, dtype=float)
    yh = np.asarray(yhat, dtype=float)
    if ya.shape != yh.shape:
        raise InputError("data", "yhat", f"shape {yh.shape}", f"the shape of y, {ya.shape}")
    spread = float(np.linalg.norm(ya - ya.mean()))
    if spread == 0.0:
        raise InputError("data", "y", f"constant {ya.flat[0]:g}", "a varying output")
    return 100.0 * (1.0 - float(np.linalg.norm(ya - yh)) / spread)


def relative_uncertainty(identified: Identified, k_sigma: float = 3.0) -> dict[str, float]:
    """Relative half-ranges ``k_sigma std / |value|`` of the coefficients, for the robust set.

    Keys are those of the uncertainty set's spreads: ``gain`` (b0), ``damping`` (a1) and
    ``stiffness`` (a0) for a second-order model; ``gain`` and ``pole`` (a0) for a first-order one.
    A coefficient of zero has an infinite relative range.
    """
    if not (math.isfinite(k_sigma) and k_sigma > 0.0):
        raise InputError("option", "k_sigma", k_sigma, "a finite number of standard deviations > 0")
    values = dict(zip(identified.parameter_names, identified.parameters, strict=True))
    stds = dict(zip(identified.parameter_names, identified.std, strict=True))

    def relative(name: str) -> float:
        value = abs(values[name])
        return k_sigma * stds[name] / value if value > 0.0 else math.inf

    if identified.order == 2:
        return {"gain": relative("b0"), "damping": relative("a1"), "stiffness": relative("a0")}
    return {"gain": relative("b0"), "pole": relative("a0")}


def coloured_noise_std(model: Identified, t: ArrayLike, u: ArrayLike, y: ArrayLike, *, source: str = "data") -> tuple[float, ...]:
    """Standard deviations of the free parameters when the output noise is coloured (Newey-West).

    The white-noise ``sigma^2 (J^T J)^-1`` of :func:`identify` understates the spread when the
    noise is correlated in time: an angle from the complementary filter (Eq. 1-2) carries
    accelerometer noise low-pass filtered at ``1/t_c`` and the gyro's integrated noise, and its
    output-error estimates spread about six times wider than that formula says. This is the
    sandwich ``(J^T J)^-1 S (J^T J)^-1`` with ``S`` the Bartlett-weighted sum of the lagged products
    of the score ``J_k r_k`` up to lag ``L``; ``L`` is three times the first lag at which the residual's
    autocorrelation falls inside its whiteness band ``±2/sqrt(N)`` (at most ``N/4``). On white noise
    ``L = 3`` and the result is the white-noise one.

    Parameters
    ----------
    model : the estimate :func:`identify` returned for this record
    t, u, y : the estimation record itself [s, input unit, rad or rad/s]
    source : where the data came from (a file name), for error messages

    Returns
    -------
    tuple of float
        Standard deviations in :attr:`Identified.parameter_names` order; infinite along directions
        the record does not excite.
    """
    _, uu, yy, ts = _record(t, u, y, source)
    x = np.array(model.parameters)
    ud = _delayed(uu, model.delay)
    jac = _sensitivities(x, ud, ts)
    r = yy - _output(x, ud, ts)
    meat = long_run_covariance(jac, r)
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    excited = sv > sv[0] * 1e-12
    bread = vt[excited].T / sv[excited] ** 2 @ vt[excited]  # (J^T J)^-1 on the excited subspace
    variance = np.diag(bread @ meat @ bread).copy()
    variance[np.sum(vt[~excited] ** 2, axis=0) > 1e-12] = math.inf
    return tuple(float(s) for s in np.sqrt(np.maximum(variance, 0.0)))


def long_run_covariance(regressors: ArrayLike, residual: ArrayLike) -> FloatArray:
    """Newey-West long-run covariance ``S`` of the scores ``z_k r_k`` (rows of ``regressors`` times ``residual``).

    ``S`` is the Bartlett-weighted sum of the lagged products of the score up to lag ``L``; ``L`` is three
    times the first lag at which the residual's autocorrelation falls inside its whiteness band
    ``±2/sqrt(N)`` (at most ``N/4``). On white noise ``L = 3``.
    """
    jac = np.asarray(regressors, dtype=float)
    r = np.asarray(residual, dtype=float)
    n = r.size
    size = 2 * n  # zero padding: the FFT products are the linear (not circular) correlations
    autocorr = np.fft.irfft(np.abs(np.fft.rfft(r, size)) ** 2, size)[: n // 4 + 1]
    white = np.abs(autocorr) < 2.0 * math.sqrt(1.0 / n) * autocorr[0]
    lags = min(3 * max(1, int(np.argmax(white)) if white.any() else n // 4), n // 4)
    score = jac * r[:, None]
    spectrum = np.fft.rfft(score, size, axis=0)
    products = np.fft.irfft(np.conj(spectrum)[:, :, None] * spectrum[:, None, :], size, axis=0)[: lags + 1]
    weights = 1.0 - np.arange(1, lags + 1) / (lags + 1.0)
    meat = products[0] + np.einsum("l,lij->ij", weights, products[1:] + np.transpose(products[1:], (0, 2, 1)))
    return np.asarray(meat, dtype=np.float64)


def _whole(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _names(order: int) -> tuple[str, ...]:
    return ("b0", "a1", "a0", "offset") if order == 2 else ("b0", "a0", "offset")


def _record(t: ArrayLike, u: ArrayLike, y: ArrayLike | None, source: str) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Validated ``(t, u, y, sample_time)``; ``y`` is empty when not given."""
    tt = _signal(t, source, "t")
    uu = _signal(u, source, "u")
    yy = np.empty(0) if y is None else _signal(y, source, "y")
    for field, x in (("u", uu), ("y", yy)) if y is not None else (("u", uu),):
        if x.size != tt.size:
            raise InputError(source, field, f"{x.size} samples", f"{tt.size} samples, one per time in t")
    if tt.size < 2:
        raise InputError(source, "t", f"{tt.size} samples", "at least 2 samples")
    step = np.diff(tt)
    if np.any(step <= 0.0):
        i = int(np.argmax(step <= 0.0)) + 1
        raise InputError(source, "t", float(tt[i]), f"strictly increasing times (sample {i} is not after sample {i - 1})")
    ts = float((tt[-1] - tt[0]) / (tt.size - 1))
    jitter = np.abs(step - ts) / ts
    if np.any(jitter > SAMPLE_TIME_TOLERANCE):
        i = int(np.argmax(jitter))
        raise InputError(source, "t", f"interval {step[i]:g} s at sample {i}", f"uniform sampling within 1 % of {ts:g} s")
    return tt, uu, yy, ts


def _signal(value: ArrayLike, source: str, field: str) -> FloatArray:
    try:
        x = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(source, field, type(value).__name__, "a one-dimensional array of numbers") from None
    if x.ndim != 1:
        raise InputError(source, field, f"array of shape {x.shape}", "a one-dimensional array of numbers")
    bad = ~np.isfinite(x)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise InputError(source, field, float(x[i]), f"finite values (first bad sample at index {i})")
    return x


def _delayed(u: FloatArray, delay: int) -> FloatArray:
    """``u[k - delay]``, zero (hover) before the record."""
    if delay == 0:
        return u
    return np.concatenate((np.zeros(delay), u[:-delay]))


def _zoh_response(num: ArrayLike, den: ArrayLike, u: FloatArray, ts: float) -> FloatArray:
    """Exact ZOH-sampled response from rest of ``num(s)/den(s)`` (proper) to ``u`` held over each sample."""
    numd, dend, _ = scipy.signal.cont2discrete((np.asarray(num, dtype=float), np.asarray(den, dtype=float)), ts, method="zoh")
    return np.asarray(scipy.signal.lfilter(np.ravel(numd), np.ravel(dend), u), dtype=float)


def _output(x: FloatArray, ud: FloatArray, ts: float) -> FloatArray:
    """Model output for parameters ``x = (b0, a..., offset)`` and delayed input ``ud``."""
    return np.asarray(x[0] * _zoh_response([1.0], [1.0, *x[1:-1]], ud, ts) + x[-1], dtype=np.float64)


def _sensitivities(x: FloatArray, ud: FloatArray, ts: float) -> FloatArray:
    """Jacobian of :func:`_output`: ``dG/db0 = 1/den``, ``dG/da_i = -b0 s^i / den^2``, d/d(offset) = 1.

    The parameter derivative of a ZOH-sampled response is the ZOH-sampled response of the
    derivative system, so each column is exact.
    """
    den = np.array([1.0, *x[1:-1]])
    den2 = np.polymul(den, den)
    order = den.size - 1
    cols = [_zoh_response([1.0], den, ud, ts)]
    for power in range(order - 1, -1, -1):  # a_{order-1} ... a_0, the order of x
        s_power = np.zeros(power + 1)
        s_power[0] = 1.0
        cols.append(-x[0] * _zoh_response(s_power, den2, ud, ts))
    cols.append(np.ones_like(ud))
    return np.column_stack(cols)


def _gain_and_offset(den: FloatArray, ud: FloatArray, y: FloatArray, ts: float) -> tuple[float, float]:
    """Least-squares ``b0`` and offset for a fixed denominator (the output is linear in both)."""
    basis = np.column_stack((_zoh_response([1.0], den, ud, ts), np.ones_like(ud)))
    (b0, offset), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return float(b0), float(offset)


def _initial_denominator(ud: FloatArray, y: FloatArray, order: int, ts: float) -> FloatArray:
    """The candidate denominator with the smallest simulated output error.

    Candidates are the state-variable-filter estimates at each corner ``lam`` of
    ``_SVF_BANDWIDTHS`` below a tenth of Nyquist, and ``(s + lam)^order`` itself as a fallback.
    """
    nyquist = math.pi / ts
    best, best_cost = np.poly(np.full(order, -1.0)).astype(np.float64), math.inf
    with np.errstate(over="ignore", invalid="ignore"):
        for lam in _SVF_BANDWIDTHS:
            candidates = [np.poly(np.full(order, -lam)).astype(np.float64)]
            if lam < 0.1 * nyquist:
                candidates.append(_svf_denominator(ud, y, order, ts, lam))
            for den in candidates:
                if not np.all(np.isfinite(den)):
                    continue
                b0, offset = _gain_and_offset(den, ud, y, ts)
                cost = float(np.sum((y - _output(np.array([b0, *den[1:], offset]), ud, ts)) ** 2))
                if cost < best_cost:
                    best, best_cost = den, cost
    return np.asarray(best, dtype=float)


def _svf_denominator(ud: FloatArray, y: FloatArray, order: int, ts: float, lam: float) -> FloatArray:
    """Linear least-squares estimate of ``den`` from signals filtered by ``lam^n s^k / (s + lam)^n``.

    ``y^(n) = -a_{n-1} y^(n-1) - ... - a_0 y + b0 u + a_0 offset`` holds for the filtered signals
    once the filters' start-up transient has died out; that transient is left out of the fit.
    """
    filt = np.poly(np.full(order, -lam))
    gain = lam**order

    def derivative(x: FloatArray, k: int) -> FloatArray:
        num = np.zeros(k + 1)
        num[0] = gain
        return _zoh_response(num, filt, x, ts)

    skip = min(math.ceil(5.0 / (lam * ts)), y.size // 2)
    regressors = np.column_stack([derivative(y, k) for k in range(order)] + [derivative(ud, 0), derivative(np.ones_like(y), 0)])
    target = derivative(y, order)
    theta, *_ = np.linalg.lstsq(regressors[skip:], target[skip:], rcond=None)
    a_low_first = -theta[:order]  # a_0 ... a_{n-1}
    return np.concatenate(([1.0], a_low_first[::-1]))


def _standard_deviations(jac: FloatArray, residual: FloatArray, n_params: int) -> FloatArray:
    """``sqrt(diag(sigma^2 (J^T J)^-1))`` through the SVD of ``J``; infinite along unexcited directions."""
    sigma2 = float(residual @ residual) / max(residual.size - n_params, 1)
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    excited = sv > sv[0] * 1e-12
    variance = sigma2 * ((vt[excited].T ** 2) @ (1.0 / sv[excited] ** 2))
    variance[np.sum(vt[~excited] ** 2, axis=0) > 1e-12] = math.inf
    return np.asarray(np.sqrt(variance), dtype=np.float64)
