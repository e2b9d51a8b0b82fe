"""Cost of judging a sweep's scenarios on the robustness requirements, against simulating their step.

    PYTHONPATH=. python benchmarks/sweep_robustness.py [SCENARIOS]

Per gain file, the median of three runs of: one chunk's step simulation (:func:`tuner.sweep.simulate.simulate_chunk`)
and the margins and command noise of the same scenarios (:mod:`tuner.sweep.robustness`).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

# A script's own directory comes first on sys.path, and benchmarks/runtime.py would shadow the runtime package.
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import numpy as np

from plant.rig import load_rig
from tuner.judge.spec import load_spec
from tuner.sweep.robustness import robust_judge
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import draw
from tuner.sweep.simulate import simulate_chunk

EXAMPLES = Path(__file__).resolve().parents[1] / "tuner" / "examples"


def main(n: int = 16384) -> None:
    files = [EXAMPLES / "paper-lqr-pitch.json", EXAMPLES / "paper-pi-yaw.json"]
    plan = plan_sweep(files, load_rig(), load_spec(), SweepOptions(samples=n, progress=False))
    simulate_chunk(plan, 0, 1024)  # compile
    for i, d in enumerate(plan.designs):
        judge = robust_judge(d, plan)
        assert judge is not None
        judge.judge(draw(d.space, 0, 0, 256), d.space)
        step, robust = [], []
        for _ in range(3):
            t0 = time.perf_counter()
            simulate_chunk(plan.only(i), 0, n)
            step.append(time.perf_counter() - t0)
            draws = draw(d.space, 0, 0, n)
            t0 = time.perf_counter()
            judge.judge(draws, d.space)
            robust.append(time.perf_counter() - t0)
        s, r = float(np.median(step)), float(np.median(robust))
        print(f"{d.label}: {n} scenarios, step {s:.3f} s, margins and noise {r:.3f} s ({r / n * 1e3:.2f} ms each), x{r / s:.1f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 16384)
