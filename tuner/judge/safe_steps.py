"""A spec's reference steps against the rig's safe envelope: the check that catches degrees typed into a radian field.

A spec file holds its steps in rad (yaw rad/s); ``step = 10`` meant as 10 deg is 573 deg, which
the spec reader's hard bound (:data:`tuner.judge.spec.MAX_STEP`) lets through. A design judged on
that step is a design for a rig that cannot fly it: `tune deploy` would refuse the file, and its
multistep would leave the ±35 deg envelope at the first level. So `tune design` and `tune sweep`
refuse such a step unless ``--force`` is given, and warn when it is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from plant.errors import InputError
from plant.rig import Rig
from runtime.safety import SafetyLimits
from tuner.judge.spec import Spec

__all__ = ["check_steps", "step_limit"]


def step_limit(rig: Rig, axis: str, limits: SafetyLimits | None = None) -> tuple[float, str]:
    """The largest reference step the rig can take on ``axis`` [rad; yaw rad/s], and what bounds it, in words.

    Pitch and roll: the safety envelope deploy stops the rig at (±35 deg by default): the multistep
    goes to ``±step``, so a step at the envelope trips a safe stop. Yaw: the rate the rig's nominal
    yaw model holds in steady state at full command, ``u_max · k_torque · b0 / a0`` (Eq. 20, 23;
    7.7 rad/s, 440 deg/s, for the paper rig), or the gyro's full scale if that is lower.
    """
    lim = limits or SafetyLimits()
    if axis != "yaw":
        return lim.envelope, f"the ±{math.degrees(lim.envelope):g} deg safety envelope tune deploy stops the rig at"
    _, tf = rig.nominal_model("yaw")
    per_pwm = rig.actuator("yaw").gain * tf.num[-1] / tf.den[-1]  # steady yaw rate per PWM [rad/s]
    reach = rig.u_max * abs(per_pwm) if tf.den[-1] > 0 else math.inf  # an unstable yaw model has no steady rate
    if reach < lim.max_rate:
        return reach, f"the {math.degrees(reach):.3g} deg/s the rig's yaw model holds at u_max {rig.u_max:g} PWM"
    return lim.max_rate, f"the gyro's ±{math.degrees(lim.max_rate):g} deg/s full scale"


def check_steps(spec: Spec, rig: Rig, axes: Iterable[str], *, force: bool, limits: SafetyLimits | None = None) -> list[str]:
    """Refuse a step of ``axes`` at or beyond :func:`step_limit` unless ``force``; with it, the warnings.

    Returns
    -------
    One line per such step (file, field, value, what was expected) when ``force`` is set; else an
    :class:`InputError` for the first one. Steps inside the envelope give ``[]``.
    """
    problems: list[InputError] = []
    for axis in dict.fromkeys(axes):  # each axis once, in the order given
        step = spec.requirements(axis).step
        limit, what = step_limit(rig, axis, limits)
        if abs(step) < limit:
            continue
        unit = "rad/s" if axis == "yaw" else "rad"
        expected = (
            f"a step ({unit}) below {what} ({limit:.3g} {unit}): {step:g} {unit} is {math.degrees(step):.4g} "
            f"{'deg/s' if axis == 'yaw' else 'deg'} (a step in degrees?)" + ("" if force else "; pass --force to use it anyway")
        )
        problems.append(InputError(spec.source, f"{axis}.step", step, expected))
    if problems and not force:
        raise problems[0]
    return [str(p) for p in problems]
