"""Benchmark: closed-loop steps per second of the batched evaluator against the same work done with python-control.

Work: 1 candidate (the paper's LQR-FF, K = [33.1, 7.9], kI = 50, kff = 24.1) × 100,000 random
perturbed pitch scenarios (model, ±20 % gain/damping/stiffness, actuator tau 0.05-0.15 s, delay 0 or
1 sample) × 500 samples at 100 Hz, each response scored (rise, settling, overshoot, steady-state
error, peak |u|).

- evaluator: :func:`tuner.judge.evaluator.evaluate` on the packed batch, numba compile time excluded
  (a warm-up call first), median of ``--runs`` runs.
- python-control: per candidate-scenario pair, the sampled closed loop built with ``control``
  (``c2d`` of actuator × plant, the law as discrete transfer functions in z, the delay as z^-d,
  ``interconnect``), simulated with ``forced_response`` and scored with ``step_info``. Timed on
  ``--pairs`` of the same pairs in three batches, median rate, scaled to steps per second. This
  loop cannot saturate: the pairs are checked to stay inside ±u_max, and their responses to equal
  the evaluator's to 1e-9, so the two sides do the same work.

Run: ``python benchmarks/evaluator.py`` (``make bench``). The last line is
``evaluator: <N> steps/s, python-control: <M> steps/s, ratio: <R>``.
"""

from __future__ import annotations

import os

# OpenBLAS's worker threads make every small matrix call of python-control and scipy (expm, lsim)
# tens of times slower on a busy 2-core machine; one thread is python-control's best case here.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# A script's own directory comes first on sys.path, and benchmarks/runtime.py would shadow the runtime package.
import sys

sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import argparse
import statistics
import time

import control
import numpy as np

from benchmarks.isa import isa
from plant.rig import Actuator, load_rig
from plant.uncertainty import Scenario
from runtime.laws import LQRGains, ServoGains
from tuner.judge.evaluator import evaluate, scenario_batch
from tuner.judge.reference import control_loop
from tuner.judge.spec import load_spec

TS = 0.01  # s
STEPS = 500  # samples per response
HORIZON = (STEPS - 1) * TS  # s: evaluate simulates round(horizon / Ts) + 1 samples
SPREAD = 0.2


def random_scenarios(n: int, seed: int) -> list[Scenario]:
    """``n`` pitch scenarios drawn uniformly inside the paper rig's uncertainty box."""
    rig = load_rig()
    models = rig.axis_models("pitch")
    names = list(models)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        name = names[int(rng.integers(len(names)))]
        gain, damping, stiffness = rng.uniform(1 - SPREAD, 1 + SPREAD, 3)
        tau = float(rng.uniform(0.05, 0.15))
        delay = int(rng.integers(2))
        plant = models[name].scaled(gain=gain, damping=damping, stiffness=stiffness)
        out.append(Scenario("pitch", name, plant, Actuator(rig.thrust.gain, tau), delay, f"random {i}"))
    return out


def python_control_pair(gains: ServoGains, scenario: Scenario, r: float, band: float) -> tuple[np.ndarray, np.ndarray]:
    """One pair with python-control: build, simulate, score. Returns (y, u)."""
    t = np.arange(STEPS) * TS
    out = np.asarray(control.forced_response(control_loop(gains, scenario, TS), t, np.full(STEPS, r)).outputs)
    control.step_info(out[0], t, yfinal=r, SettlingTimeThreshold=band, RiseTimeLimits=(0.1, 0.9))
    return out[0], out[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=100_000)
    parser.add_argument("--runs", type=int, default=5, help="evaluator runs (median)")
    parser.add_argument("--pairs", type=int, default=300, help="python-control pairs, timed in three batches")
    args = parser.parse_args()

    req = load_spec().requirements("pitch")
    gains = LQRGains((33.1, 7.9), 50.0, 24.1).servo(req.u_max)
    cases = random_scenarios(args.scenarios, seed=1)
    batch = scenario_batch(cases, TS)

    evaluate([gains], scenario_batch(cases[:8], TS), req.step, HORIZON, req.settling_band)  # numba compile (or cache load)
    times = []
    for _ in range(args.runs):
        start = time.perf_counter()
        ev = evaluate([gains], batch, req.step, HORIZON, req.settling_band)
        times.append(time.perf_counter() - start)
    steps = len(cases) * ev.t.size
    assert ev.t.size == STEPS
    evaluator_rate = steps / statistics.median(times)
    print(f"evaluator: 1 candidate x {len(cases):,} scenarios x {STEPS} steps = {steps:,} steps;"
          f" runs {', '.join(f'{t:.3f}' for t in times)} s; median {statistics.median(times):.3f} s")  # fmt: skip

    pairs = cases[: args.pairs]
    check = evaluate([gains], scenario_batch(pairs, TS), req.step, HORIZON, req.settling_band, trajectories=True)
    assert check.y is not None and check.u is not None
    assert np.abs(check.u).max() < req.u_max, "a timed pair saturates: python-control's linear loop would differ"
    rates, worst = [], 0.0
    for chunk in np.array_split(np.arange(len(pairs)), 3):
        start = time.perf_counter()
        results = [python_control_pair(gains, pairs[i], req.step, req.settling_band) for i in chunk]
        rates.append(chunk.size * STEPS / (time.perf_counter() - start))
        for i, (y, u) in zip(chunk, results, strict=True):
            worst = max(worst, float(np.abs(y - check.y[0, i]).max()), float(np.abs(u - check.u[0, i]).max()))
    assert worst < 1e-9, f"python-control and the evaluator differ by {worst:g}"
    control_rate = statistics.median(rates)
    print(f"python-control: {len(pairs)} pairs in 3 batches, {', '.join(f'{r:,.0f}' for r in rates)} steps/s;"
          f" scaled to the same work: {steps / control_rate:,.0f} s; max |difference| {worst:.1e}")  # fmt: skip
    ratio = evaluator_rate / control_rate
    print(
        f"evaluator: {evaluator_rate:.3g} steps/s, python-control: {control_rate:.3g} steps/s, ratio: {ratio:.0f}"
        f" [{isa()}, load {os.getloadavg()[0]:.1f}]"
    )


if __name__ == "__main__":
    main()
