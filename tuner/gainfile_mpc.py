"""The ``gains`` block of an ``mpc`` gain file: the prediction model, the weights, the horizon and the observer noise.

Keys (units; the equations are :mod:`runtime.mpc_model`'s)::

    q_y      [PWM^2/rad^2]     weight on (y - r)^2
    q_v      [PWM^2 s^2/rad^2] weight on ydot^2
    r_u      [1]               weight on (u - u_s)^2, positive (the QP's Hessian is then positive definite)
    r_du     [1]               weight on (u[k] - u[k-1])^2
    horizon  [samples]         N, 1..200
    sigma_y [rad], sigma_ydot [rad/s], sigma_u [PWM], sigma_d [PWM]   the steady-state Kalman filter's noise levels
    model    phi (3 x 3), gamma, cy, cd (3 each), delay [samples], sample_time [s]: the ZOH prediction model

With the file's ``u_max`` [PWM] (the QP's box) and ``sample_time`` [s] these are everything the law
needs: its matrices (Riccati terminal cost, condensed QP, Kalman gain) are computed from them once,
at load, by the same :func:`runtime.mpc_model.build` the runtime calls, so the law that runs is bit
for bit the law that was judged. Loading refuses a wrong shape, a horizon of 0, a weight that is not
positive (definite), and a model sampled at another rate than the file's loop, each in one line
naming the file and the ``gains.`` field (the law constructor's own checks, re-labelled).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from plant.errors import InputError, finite, shown
from runtime.mpc import MpcGains
from runtime.mpc_model import MpcModel, MpcTuning, validated
from runtime.robust_ff import RobustFfGains

__all__ = [
    "KEYS", "MODEL_KEYS", "UNITS", "checked_law", "law_mpc", "model_of", "model_record", "mpc_record", "validated_model",
    "validated_mpc", "validated_numbers",
]  # fmt: skip

WEIGHTS = ("q_y", "q_v", "r_u", "r_du")
NOISE = ("sigma_y", "sigma_ydot", "sigma_u", "sigma_d")
KEYS = (*WEIGHTS, "horizon", *NOISE, "model", "units")
MODEL_KEYS = ("phi", "gamma", "cy", "cd", "delay", "sample_time", "units")
UNITS = (
    "q_y [PWM^2/rad^2] on (y - r)^2, q_v [PWM^2 s^2/rad^2] on ydot^2, r_u [1] on (u - u_s)^2, r_du [1] on (du)^2; "
    "horizon [samples]; sigma_y [rad], sigma_ydot [rad/s] measurement noise, sigma_u [PWM] input noise, "
    "sigma_d [PWM] disturbance random walk per sample (yaw: rad -> rad/s)"
)
MODEL_UNITS = (
    "x[k+1] = phi x[k] + gamma (u[k-delay] + d), y = cy x [rad], ydot = cd x [rad/s]; u [PWM]; delay [samples]; "
    "sample_time [s]; state [plant (controllable canonical), actuator output]"
)


def _numbers(value: object, n: int) -> bool:
    return isinstance(value, list) and len(value) == n and all(finite(v) for v in value)


def _vector(value: object, source: str, field: str) -> np.ndarray:
    """A list of 3 finite numbers, else an InputError naming ``field``."""
    if not _numbers(value, 3):
        raise InputError(source, field, shown(value), "a list of 3 finite numbers (the model has 3 states)")
    return np.array(value, dtype=np.float64)


def _matrix(value: object, source: str, field: str) -> np.ndarray:
    """A 3 x 3 nested list of finite numbers, else an InputError naming ``field``."""
    if not (isinstance(value, list) and len(value) == 3 and all(_numbers(row, 3) for row in value)):
        raise InputError(source, field, shown(value), "a 3 x 3 matrix (a list of 3 rows of 3 finite numbers)")
    return np.array(value, dtype=np.float64)


def _tuning(values: dict[str, Any], horizon: Any) -> MpcTuning:
    w = {k: float(values[k]) for k in (*WEIGHTS, *NOISE)}
    return MpcTuning(w["q_y"], w["q_v"], w["r_u"], w["r_du"], horizon, w["sigma_y"], w["sigma_ydot"], w["sigma_u"], w["sigma_d"])


def validated_mpc(raw: dict[str, Any], axis: str, sample_time: float, u_max: float, source: str) -> dict[str, Any]:
    """Validate an ``mpc`` gains block (every number a float, the horizon an int). Raises :class:`InputError`."""
    if axis == "yaw":
        raise InputError(source, "axis", axis, "pitch or roll for an mpc gain file (MPC on the yaw rate is not supported yet)")
    validated_numbers(raw, KEYS, (*WEIGHTS, "horizon", *NOISE), "mpc", source)
    model = validated_model(raw.get("model"), "prediction", source)
    horizon = raw["horizon"]
    if isinstance(horizon, float) and horizon.is_integer():
        horizon = int(horizon)
    gains = MpcGains(model, _tuning(raw, horizon), u_max)
    checked_law(gains, sample_time, source)
    return mpc_record(gains)


def validated_numbers(raw: dict[str, Any], keys: tuple[str, ...], numbers: tuple[str, ...], family: str, source: str) -> None:
    """No key of ``raw`` outside ``keys``, and each of ``numbers`` present and finite, else an InputError naming it."""
    for key in raw:
        if key not in keys:
            raise InputError(source, f"gains.{key}", raw[key], f"only {', '.join(keys)} for {family}")
    for key in numbers:
        if key not in raw:
            raise InputError(source, f"gains.{key}", None, f"a value for {key} ({family} needs {', '.join(keys[:-1])})")
        if not finite(raw[key]):
            raise InputError(source, f"gains.{key}", shown(raw[key]), "a finite number")


def validated_model(model: Any, role: str, source: str) -> MpcModel:
    """The ``gains.model`` block as a :class:`MpcModel` (its delay is checked by the law), else an InputError naming the field.

    ``role`` says what the model is for in the message ("prediction", "nominal").
    """
    if not isinstance(model, dict):
        raise InputError(
            source, "gains.model", shown(model), f"an object with the {role} model (phi, gamma, cy, cd, delay, sample_time)"
        )
    for key in model:
        if key not in MODEL_KEYS:
            raise InputError(source, f"gains.model.{key}", model[key], f"only {', '.join(MODEL_KEYS)}")
    phi = _matrix(model.get("phi"), source, "gains.model.phi")
    gamma, cy, cd = (_vector(model.get(k), source, f"gains.model.{k}") for k in ("gamma", "cy", "cd"))
    if not finite(model.get("sample_time")):
        raise InputError(source, "gains.model.sample_time", shown(model.get("sample_time")), "a finite sample time [s]")
    delay: Any = model.get("delay")  # checked by the law's own validation
    return MpcModel(phi, gamma, cy, cd, delay, float(model["sample_time"]))


def checked_law(gains: MpcGains | RobustFfGains, sample_time: float, source: str) -> None:
    """The law constructor's own checks on ``gains`` (and that its Riccati and Kalman solutions exist), as ``gains.`` fields."""
    try:
        validated(gains.model, gains.tuning, gains.u_max, sample_time, source)
        gains.matrices(sample_time, source)
    except InputError as exc:
        if exc.field == "u_max":
            raise
        field = "gains" if exc.field == "tuning" else "gains." + exc.field.removeprefix("tuning.")
        raise InputError(source, field, exc.value, exc.expected) from None


def model_record(m: MpcModel) -> dict[str, Any]:
    """The ``gains.model`` block of a prediction model (the MPC's and the robust-ff law's)."""
    return {
        "phi": [[float(v) for v in row] for row in m.phi], "gamma": [float(v) for v in m.gamma],
        "cy": [float(v) for v in m.cy], "cd": [float(v) for v in m.cd], "delay": int(m.delay),
        "sample_time": float(m.sample_time), "units": MODEL_UNITS,
    }  # fmt: skip


def model_of(m: dict[str, Any]) -> MpcModel:
    """The prediction model of a validated ``gains.model`` block (:func:`model_record`'s inverse)."""
    return MpcModel(
        np.array(m["phi"], dtype=np.float64), np.array(m["gamma"], dtype=np.float64), np.array(m["cy"], dtype=np.float64),
        np.array(m["cd"], dtype=np.float64), int(m["delay"]), float(m["sample_time"]),
    )  # fmt: skip


def mpc_record(gains: MpcGains) -> dict[str, Any]:
    """The gain file's ``gains`` block of an MPC law (:data:`KEYS`), with units."""
    m, t = gains.model, gains.tuning
    return {
        **{k: float(getattr(t, k)) for k in WEIGHTS},
        "horizon": int(t.horizon),
        **{k: float(getattr(t, k)) for k in NOISE},
        "model": model_record(m),
        "units": UNITS,
    }  # fmt: skip


def law_mpc(gains: dict[str, Any], u_max: float) -> MpcGains:
    """The law of a validated block (its matrices are built once, by the loop or the judge, from these numbers)."""
    model = model_of(gains["model"])
    return MpcGains(model, _tuning(gains, int(gains["horizon"])), u_max)
