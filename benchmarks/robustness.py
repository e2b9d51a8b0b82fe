"""Benchmark: what the robustness judgement (issue 11) adds to one design's assessment.

Per design (axis × family) on the default uncertainty set (66 pitch scenarios, 17 yaw): the stability
margins of every scenario (:func:`tuner.judge.margins.loop_margins`: the frequency grid, the refinement
and the closed-loop eigenvalues) and the step-torque test (:func:`tuner.judge.disturbance.reject`: the
compiled kernel, or the MPC's linear law in numpy), against the step evaluation the judge ran before
(:func:`tuner.judge.assess.judged_on`). Compile time excluded (a warm-up call first); median of ``--runs``.

Run: ``python benchmarks/robustness.py``; one line per design:
``<axis> <family> (<S> scenarios): discretise <p> ms, step <a> ms, margins <b> ms, disturbance <c> ms``
(the scenarios discretised once, as :func:`tuner.judge.assess.assess_on` does, then shared by the three).
"""

from __future__ import annotations

import os
import sys

sys.path.remove(os.path.dirname(os.path.abspath(__file__)))  # benchmarks/runtime.py would shadow the runtime package

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from plant.rig import Rig, load_rig
from plant.uncertainty import scenarios
from tuner.gainfile import load_gain_file
from tuner.judge.assess import judged_on
from tuner.judge.disturbance import input_per_torque, reject
from tuner.judge.evaluator import scenario_batch
from tuner.judge.linear_law import linear_law
from tuner.judge.margins import loop_margins
from tuner.judge.spec import Spec, load_spec

EXAMPLES = Path(__file__).resolve().parents[1] / "tuner" / "examples"


def _median_ms(f: Callable[[], object], runs: int) -> float:
    f()
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        f()
        times.append(time.perf_counter() - started)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="*", type=Path, help="gain files (default: the paper's PID, LQR-FF and PI)")
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    files = args.files or [EXAMPLES / f for f in ("paper-pid-pitch.json", "paper-lqr-ff-pitch.json", "paper-pi-yaw.json")]
    rig, spec = load_rig("paper"), load_spec()
    for path in files:
        print(_bench(path, rig, spec, args.runs))


def _bench(path: Path, rig: Rig, spec: Spec, runs: int) -> str:
    gf = load_gain_file(path)
    law = gf.servo()
    ts = rig.sample_time
    req = spec.requirements(gf.axis)
    cases = scenarios(rig, gf.axis, spec.robustness)
    band = req.settling_band * req.step
    per_torque = input_per_torque(rig, gf.axis)
    pack = _median_ms(lambda: scenario_batch(cases, ts), runs)
    batch = scenario_batch(cases, ts)  # as assess_on does: discretised once for all three
    step = _median_ms(lambda: judged_on(law, cases, req, ts, batch=batch), runs)
    margins = _median_ms(lambda: loop_margins(linear_law(law, ts), batch), runs)
    push = _median_ms(lambda: reject(law, cases, ts, req.disturbance_torque, per_torque, band, req.horizon, batch=batch), runs)
    return (f"{gf.axis} {gf.controller} ({len(cases)} scenarios): discretise {pack:.1f} ms, step {step:.1f} ms, "
            f"margins {margins:.1f} ms, disturbance {push:.1f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
