"""Benchmark: wall time of identifying 60 s of 100 Hz data, beside the whole `tune identify` path and a generic baseline.

Data: the paper's pitch rig (actuator Eq. 22, model Eq. 15, one sample of delay) driven by the
`tune excite` default PRBS (±2 PWM, 0.1 s clock, 60 s at 100 Hz = 6,000 samples), simulated with
python-control and measured through the runtime's complementary filter (Eq. 1-2) from an IMU with
2 deg of accelerometer tilt noise and 1 deg/s of gyro noise.

- identify: :func:`plant.identify.identify` on the arrays (thrust from the actuator model), the
  number the issue asks for; median of ``--runs`` runs.
- tune identify: :func:`tuner.identify.identification.identify_logs` on the run log written by the runtime's
  ``RunLog`` (CSV parse, actuator model, identification, coloured-noise std, prediction).
- baseline: the same output-error problem as a user without this module would pose it:
  ``scipy.optimize.least_squares`` with a finite-difference Jacobian, each residual simulated with
  ``control.forced_response`` of ``control.c2d`` (ZOH), from the generic start ``1 / (s + 1)^2``.
  The benchmark checks that it reaches the same coefficients (to 1e-3 relative).

Run: ``python benchmarks/identify.py``. The last line is ``identify: <S> s``.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: BLAS threads only add overhead
# A script's own directory comes first on sys.path, and benchmarks/runtime.py would shadow the runtime package.
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import argparse
import math
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import control
import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from plant.excitation import prbs
from plant.identify import identify
from plant.rig import load_rig
from runtime.estimator import TIME_CONSTANT, blend
from runtime.runlog import COLUMNS, RunLog, TickRecord
from tuner.identify.identification import actuator_output, identify_logs

FloatArray = NDArray[np.float64]
T = TypeVar("T")
TS = 0.01


def record(seed: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(t, u [PWM], estimated pitch [rad]) of 60 s of PRBS excitation."""
    t, u = prbs(60.0, TS, 2.0, seed=seed, min_hold=0.1)
    t, u = t[:-1], u[:-1]
    axis = control.tf([0.03], [0.1, 1.0]) * control.tf([60.0], [1.0, 3.3, 13.6])
    late = np.r_[0.0, u[:-1]]
    theta = control.forced_response(control.c2d(axis, TS, "zoh"), t, late).outputs
    rate = control.forced_response(control.c2d(axis * control.tf([1.0, 0.0], [1.0]), TS, "zoh"), t, late).outputs
    rng = np.random.default_rng(seed)
    accel = theta + math.radians(2.0) * rng.standard_normal(t.size)
    gyro = rate + math.radians(1.0) * rng.standard_normal(t.size)
    y = np.empty(t.size)
    estimate = float(accel[0])
    for k in range(t.size):
        estimate = blend(estimate, float(gyro[k]), float(accel[k]), TIME_CONSTANT, TS)
        y[k] = estimate
    return t, u, y


def write_log(path: Path, t: FloatArray, u: FloatArray, y: FloatArray) -> Path:
    blank: dict[str, Any] = {c: math.nan for c in COLUMNS} | {"fault": ""}
    log = RunLog(path)
    for k in range(t.size):
        row = {"tick": k, "t": float(t[k]), "phase": "run", "u_pitch": float(u[k]), "pitch": float(y[k])}
        log.write(TickRecord(**blank | row))
    log.close()
    return path


def baseline(t: FloatArray, f: FloatArray, y: FloatArray) -> FloatArray:
    """Output error with finite differences and python-control's simulator, from a generic start."""
    late = np.r_[0.0, f[:-1]]

    def residual(x: FloatArray) -> FloatArray:
        sysd = control.c2d(control.tf([x[0]], [1.0, x[1], x[2]]), TS, "zoh")
        return np.asarray(y - (control.forced_response(sysd, t, late).outputs + x[3]), dtype=float)

    start = np.array([1.0, 2.0, 1.0, 0.0])  # 1 / (s + 1)^2, no offset
    return np.asarray(scipy.optimize.least_squares(residual, start, x_scale="jac").x, dtype=float)


def timed(call: Callable[[], T], runs: int) -> tuple[float, T]:
    """Median wall time [s] of ``runs`` calls, and the last result."""
    times = []
    for _ in range(runs):
        began = time.perf_counter()
        out = call()
        times.append(time.perf_counter() - began)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--baseline-runs", type=int, default=3)
    args = parser.parse_args()
    rig = load_rig("paper")
    t, u, y = record(seed=1)
    f = actuator_output(u, rig.thrust, TS)
    identify(t, f, y, 2, delay=1)  # warm-up: imports and first calls
    with tempfile.TemporaryDirectory() as tmp:
        log = write_log(Path(tmp) / "run.csv", t, u, y)
        core, model = timed(lambda: identify(t, f, y, 2, delay=1), args.runs)
        full, _ = timed(lambda: identify_logs(log, "pitch", rig), args.runs)
    slow, x = timed(lambda: baseline(t, f, y), args.baseline_runs)
    found = np.array([*model.num, *model.den[1:]])
    assert np.allclose(np.asarray(x)[:3], found, rtol=1e-3), (x, found)
    print(f"record: {t.size} samples at {1 / TS:g} Hz ({t[-1] - t[0] + TS:g} s), pitch through the complementary filter")
    print(f"identified: {found[0]:.4g} / (s^2 + {found[1]:.4g} s + {found[2]:.4g}), fit {model.fit_estimation:.1f} %")
    print(f"tune identify (CSV in, std and prediction out): {full:.3f} s (median of {args.runs})")
    print(
        f"baseline (finite differences, python-control): {slow:.3f} s (median of {args.baseline_runs}), {slow / core:.0f}x slower"
    )
    print(f"identify: {core:.3f} s")


if __name__ == "__main__":
    main()
