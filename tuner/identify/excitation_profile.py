"""Excitation profiles for `tune excite`: a PRBS, chirp or multistep command for one axis, inside the safety envelope.

The profile (:mod:`runtime.profile`, columns ``t, u_<axis>``) is what ``tune deploy --profile``
plays open loop, and the run log it leaves is what `tune identify` reads (paper §3.1.1, §3.2.1).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from plant import excitation
from plant.errors import InputError
from plant.models import discretise
from plant.rig import AXES, Rig
from runtime.profile import Profile
from runtime.safety import SafetyLimits

__all__ = ["DEFAULT_PEAK", "QUIET", "SIGNALS", "excitation_profile", "predicted_peak", "refuse_unstable", "rig_excitation"]

FloatArray = NDArray[np.float64]

SIGNALS = ("prbs", "chirp", "multistep")
"""Excitation signals `tune excite` writes (:mod:`plant.excitation`)."""

QUIET = 1.0
"""Time at rest [s] before an excitation starts: the record begins at rest, as identification assumes."""

DEFAULT_PEAK = 2.0 / 3.0
"""Largest predicted |pitch| or |roll| of a default-amplitude excitation, as a fraction of the safety envelope."""

# Defaults per axis, for the paper's rig (Eq. 15, 20 with Eq. 22-23): a 2 PWM step settles at 15 deg
# of pitch, 10 PWM at 1.5 rad/s of yaw rate. The PRBS clock is about a third of the rise time of the
# axis (pitch 0.3 s, yaw rate 1.8 s), the multistep holds a few time constants, and the chirp spans
# the modes (pitch 0.59 Hz, yaw pole 0.19 Hz) by a decade below and several times above.
_AMPLITUDE = {"pitch": 2.0, "roll": 2.0, "yaw": 10.0}  # PWM
_PRBS_HOLD = {"pitch": 0.1, "roll": 0.1, "yaw": 0.5}  # s
_MULTISTEP_HOLD = {"pitch": 1.0, "roll": 1.0, "yaw": 2.0}  # s, shortest; the longest is 4 times it
_CHIRP_BAND = {"pitch": (0.05, 2.0), "roll": (0.05, 2.0), "yaw": (0.02, 1.0)}  # Hz


def check_hold(hold: float | None, signal: str, duration: float, sample_time: float) -> None:
    """``--hold`` [s]: between one sample (``sample_time`` [s], the rig's) and a quarter of ``duration`` [s]; none for a
    chirp. ``tune serve`` runs it before it queues a job."""
    if hold is not None and signal == "chirp":
        raise InputError("option", "--hold", hold, "no hold for a chirp (it sweeps its band continuously)")
    if hold is not None and not (math.isfinite(hold) and sample_time <= hold <= duration / 4):
        raise InputError(
            "option", "--hold", hold, f"a hold time between one sample ({sample_time:g} s) and a quarter of the duration "
            f"({duration / 4:g} s; a multistep holds up to 4 times it)",
        )  # fmt: skip


def excitation_profile(
    axis: str,
    signal: str,
    sample_time: float,
    *,
    amplitude: float | None = None,
    duration: float = 60.0,
    hold: float | None = None,
    seed: int = 0,
) -> Profile:
    """An open-loop excitation of ``axis`` [PWM around hover], at rest for :data:`QUIET` s first.

    Parameters
    ----------
    axis : pitch, roll or yaw
    signal : prbs, chirp or multistep (:mod:`plant.excitation`)
    sample_time : the loop's period [s]; the signal changes only on its ticks
    amplitude : PRBS level, chirp peak or largest multistep level [PWM]; default 2 (pitch, roll), 10 (yaw)
    duration : length of the excitation [s]
    hold : PRBS clock period or shortest multistep hold [s] (the longest is 4 times it);
        default 0.1 s (pitch, roll) or 0.5 s (yaw) for a PRBS, 1 s or 2 s for a multistep
    seed : seed of the PRBS or multistep

    Returns
    -------
    Profile
        Breakpoints only where the command changes; the last value holds until the end.
    """
    if axis not in AXES:
        raise InputError("option", "--axis", axis, "one of " + ", ".join(AXES))
    amp = _AMPLITUDE[axis] if amplitude is None else amplitude
    check_hold(hold, signal, duration, sample_time)
    if signal == "prbs":
        t, u = excitation.prbs(duration, sample_time, amp, seed=seed, min_hold=_PRBS_HOLD[axis] if hold is None else hold)
    elif signal == "multistep":
        shortest = _MULTISTEP_HOLD[axis] if hold is None else hold
        t, u = excitation.multistep(duration, sample_time, amp, seed=seed, hold=(shortest, 4.0 * shortest))
    elif signal == "chirp":
        if hold is not None:
            raise InputError("option", "--hold", hold, "no hold for a chirp (it sweeps its band continuously)")
        t, u = excitation.chirp(duration, sample_time, amp, *_CHIRP_BAND[axis])
    else:
        raise InputError("option", "--signal", signal, "one of " + ", ".join(SIGNALS))
    t, u = t[:-1], u[:-1]  # the last sample is the end of the profile, not a value to hold
    changes = np.flatnonzero(np.r_[True, np.diff(u) != 0.0])
    times = (0.0, *(QUIET + float(t[i]) for i in changes))
    values = (0.0, *(float(u[i]) for i in changes))
    return Profile(times, QUIET + duration, excitations={axis: values})


def predicted_peak(rig: Rig, axis: str, profile: Profile) -> float | None:
    """Largest |output| [rad, yaw rad/s] the rig's nominal model predicts for ``profile``'s excitation of ``axis``.

    None when the nominal model is open-loop unstable (the profile must then be played under a
    stabilising design, and this prediction would mean nothing).
    """
    _, model = rig.nominal_model(axis)
    if np.any(np.real(model.poles()) >= 0.0):
        return None
    ts = rig.sample_time
    act = rig.actuator(axis)
    plant = discretise(model, act.gain, act.tau, ts, rig.delay)
    k = np.arange(round(profile.end / ts))
    u = np.array([profile.excitation(axis, profile.index(float(kk) * ts)) for kk in k])
    u = np.r_[np.zeros(rig.delay), u][: u.size]
    num, den = scipy.signal.ss2tf(plant.phi, plant.gamma[:, None], plant.cy[None, :], np.zeros((1, 1)))
    y = scipy.signal.lfilter(np.ravel(num), np.ravel(den), u)
    return float(np.max(np.abs(y)))


def rig_excitation(
    rig: Rig,
    axis: str,
    signal: str,
    *,
    amplitude: float | None = None,
    duration: float = 60.0,
    hold: float | None = None,
    seed: int = 0,
    limits: SafetyLimits | None = None,
) -> tuple[Profile, float | None]:
    """:func:`excitation_profile` at the rig's sample time, kept inside the safety envelope; and its predicted peak.

    For pitch and roll the rig's nominal model predicts the response (:func:`predicted_peak`). The
    default amplitude is scaled down, if need be, so that the prediction stays within
    :data:`DEFAULT_PEAK` of the envelope (the model is linear: the peak scales with the amplitude);
    an ``amplitude`` given whose prediction reaches the envelope is an :class:`InputError`. The peak
    is None for an open-loop unstable axis, which must be excited under a stabilising design.
    """
    envelope = (limits or SafetyLimits()).envelope
    profile = excitation_profile(axis, signal, rig.sample_time, amplitude=amplitude, duration=duration, hold=hold, seed=seed)
    peak = predicted_peak(rig, axis, profile)
    if peak is None or axis == "yaw" or peak < (envelope if amplitude is not None else DEFAULT_PEAK * envelope):
        return profile, peak
    if amplitude is not None:
        raise InputError(
            "option", "--amplitude", amplitude,
            f"a level whose response stays inside the ±{math.degrees(envelope):g} deg safety envelope "
            f"(the rig's nominal model predicts {math.degrees(peak):.1f} deg)",
        )  # fmt: skip
    scaled = _AMPLITUDE[axis] * DEFAULT_PEAK * envelope / peak
    profile = excitation_profile(axis, signal, rig.sample_time, amplitude=scaled, duration=duration, hold=hold, seed=seed)
    return profile, predicted_peak(rig, axis, profile)


def refuse_unstable(rig: Rig, axis: str) -> None:
    """Refuse an open-loop excitation of an axis whose nominal model is open-loop unstable (the inverted rig, Eq. 13).

    Without a law such an axis leaves the envelope by itself, from any start, whatever the excitation; it is
    identified in closed loop (`tune autotune`, or `tune identify --closed-loop GAIN_FILE`).
    """
    name, model = rig.nominal_model(axis)
    unstable = [p for p in model.poles() if p.real >= 0.0]
    if unstable:
        pole = max(unstable, key=lambda p: p.real)
        raise InputError(
            rig.source, f"models.{axis}", f"{name} model with a pole at {pole.real:+.3g} 1/s",
            f"an axis that is open-loop stable for an open-loop excitation: {axis} of rig {rig.name!r} leaves the envelope "
            f"by itself without a law; identify it in closed loop: tune autotune --axis {axis} (or tune deploy GAIN_FILE "
            "--profile ..., then tune identify --closed-loop GAIN_FILE)",
        )  # fmt: skip
