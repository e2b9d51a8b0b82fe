"""What a gain file claims, checked beyond the scenario set: random interior plants of the box and IMU command noise.

A design's pass on its scenario set (the vertices, and any interior plants the worst-case search
added, :mod:`tuner.design.worst_case`) is a claim about the whole box and about a rig whose sensors
are noisy. Before its gain file is written, :func:`claimed` also judges it on
:data:`tuner.design.interior.INTERIOR_PLANTS` seeded random interior plants
(:func:`tuner.design.interior.interior_check`) and on the spec's command-noise requirement on every
scenario (:func:`tuner.judge.command_noise.command_noise`), whose linear loop (the complementary filter
in it) must also be stable on every scenario: a loop unstable there has infinite command noise and fails,
whatever the limit (the step's 5 s horizon can hide a slowly growing oscillation). The design passes only if all three
hold; its margin and binding requirement are the smallest over all three, so a design that fails
inside says which requirement and which plant.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from plant.rig import Rig
from tuner.design.interior import interior_check
from tuner.design.problem import Problem
from tuner.design.tuned import Design
from tuner.judge.command_noise import NOISE_NOTE, command_noise
from tuner.judge.spec import Spec
from tuner.sweep.imu_noise import noise_of

__all__ = ["claimed"]


def claimed(d: Design, rig: Rig, spec: Spec, problem: Problem | None = None) -> Design:
    """``d`` with its assessment extended by the interior check and the command-noise requirement (module docstring);
    ``problem`` holds the job's boxes, built once (:class:`tuner.design.problem.Problem`)."""
    req = spec.requirements(d.axis)
    a = d.assessment
    bx = problem.box(d.axis) if problem is not None else None
    interior = interior_check(d.servo, rig, d.axis, spec.robustness, req, bx=bx)
    noise = noise_of(rig)
    rms = command_noise(d.servo, [c.discrete(rig.sample_time) for c in d.cases], d.axis != "yaw", noise)
    worst = int(np.argmax(np.nan_to_num(rms, nan=math.inf)))
    value = float(rms[worst])
    limit = req.command_noise
    unstable = [c.label for c, v in zip(d.cases, rms, strict=True) if not math.isfinite(v)]
    # an unstable linear loop fails whatever the limit: its noise (and any small disturbance) grows without bound
    noise_margin = -math.inf if unstable else 1.0 if math.isinf(limit) else (limit - value) / limit
    noise_ok = not unstable and value <= limit
    noise_block: dict[str, Any] = {
        "worst": value, "nominal": float(rms[0]), "limit": limit, "pass": noise_ok, "margin": noise_margin,
        "scenario": d.cases[worst].label, "scenarios": len(rms), "unstable_with_the_filter": unstable,
        "method": NOISE_NOTE.format(accel=noise.imu.accel, gyro=noise.imu.gyro, tc=noise.time_constant),
        "units": "PWM RMS",
    }  # fmt: skip
    candidates = [
        (a.margin, a.binding, a.binding_scenario),
        (interior.margin, interior.binding, f"interior {interior.plant}"),
        (noise_margin, "command_noise (closed loop unstable)" if unstable else "command_noise", d.cases[worst].label),
    ]
    margin, binding, where = min(candidates, key=lambda c: c[0])
    claims = {"interior": interior.as_dict(), "command_noise": noise_block}
    assessment = dataclasses.replace(
        a, passed=a.passed and interior.passed and noise_ok, margin=float(margin), binding=binding, binding_scenario=where,
        claims=claims,
    )  # fmt: skip
    return dataclasses.replace(d, assessment=assessment)
