"""Excitation signals for system identification: PRBS, chirp, multistep and pulse inputs (paper §3.1.1, §3.2.1).

Every generator returns ``(t, u)``: times ``t`` [s] from 0 to ``duration`` inclusive at ``sample_time``,
and the per-axis command ``u`` [servo PWM] as a deviation around the hover throttle, so the signal is
added to the base throttle by the mixer. Generators are pure: the same arguments give the same arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from plant.errors import InputError

__all__ = ["chirp", "multistep", "prbs", "pulse"]

FloatArray = NDArray[np.float64]

_SOURCE = "excitation"


def prbs(
    duration: float, sample_time: float, amplitude: float, seed: int = 0, min_hold: float = 0.1
) -> tuple[FloatArray, FloatArray]:
    """Pseudo-random binary sequence: ``±amplitude``, switching only at multiples of ``min_hold``.

    Each clock period of ``min_hold`` takes a fair random sign from a generator seeded with
    ``seed``; equal consecutive signs merge, so every level is held for at least ``min_hold``. Its
    spectrum is flat up to about ``0.4 / min_hold`` Hz: pick ``min_hold`` near a third of the
    rise time of the axis to excite its modes (0.1 s for the 100 Hz pitch rig, Eq. 15).

    Parameters
    ----------
    duration : length of the record [s]
    sample_time : sample period [s]
    amplitude : level [servo PWM around hover]
    seed : seed of the random generator
    min_hold : clock period, the shortest time a level is held [s]; rounded to whole samples

    Returns
    -------
    t : times [s]
    u : command [servo PWM around hover]

    Examples
    --------
    >>> t, u = prbs(10.0, 0.01, 5.0, seed=1, min_hold=0.2)
    >>> sorted(set(u.tolist()))
    [-5.0, 5.0]
    """
    t = _time(duration, sample_time)
    _positive("amplitude", amplitude)
    hold = _hold_samples("min_hold", min_hold, sample_time, duration)
    rng = np.random.default_rng(seed)
    signs = rng.choice(np.array([-1.0, 1.0]), size=math.ceil(t.size / hold))
    return t, amplitude * np.repeat(signs, hold)[: t.size]


def chirp(duration: float, sample_time: float, amplitude: float, f0: float, f1: float) -> tuple[FloatArray, FloatArray]:
    """Linear frequency sweep ``amplitude sin(2 pi (f0 t + (f1 - f0) t^2 / (2 duration)))``.

    Parameters
    ----------
    duration : length of the record [s]
    sample_time : sample period [s]
    amplitude : peak command [servo PWM around hover]
    f0, f1 : start and end frequency [Hz], ``0 <= f0 < f1 < 1 / (2 sample_time)`` (Nyquist)

    Returns
    -------
    t : times [s]
    u : command [servo PWM around hover], starting at 0
    """
    t = _time(duration, sample_time)
    _positive("amplitude", amplitude)
    nyquist = 0.5 / sample_time
    if not (math.isfinite(f0) and f0 >= 0.0):
        raise InputError(_SOURCE, "f0", f0, "a finite frequency >= 0 Hz")
    if not (math.isfinite(f1) and f0 < f1 < nyquist):
        raise InputError(_SOURCE, "f1", f1, f"a frequency above f0 = {f0:g} Hz and below Nyquist ({nyquist:g} Hz)")
    phase = 2.0 * math.pi * (f0 * t + (f1 - f0) * t**2 / (2.0 * duration))
    return t, amplitude * np.sin(phase)


def multistep(
    duration: float,
    sample_time: float,
    amplitude: float,
    seed: int = 0,
    *,
    hold: tuple[float, float] = (1.0, 4.0),
) -> tuple[FloatArray, FloatArray]:
    """Random staircase: levels uniform in ``[-amplitude, amplitude]``, each held for a time in ``hold``.

    The paper's yaw cross-validation record is of this kind (§3.2.1, Fig. 9).

    Parameters
    ----------
    duration : length of the record [s]
    sample_time : sample period [s]
    amplitude : largest level [servo PWM around hover]
    seed : seed of the random generator
    hold : shortest and longest time a level is held [s]; each hold is drawn uniformly between
        them. Make the shortest a few time constants of the axis so every step settles.

    Returns
    -------
    t : times [s]
    u : command [servo PWM around hover]
    """
    t = _time(duration, sample_time)
    _positive("amplitude", amplitude)
    shortest, longest = hold
    lo = _hold_samples("hold", shortest, sample_time, duration)
    if not (math.isfinite(longest) and longest >= shortest):
        raise InputError(_SOURCE, "hold", hold, "(shortest, longest) with shortest <= longest")
    hi = max(lo, round(longest / sample_time))
    rng = np.random.default_rng(seed)
    u = np.empty(t.size)
    start = 0
    while start < t.size:
        stop = start + int(rng.integers(lo, hi + 1))
        u[start:stop] = rng.uniform(-amplitude, amplitude)
        start = stop
    return t, u


def pulse(
    duration: float, sample_time: float, amplitude: float, start: float = 1.0, width: float = 5.0
) -> tuple[FloatArray, FloatArray]:
    """Rectangular pulse: ``amplitude`` for ``start <= t < start + width``, 0 elsewhere (paper §3.2.1, Fig. 7).

    Parameters
    ----------
    duration : length of the record [s]
    sample_time : sample period [s]
    amplitude : pulse height [servo PWM around hover]
    start : time the pulse begins [s]
    width : length of the pulse [s]; it must end inside the record

    Returns
    -------
    t : times [s]
    u : command [servo PWM around hover]
    """
    t = _time(duration, sample_time)
    if not (math.isfinite(amplitude) and amplitude != 0.0):
        raise InputError(_SOURCE, "amplitude", amplitude, "a finite, non-zero pulse height [PWM]")
    if not (math.isfinite(start) and 0.0 <= start < duration):
        raise InputError(_SOURCE, "start", start, f"a time in [0, {duration:g}) s")
    if not (math.isfinite(width) and sample_time <= width <= duration - start):
        raise InputError(_SOURCE, "width", width, f"at least one sample and at most {duration - start:g} s")
    on = (t >= start - 0.5 * sample_time) & (t < start + width - 0.5 * sample_time)
    return t, np.where(on, amplitude, 0.0)


def _time(duration: float, sample_time: float) -> FloatArray:
    if not (math.isfinite(sample_time) and sample_time > 0.0):
        raise InputError(_SOURCE, "sample_time", sample_time, "a finite sample period > 0 s")
    if not (math.isfinite(duration) and duration >= 2.0 * sample_time):
        raise InputError(_SOURCE, "duration", duration, f"a finite length of at least two samples ({2 * sample_time:g} s)")
    return np.arange(round(duration / sample_time) + 1, dtype=np.float64) * sample_time


def _positive(field: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise InputError(_SOURCE, field, value, "a finite value > 0 [PWM]")


def _hold_samples(field: str, hold: float, sample_time: float, duration: float) -> int:
    if not (math.isfinite(hold) and sample_time <= hold <= duration):
        raise InputError(_SOURCE, field, hold, f"a hold time between one sample ({sample_time:g} s) and the duration")
    return max(1, round(hold / sample_time))
