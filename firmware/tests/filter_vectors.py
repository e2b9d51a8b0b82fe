"""Write the complementary filter's vectors into firmware/vectors.json ("filter"), from the Python reference.

The reference is runtime.estimator.filter_step (Eq. 1-2 on Euler rates); firmware/tests/test_core.c
checks qt_attitude_update against these outputs and tests/runtime/test_estimator_vectors.py checks
that filter_step still produces them. Each case is a steady yaw turn of the tilted body (phi, theta
= 0, body yaw rate r, q = r tan(phi), p = 0: the turn that holds the angles), its IMU readings from
plant.simulator.imu rounded to binary32 (what the C reads); the filter starts level (one sample at
rest) and must converge on (phi, 0). Run from the repo root: ``.venv/bin/python firmware/tests/filter_vectors.py``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from plant.rig import load_rig
from plant.simulator import NX, imu, sim_params
from runtime.estimator import TIME_CONSTANT, filter_step

VECTORS = Path(__file__).resolve().parents[1] / "vectors.json"
DT_US = 10_000
STEPS = 1000  # 10 s of turning at 100 Hz: 20 time constants
CHECKPOINTS = (1, 10, 50, 100, 300, STEPS)


def f32(v: np.ndarray) -> tuple[float, float, float]:
    """A reading rounded to binary32 (exact in the JSON's double, exact again in the C's float)."""
    a, b, c = (float(np.float32(x)) for x in v)
    return a, b, c


def turn_case(phi_deg: float, r: float) -> dict[str, Any]:
    """One steady tilted turn: roll ``phi_deg`` [deg], body yaw rate ``r`` [rad/s]."""
    params = sim_params(load_rig("paper"))
    phi = math.radians(phi_deg)
    x = np.zeros(NX)
    x[0] = phi
    x[3:6] = (0.0, r * math.tan(phi), r)
    accel, gyro = (f32(a) for a in imu(x, params))
    level = f32(imu(np.zeros(NX), params)[0])
    dt = DT_US * 1e-6
    state = filter_step(None, level, (0.0, 0.0, 0.0), dt, TIME_CONSTANT)
    checkpoints = []
    for k in range(1, STEPS + 1):
        state = filter_step(state, accel, gyro, dt, TIME_CONSTANT)
        if k in CHECKPOINTS:
            checkpoints.append({"step": k, "roll": state.roll, "pitch": state.pitch})
    return {
        "id": f"turn_phi{phi_deg:g}_r{r:g}",
        "true_roll": phi,
        "true_pitch": 0.0,
        "start_accel": list(level),
        "accel": list(accel),
        "gyro": list(gyro),
        "steps": STEPS,
        "checkpoints": checkpoints,
        "note": f"steady yaw turn at roll {phi_deg:g} deg, r = {r:g} rad/s, q = r tan(phi); starts level",
    }


def filter_section() -> dict[str, Any]:
    return {
        "about": "Complementary filter (Eq. 1-2 on Euler rates): outputs of runtime.estimator.filter_step, "
        "written by firmware/tests/filter_vectors.py; qt_attitude_update must match them to float tolerance.",
        "time_constant": TIME_CONSTANT,
        "dt_us": DT_US,
        "cases": [turn_case(10.0, 1.0), turn_case(30.0, 1.0)],
    }


def main() -> None:
    wire = json.loads(VECTORS.read_text())
    wire["filter"] = filter_section()
    VECTORS.write_text(json.dumps(wire, indent=1, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    main()
