"""The filter vectors of firmware/vectors.json ("filter"), which firmware/tests/test_core.c checks the rig's filter on.

Outside facts: the hand-derived steady turn of a tilted body (q = r tan(phi) holds roll and pitch;
the accelerometer at the pivot reads minus gravity in body axes) and its true angles. The file is
written by firmware/tests/filter_vectors.py from runtime.estimator.filter_step; this test checks
that it is still what filter_step gives, so the C and the Python filters are held to one reference.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from runtime.estimator import TIME_CONSTANT, Attitude, accel_attitude, blend, filter_step

FILTER: dict[str, Any] = json.loads((Path(__file__).resolve().parents[2] / "firmware" / "vectors.json").read_text())[
    "filter"
]
G = 9.81  # the paper rig's gravity [m/s^2]


def f32(v: float) -> float:
    return float(np.float32(v))


def fly(case: dict[str, Any], euler: bool = True) -> list[tuple[int, Attitude]]:
    """The case's samples through filter_step (``euler=False``: the defect, gyro p, q straight into Eq. 1)."""
    dt = FILTER["dt_us"] * 1e-6
    accel, gyro = tuple(case["accel"]), tuple(case["gyro"])
    state = filter_step(None, tuple(case["start_accel"]), (0.0, 0.0, 0.0), dt, FILTER["time_constant"])
    out = []
    for k in range(1, case["steps"] + 1):
        if euler:
            state = filter_step(state, accel, gyro, dt, FILTER["time_constant"])
        else:
            m = accel_attitude(accel)
            state = Attitude(
                roll=blend(state.roll, gyro[0], m.roll, FILTER["time_constant"], dt),
                pitch=blend(state.pitch, gyro[1], m.pitch, FILTER["time_constant"], dt),
            )
        out.append((k, state))
    return out


@pytest.mark.parametrize("case", FILTER["cases"], ids=lambda c: c["id"])
def test_the_inputs_are_the_hand_derived_tilted_turn(case: dict[str, Any]) -> None:
    phi, r = case["true_roll"], case["gyro"][2]
    assert case["true_pitch"] == 0.0 and r == 1.0
    assert case["gyro"] == [0.0, f32(r * math.tan(phi)), f32(r)]
    assert case["accel"] == [0.0, f32(-G * math.sin(phi)), f32(-G * math.cos(phi))]
    assert case["start_accel"] == [0.0, 0.0, f32(-G)]
    assert FILTER["time_constant"] == TIME_CONSTANT and FILTER["dt_us"] == 10_000


@pytest.mark.parametrize("case", FILTER["cases"], ids=lambda c: c["id"])
def test_the_checkpoints_are_filter_steps_and_reach_the_true_angles(case: dict[str, Any]) -> None:
    states = dict(fly(case))
    for cp in case["checkpoints"]:
        got = states[cp["step"]]
        assert math.isclose(got.roll, cp["roll"], abs_tol=1e-12) and math.isclose(got.pitch, cp["pitch"], abs_tol=1e-12)
    last = case["checkpoints"][-1]
    assert last["step"] == case["steps"]
    # the float32-rounded inputs put the true angles within 1e-7 rad
    assert abs(last["roll"] - case["true_roll"]) < 1e-6 and abs(last["pitch"] - case["true_pitch"]) < 1e-6


@pytest.mark.parametrize("case", FILTER["cases"], ids=lambda c: c["id"])
def test_body_rates_would_miss_the_vectors(case: dict[str, Any]) -> None:
    """The vectors tell the defect apart: body rates settle about t_c r tan(phi) off in pitch (5 deg at 10 deg)."""
    _, bad = fly(case, euler=False)[-1]
    offset = TIME_CONSTANT * case["gyro"][2] * math.tan(case["true_roll"])
    assert math.isclose(bad.pitch, offset, rel_tol=0.05) and abs(bad.pitch) > math.radians(4.0)
