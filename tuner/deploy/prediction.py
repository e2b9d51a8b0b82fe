"""What a deploy expects of the rig before it flies: the spin check's doublets and the run's tubes of predicted responses.

Both are data handed to the loop (:mod:`runtime.spin_check`, :mod:`runtime.runaway`), made here from
what the deploy already has: the rig file's nominal models and, for every gain file whatever its
family, the fresh judgement on the rig's uncertainty set (:mod:`tuner.deploy.validate`), whose
step responses on every scenario are kept for this.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray
from scipy.signal import oaconvolve

from plant.rig import Rig
from plant.uncertainty import nominal_scenario
from runtime.profile import Profile
from runtime.runaway import MARGIN, Tube
from runtime.spin_check import PULSE, QUIET, UNSTABLE_HOLD, UNSTABLE_PULSE, Pulse, SpinCheck
from tuner.deploy.validate import Judged

__all__ = ["PEAK", "open_loop_stable", "pulse", "spin_check", "tube", "tubes"]

PEAK = {"pitch": math.radians(3.0), "roll": math.radians(3.0), "yaw": math.radians(10.0)}
"""The spin check's predicted peak response per axis [rad, yaw rad/s]: well above IMU noise, far inside the envelope."""


def _response(rig: Rig, axis: str, commands: NDArray[np.float64]) -> NDArray[np.float64]:
    """The nominal model's output per tick for ``commands`` [PWM] per tick, from rest (the evaluator's timing)."""
    d = nominal_scenario(rig, axis).discrete(rig.sample_time)
    x = np.zeros(d.phi.shape[0])
    y = np.zeros(commands.size)
    for k in range(commands.size):
        y[k] = float(d.cy @ x)
        u = commands[k - d.delay] if k >= d.delay else 0.0
        x = d.phi @ x + d.gamma * u
    return y


def pulse(rig: Rig, axis: str) -> Pulse:
    """The doublet of ``axis``: its amplitude makes the predicted peak :data:`PEAK`, at most a fifth of ``u_max``.

    On an axis unstable without its law (:func:`open_loop_stable`) the doublet is :data:`UNSTABLE_PULSE` each half
    and its window ends with it (no rest: the response peaks at the window's end); :data:`UNSTABLE_HOLD` of the law
    holding the axis follow (:class:`runtime.spin_check.Pulse`).
    """
    ts = rig.sample_time
    unstable = not open_loop_stable(rig, axis)
    half = round((UNSTABLE_PULSE if unstable else PULSE) / ts)
    rest = 0 if unstable else round(QUIET / ts)
    shape = np.concatenate((np.ones(half), -np.ones(half), np.zeros(rest)))
    unit = _response(rig, axis, shape)
    amplitude = min(PEAK[axis] / float(np.max(np.abs(unit))), 0.2 * rig.u_max)
    commands = amplitude * np.concatenate((shape, np.zeros(round(UNSTABLE_HOLD / ts) if unstable else 0)))
    return Pulse(axis, amplitude, tuple(float(v) for v in commands), tuple(float(v) for v in amplitude * unit), unstable)


def open_loop_stable(rig: Rig, axis: str) -> bool:
    """Whether the nominal model of ``axis`` stays put without its law (every pole in the left half-plane)."""
    return bool(np.all(np.real(rig.nominal_model(axis)[1].poles()) < 0.0))


def spin_check(rig: Rig, axes: list[str]) -> SpinCheck:
    """The spin check of ``axes`` (those with a law): the axes unstable without their law first, then the rig's order.

    An unstable axis (an inverted rig's pitch and roll, ``cg_offset < 0``) is pulsed before any stable one, so that
    it is left open loop no longer than the ramp and its own window; after its window its law holds it
    (:mod:`runtime.spin_check`).
    """
    order = sorted((a for a in ("pitch", "roll", "yaw") if a in axes), key=lambda a: open_loop_stable(rig, a))
    return SpinCheck(tuple(pulse(rig, a) for a in order), rig.name)


def tube(judged: Judged, profile: Profile, sample_time: float) -> Tube:
    """The tube of ``judged``'s axis: every scenario's step response, superposed over the profile's reference.

    The fresh judgement simulated a step of the spec's size from rest on every scenario; the loop is linear
    while it does not saturate (which the judgement's peak |u| rules out at that size), so a scenario's
    response to the profile's piecewise-constant reference ``r`` is ``r * g`` (a convolution), ``g`` the
    difference of its unit step response, held at its last value beyond the judged horizon.
    """
    axis = judged.file.axis
    ev = judged.assessment.evaluation
    if ev.y is None:
        raise ValueError("the judgement kept no trajectories")
    unit = ev.y[0] / judged.spec.requirements(axis).step  # (S, H) per unit of reference
    impulse = np.diff(unit, axis=1, prepend=0.0)
    ticks = max(1, math.ceil(profile.end / sample_time - 1e-9) + 1)
    t = np.arange(ticks) * sample_time
    index = np.clip(np.searchsorted(np.asarray(profile.times), t + 1e-9, side="right") - 1, 0, None)
    values = profile.references.get(axis)
    r = np.asarray(values, dtype=np.float64)[index] if values else np.zeros(ticks)
    predicted = oaconvolve(r[None, :], impulse, axes=1)[:, :ticks]
    return Tube(predicted.min(axis=0), predicted.max(axis=0), MARGIN[axis])


def tubes(judged: Mapping[str, Judged], profile: Profile, sample_time: float) -> dict[str, Tube]:
    """Per axis with a law, its tube; an axis the profile also excites open loop (``u_<axis>``) has none.

    No prediction covers an excitation's response, so such an axis is watched by the envelope and the ceiling alone.
    """
    return {
        axis: tube(j, profile, sample_time)
        for axis, j in judged.items()
        if not any(v != 0.0 for v in profile.excitations.get(axis, ()))
    }
