"""The 2-DOF law's reference model, batched: ``(y_ref, ydot_ref, u_ff)`` of a unit step, per trajectory duration T.

What :class:`runtime.model_following.ModelFollowingLaw` computes tick by tick for a step from rest at
t = 0 depends only on T and the nominal model, not on the plant it runs on, so the evaluator
computes it once per candidate and runs only the feedback per scenario. The arithmetic is
:func:`runtime.model_following.feedforward` compiled with numba and the evaluator's
:func:`tuner.judge.evaluator.plant_step`; a step of size r is r times the unit profile (the
reference model is linear). :func:`nominal_model` builds the model from a rig (Eq. 15/20, 22-23).
"""

from __future__ import annotations

import types
from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import NDArray

from plant.errors import InputError
from plant.models import discretise
from plant.rig import MAX_DELAY, Rig
from plant.uncertainty import nominal_scenario
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains, NominalModel, feedforward, smooth_step

__all__ = ["PROFILE_COLUMNS", "constant_profile", "law_profiles", "nominal_model", "unit_profiles"]

PROFILE_COLUMNS = ("r", "rdot", "u_ff")
"""Columns of a profile: the law's reference [per unit step], its rate [1/s] and the feedforward [PWM per unit step]."""

_smooth = numba.njit(inline="always")(smooth_step)
# the runtime's own feedforward, compiled with its call of smooth_step bound to the compiled one
_feedforward = numba.njit(inline="always")(
    types.FunctionType(feedforward.__code__, {**feedforward.__globals__, "smooth_step": _smooth}, "feedforward")
)


def nominal_model(rig: Rig, axis: str) -> NominalModel:
    """The nominal model of ``axis``: the rig's first model, its actuator and nominal delay, ZOH at the rig's Ts."""
    sc = nominal_scenario(rig, axis)
    if len(sc.plant.num) != 1:
        raise InputError(
            rig.source,
            f"models.{axis}.{sc.model}.num",
            list(sc.plant.num),
            "an all-pole model (one numerator coefficient) to invert",
        )
    d = discretise(sc.plant, sc.actuator.gain, sc.actuator.tau, rig.sample_time, sc.delay)
    return NominalModel(
        sc.plant.num, sc.plant.den, sc.actuator.gain, sc.actuator.tau, sc.delay, rig.sample_time,
        tuple(tuple(float(v) for v in row) for row in d.phi), tuple(float(v) for v in d.gamma),
        tuple(float(v) for v in d.cy), tuple(float(v) for v in d.cd),
    )  # fmt: skip


@numba.njit(cache=True)
def _profiles(
    durations: NDArray[np.float64],
    p: NDArray[np.float64],
    phi: NDArray[np.float64],
    gamma: NDArray[np.float64],
    cy: NDArray[np.float64],
    cd: NDArray[np.float64],
    delay: int,
    ts: float,
    out: NDArray[np.float64],
) -> None:
    n = out.shape[1]
    for c in range(durations.shape[0]):
        ring = np.zeros(MAX_DELAY + 1)
        x0 = 0.0
        x1 = 0.0
        x2 = 0.0
        for k in range(n):
            u_ff = _feedforward(p[0], p[1], p[2], p[3], 0.0, 1.0, durations[c], (k + 0.5) * ts)
            out[c, k, 0] = cy[0] * x0 + cy[1] * x1 + cy[2] * x2
            out[c, k, 1] = cd[0] * x0 + cd[1] * x1 + cd[2] * x2
            out[c, k, 2] = u_ff
            ring[k % (MAX_DELAY + 1)] = u_ff
            ua = ring[(k - delay) % (MAX_DELAY + 1)] if k >= delay else 0.0
            x0, x1, x2 = (
                phi[0, 0] * x0 + phi[0, 1] * x1 + phi[0, 2] * x2 + gamma[0] * ua,
                phi[1, 0] * x0 + phi[1, 1] * x1 + phi[1, 2] * x2 + gamma[1] * ua,
                phi[2, 0] * x0 + phi[2, 1] * x1 + phi[2, 2] * x2 + gamma[2] * ua,
            )


def unit_profiles(model: NominalModel, durations: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Profiles (C, n, 3) of a unit step at t = 0 from rest, one per duration T [s] (:data:`PROFILE_COLUMNS`)."""
    if model.delay > MAX_DELAY:
        raise ValueError(f"nominal delay {model.delay} outside 0..{MAX_DELAY}")
    m = len(model.gamma)
    phi = np.zeros((3, 3))
    phi[:m, :m] = np.array(model.phi)
    pad = [np.zeros(3) for _ in range(3)]
    for v, src in zip(pad, (model.gamma, model.cy, model.cd), strict=True):
        v[:m] = src
    d = np.ascontiguousarray(np.asarray(durations, dtype=np.float64).reshape(-1))
    out = np.empty((d.shape[0], n, 3))
    _profiles(d, np.array(model.inverse()), phi, pad[0], pad[1], pad[2], model.delay, model.sample_time, out)
    return out


def constant_profile(n: int) -> NDArray[np.float64]:
    """The profile (1, n, 3) of a constant-reference law: ``r`` = 1, no rate, no feedforward."""
    out = np.zeros((1, n, 3))
    out[0, :, 0] = 1.0
    return out


def law_profiles(laws: Sequence[ServoGains | ModelFollowingGains], n: int) -> NDArray[np.float64]:
    """Profiles for a mix of laws: (1, n, 3) if none has a reference model, else (C, n, 3)."""
    if not any(isinstance(g, ModelFollowingGains) for g in laws):
        return constant_profile(n)
    out = np.empty((len(laws), n, 3))
    for i, g in enumerate(laws):
        out[i] = (
            unit_profiles(g.model, np.array([g.duration]), n)[0] if isinstance(g, ModelFollowingGains) else constant_profile(n)[0]
        )
    return out
