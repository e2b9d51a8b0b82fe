"""Benchmark of `tune sweep`: a 100,000-scenario linear sweep and a 10,000-scenario nonlinear sweep of one gain file.

Run: ``PYTHONPATH=. python benchmarks/sweep.py``. Each figure is the median of three runs after a
warm-up (which compiles or loads the cached kernels). "sweep" is the work that scales with the
number of scenarios: draw, discretise, simulate, tally and write samples.csv, in this process on
every core. "run_sweep" is the whole command as a user runs it: that, plus the yield-against-spread
curve (9 x 2,048 scenarios), the re-simulated worst cases and the PNGs.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

# A script's own directory comes first on sys.path, and benchmarks/runtime.py would shadow the runtime package.
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

from benchmarks.isa import isa
from plant.rig import load_rig
from tuner.judge.spec import load_spec
from tuner.sweep.engine import InProcess
from tuner.sweep.plan import Plan
from tuner.sweep.run import SweepOptions, plan_sweep, run_sweep, sweep
from tuner.sweep.samples import SamplesWriter

GAIN_FILE = Path(str(resources.files("tuner") / "examples")) / "paper-lqr-ff-pitch.json"
LINEAR, NONLINEAR, REPEATS = 100_000, 10_000, 3


def timed_sweep(plan: Plan, out: Path) -> float:
    """Seconds for the scaling part of a sweep (see module docstring)."""
    start = time.perf_counter()
    with SamplesWriter(out / "samples.csv", plan.designs) as writer:
        sweep(plan, InProcess(), writer)
    return time.perf_counter() - start


def timed_run(options: SweepOptions, out: Path) -> float:
    """Seconds for the whole ``run_sweep``."""
    start = time.perf_counter()
    run_sweep([GAIN_FILE], out, options=dataclasses.replace(options, force=True, progress=False))
    return time.perf_counter() - start


def main() -> None:
    rig, spec = load_rig("paper"), load_spec()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for mode, n in (("linear", LINEAR), ("nonlinear", NONLINEAR)):
            options = SweepOptions(samples=n, nonlinear=mode == "nonlinear")
            plan = plan_sweep([GAIN_FILE], rig, spec, options)
            timed_sweep(dataclasses.replace(plan, samples=1000), out)  # warm-up
            core = statistics.median(timed_sweep(plan, out) for _ in range(REPEATS))
            whole = statistics.median(timed_run(options, out / "run") for _ in range(REPEATS))
            rows.append((mode, n, core, whole))
    print(f"{'mode':<10} {'scenarios':>9} {'sweep s':>8} {'scenarios/s':>12} {'run_sweep s':>12}")
    for mode, n, core, whole in rows:
        print(f"{mode:<10} {n:>9} {core:>8.2f} {n / core:>12,.0f} {whole:>12.2f}")
    (_, n_lin, t_lin, _), (_, n_non, t_non, _) = rows
    print(
        f"sweep: {n_lin / t_lin:.0f} scenarios/s linear (margins and command noise judged), {n_non / t_non:.0f} scenarios/s"
        f" nonlinear [{isa()}, load {os.getloadavg()[0]:.1f}]"
    )


if __name__ == "__main__":
    main()
