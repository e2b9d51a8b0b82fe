"""The ``gains`` block of a ``2dof`` gain file: T, the feedback gains and the nominal model, validated and converted once.

Keys (units): ``T`` [s] the duration of the 7th-order reference step; ``kp`` [PWM/rad], ``ki``
[PWM/(rad s)], ``kd`` [PWM s/rad], ``tf`` [s] the PID on the tracking error (yaw: rad -> rad/s,
``kd = tf = 0``); ``model`` the nominal model (:func:`tuner.design.families.model_record`): the
continuous model the feedforward inverts and its ZOH form the reference model runs. The runtime
runs the recorded ``phi, gamma, cy, cd`` as written (bit for bit); they are refused unless they are
the ZOH form of the recorded continuous model at the file's sample time (to 1e-9, relative).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from plant.errors import InputError, finite, shown
from plant.models import TransferFunction, discretise
from plant.rig import MAX_DELAY
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains, NominalModel

__all__ = ["KEYS", "MODEL_KEYS", "law_2dof", "validated_2dof"]

KEYS = ("T", "kp", "ki", "kd", "tf", "model")
MODEL_KEYS = ("num", "den", "actuator_gain", "actuator_tau", "delay", "sample_time", "phi", "gamma", "cy", "cd", "units")
_ZOH_RTOL = 1e-9


def _num(value: object, source: str, field: str, *, positive: bool = False) -> float:
    if not finite(value):
        raise InputError(source, field, shown(value), "a finite number")
    if value < 0 or (positive and value == 0):
        raise InputError(source, field, value, "a positive number" if positive else "a number >= 0")
    return float(value)


def _vector(value: object, n: int, source: str, field: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n or not all(finite(v) for v in value):
        raise InputError(source, field, shown(value), f"a list of {n} finite numbers (the model has {n} states)")
    return [float(v) for v in value]


def validated_2dof(raw: dict[str, Any], axis: str, sample_time: float, source: str) -> dict[str, Any]:
    """Validate a ``2dof`` gains block; returns it with every number a float. Raises :class:`InputError`."""
    for key in raw:
        if key not in KEYS:
            raise InputError(source, f"gains.{key}", raw[key], f"only {', '.join(KEYS)} for 2dof")
    out: dict[str, Any] = {}
    for key in ("T", "kp", "ki"):
        if key not in raw:
            raise InputError(
                source, f"gains.{key}", None, f"a value for {key} (2dof needs T, kp, ki, model; kd, tf on pitch/roll)"
            )
    out["T"] = _num(raw["T"], source, "gains.T", positive=True)
    for key in ("kp", "ki", "kd", "tf"):
        out[key] = _num(raw.get(key, 0.0), source, f"gains.{key}")
    if axis == "yaw" and out["kd"] != 0.0:
        raise InputError(source, "gains.kd", out["kd"], "0 on yaw: the gyro measures the yaw rate, not its derivative")
    out["model"] = _model(raw.get("model"), axis, sample_time, source)
    return out


def _model(raw: object, axis: str, sample_time: float, source: str) -> dict[str, Any]:
    f = "gains.model"
    if not isinstance(raw, dict):
        raise InputError(source, f, raw, "an object with the nominal model (num, den, actuator_gain, actuator_tau, delay, ...)")
    for key in raw:
        if key not in MODEL_KEYS:
            raise InputError(source, f"{f}.{key}", raw[key], f"only {', '.join(MODEL_KEYS)}")
    tf = TransferFunction.checked(raw.get("num"), raw.get("den"), source, f)
    order = 1 if axis == "yaw" else 2
    if tf.order != order:
        raise InputError(source, f"{f}.den", list(tf.den), f"a denominator of order {order} for {axis}")
    if len(tf.num) != 1:
        raise InputError(source, f"{f}.num", list(tf.num), "one coefficient: the feedforward inverts an all-pole model")
    gain = _num(raw.get("actuator_gain"), source, f"{f}.actuator_gain", positive=True)
    tau = _num(raw.get("actuator_tau"), source, f"{f}.actuator_tau", positive=True)
    delay = raw.get("delay")
    if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= MAX_DELAY:
        raise InputError(source, f"{f}.delay", delay, f"an integer number of samples in 0..{MAX_DELAY}")
    ts = _num(raw.get("sample_time"), source, f"{f}.sample_time", positive=True)
    if abs(ts - sample_time) > 1e-12 * sample_time:
        raise InputError(source, f"{f}.sample_time", ts, f"the file's sample_time {sample_time:g} s (a model for this loop)")
    n = order + 1
    phi_raw = raw.get("phi")
    if not isinstance(phi_raw, list) or len(phi_raw) != n:
        raise InputError(source, f"{f}.phi", shown(phi_raw), f"a {n} x {n} matrix (a list of {n} rows)")
    phi = [_vector(row, n, source, f"{f}.phi") for row in phi_raw]
    vectors = {k: _vector(raw.get(k), n, source, f"{f}.{k}") for k in ("gamma", "cy", "cd")}
    zoh = discretise(tf, gain, tau, ts, delay)
    for key, got, want in (("phi", phi, zoh.phi), *((k, vectors[k], getattr(zoh, k)) for k in ("gamma", "cy", "cd"))):
        scale = float(np.max(np.abs(want)))
        if not np.allclose(np.array(got), want, rtol=0.0, atol=_ZOH_RTOL * scale):
            raise InputError(
                source, f"{f}.{key}", shown(got), f"the ZOH form of the recorded model at {ts:g} s (to {_ZOH_RTOL:g}, relative)"
            )
    return {
        "num": list(tf.num), "den": list(tf.den), "actuator_gain": gain, "actuator_tau": tau, "delay": delay,
        "sample_time": ts, "phi": phi, **vectors, **({"units": raw["units"]} if "units" in raw else {}),
    }  # fmt: skip


def law_2dof(gains: dict[str, Any], u_max: float) -> ModelFollowingGains:
    """The law of a validated block (converted once, at load)."""
    m = gains["model"]
    model = NominalModel(
        tuple(m["num"]), tuple(m["den"]), m["actuator_gain"], m["actuator_tau"], m["delay"], m["sample_time"],
        tuple(tuple(r) for r in m["phi"]), tuple(m["gamma"]), tuple(m["cy"]), tuple(m["cd"]),
    )  # fmt: skip
    feedback = ServoGains(gains["kp"], gains["kp"], gains["ki"], gains["kd"], gains["tf"], u_max)
    return ModelFollowingGains(feedback, gains["T"], model)
