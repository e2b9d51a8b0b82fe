"""The ``gains`` block of a ``robust-ff`` gain file: the feedforward table, the feedback's weights and noise, the model.

Keys (units; the equations are :mod:`runtime.robust_ff`'s and :mod:`runtime.mpc_model`'s)::

    feedforward  [PWM/rad]          the table f[0..N-1] per unit step of the reference, 1..400 samples
    q_y, q_v, r_u, r_du             the LQR weights on the tracking error (as an mpc file's)
    sigma_y [rad], sigma_ydot [rad/s], sigma_u [PWM], sigma_d [PWM]   the steady-state Kalman filter's noise levels
    model        phi (3 x 3), gamma, cy, cd (3 each), delay [samples], sample_time [s]: the nominal ZOH model
                 (observer, LQR design and reference model)

With the file's ``u_max`` [PWM] (the clamp) and ``sample_time`` [s] these are everything the law needs:
its matrices are computed once, at load, by :func:`runtime.mpc_model.build`, the runtime's own. Loading
refuses a table that is not a list of finite numbers, a weight that is not positive, and a model of the
wrong shape or sampled at another rate, each in one line naming the file and the ``gains.`` field.
"""

from __future__ import annotations

from typing import Any

from plant.errors import InputError
from runtime.mpc_model import MpcTuning
from runtime.robust_ff import MAX_LENGTH, RobustFfGains, validated_table
from tuner.gainfile_mpc import NOISE, WEIGHTS, checked_law, model_of, model_record, validated_model, validated_numbers

__all__ = ["KEYS", "UNITS", "law_robust_ff", "robust_ff_record", "validated_robust_ff"]

KEYS = ("feedforward", *WEIGHTS, *NOISE, "model", "units")
UNITS = (
    f"feedforward [PWM/rad] per unit reference step, 1..{MAX_LENGTH} samples, then 1/G (the model's DC inverse); "
    "q_y [PWM^2/rad^2] on (y - y_ref)^2, q_v [PWM^2 s^2/rad^2] on (ydot - ydot_ref)^2, r_u [1] on (u - u_ff + d)^2, "
    "r_du [1] on (du)^2; sigma_y [rad], sigma_ydot [rad/s] measurement noise, sigma_u [PWM] input noise, "
    "sigma_d [PWM] disturbance random walk per sample"
)


def _tuning(values: dict[str, Any]) -> MpcTuning:
    w = {k: float(values[k]) for k in (*WEIGHTS, *NOISE)}
    return MpcTuning(w["q_y"], w["q_v"], w["r_u"], w["r_du"], 1, w["sigma_y"], w["sigma_ydot"], w["sigma_u"], w["sigma_d"])


def validated_robust_ff(raw: dict[str, Any], axis: str, sample_time: float, u_max: float, source: str) -> dict[str, Any]:
    """Validate a ``robust-ff`` gains block. Raises :class:`InputError` naming the field."""
    if axis == "yaw":
        raise InputError(source, "axis", axis, "pitch or roll for a robust-ff gain file (its feedback is not supported on yaw)")
    validated_numbers(raw, KEYS, (*WEIGHTS, *NOISE), "robust-ff", source)
    table = validated_table(raw.get("feedforward"), source, "gains.feedforward")
    model = validated_model(raw.get("model"), "nominal", source)
    gains = RobustFfGains(model, _tuning(raw), u_max, table)
    checked_law(gains, sample_time, source)
    return robust_ff_record(gains)


def robust_ff_record(gains: RobustFfGains) -> dict[str, Any]:
    """The gain file's ``gains`` block of a robust-ff law (:data:`KEYS`), with units."""
    m, t = gains.model, gains.tuning
    return {
        "feedforward": [float(v) for v in gains.feedforward],
        **{k: float(getattr(t, k)) for k in WEIGHTS},
        **{k: float(getattr(t, k)) for k in NOISE},
        "model": model_record(m),
        "units": UNITS,
    }  # fmt: skip


def law_robust_ff(gains: dict[str, Any], u_max: float) -> RobustFfGains:
    """The law of a validated block (its matrices are built once, by the loop or the judge, from these numbers)."""
    model = model_of(gains["model"])
    return RobustFfGains(model, _tuning(gains), u_max, tuple(float(v) for v in gains["feedforward"]))
