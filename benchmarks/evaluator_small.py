"""Benchmark: the evaluator's small call, as a design's local search makes it hundreds of times.

Work: 1 candidate (the paper's LQR-FF, K = [33.1, 7.9], kI = 50, kff = 24.1) × the 66 pitch scenarios of
the paper rig's uncertainty set × ``--samples`` samples (default 300) at 100 Hz, scored; the scenarios
packed once, as the searches do. Median wall time of ``--calls`` calls after a warm-up (numba compile or
cache load excluded). Runs on one thread (below :data:`tuner.judge.evaluator.SERIAL_STEPS`).

Run: ``python benchmarks/evaluator_small.py``. The last line is ``small call: <median> ms (<calls> calls, ...)``.
"""

from __future__ import annotations

import os
import sys

# A script's own directory comes first on sys.path, and benchmarks/runtime.py would shadow the runtime package.
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import argparse
import statistics
import time

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import LQRGains
from tuner.judge.evaluator import evaluate, gains_array, scenario_batch
from tuner.judge.spec import load_spec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=300, help="timed calls (median)")
    parser.add_argument("--samples", type=int, default=300, help="samples per response")
    args = parser.parse_args()
    rig = load_rig()
    spec = load_spec()
    req = spec.requirements("pitch")
    cases = scenarios(rig, "pitch", spec.robustness)
    batch = scenario_batch(cases, rig.sample_time)
    gains = gains_array([LQRGains((33.1, 7.9), 50.0, 24.1).servo(req.u_max)])
    horizon = (args.samples - 1) * rig.sample_time
    ev = evaluate(gains, batch, req.step, horizon, req.settling_band)  # compile or cache load
    assert ev.t.size == args.samples
    times = []
    for _ in range(args.calls):
        start = time.perf_counter()
        evaluate(gains, batch, req.step, horizon, req.settling_band)
        times.append(time.perf_counter() - start)
    q = statistics.quantiles(times, n=10)
    print(
        f"small call: {statistics.median(times) * 1e3:.3f} ms ({args.calls} calls, 1 candidate x {len(cases)} scenarios"
        f" x {args.samples} samples; p10 {q[0] * 1e3:.3f} ms, p90 {q[-1] * 1e3:.3f} ms)"
    )


if __name__ == "__main__":
    main()
