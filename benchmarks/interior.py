"""Benchmark: what the checks beyond the vertices cost one design (issue 10 part 4, issue 11 part 5).

For each gain file given (default: the paper's example designs, ``tuner/examples/``, and any ``--gains`` directory),
on the paper rig and spec: the interior check (:data:`tuner.design.interior.INTERIOR_PLANTS` seeded plants through
the batched evaluator, an MPC through its compiled twin), the worst-case search inside the box
(:func:`tuner.design.worst_case.worst_inside`) and the command-noise requirement on every scenario
(:func:`tuner.judge.command_noise.command_noise`). Each timed as the median of ``--runs`` runs after one warm-up
(numba compile excluded). Run: ``python benchmarks/interior.py [--gains DIR]``; one line per file, then
``interior: <I> s, search: <W> s, noise: <N> s`` (medians over the files).
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))  # benchmarks/runtime.py would shadow the runtime package

import argparse
import statistics
import time
from pathlib import Path

from plant.rig import load_rig
from plant.uncertainty import scenarios
from tuner.design.interior import box, interior_check
from tuner.design.worst_case import worst_inside
from tuner.gainfile import load_gain_file
from tuner.judge.command_noise import command_noise
from tuner.judge.spec import load_spec

REPO = Path(__file__).resolve().parents[1]


def _median_time(fn: object, runs: int) -> float:
    assert callable(fn)
    fn()  # warm-up: numba compile and caches
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--gains", type=Path, default=None, help="also time the gain files of this directory")
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    rig, spec = load_rig("paper"), load_spec()
    files = sorted((REPO / "tuner" / "examples").glob("*pitch*.json")) + sorted((REPO / "tuner" / "examples").glob("*yaw*.json"))
    if args.gains:
        files += sorted(p for p in args.gains.glob("*.json") if not p.name.startswith("roll-"))
    rows = []
    for f in files:
        gf = load_gain_file(f)
        law, req = gf.servo(), spec.requirements(gf.axis)
        bx = box(rig, gf.axis, spec.robustness)
        plants = [c.discrete(rig.sample_time) for c in scenarios(rig, gf.axis, spec.robustness)]
        t_i = _median_time(lambda: interior_check(law, rig, gf.axis, spec.robustness, req), args.runs)  # noqa: B023
        t_w = _median_time(lambda: worst_inside(law, bx, req, rig.sample_time), args.runs)  # noqa: B023
        t_n = _median_time(lambda: command_noise(law, plants, gf.axis != "yaw"), args.runs)  # noqa: B023
        rows.append((t_i, t_w, t_n))
        print(f"{f.name}: interior {t_i:.3f} s, search {t_w:.3f} s, noise {t_n:.3f} s ({len(plants)} scenarios)")
    med = [statistics.median(r[i] for r in rows) for i in range(3)]
    print(f"interior: {med[0]:.3f} s, search: {med[1]:.3f} s, noise: {med[2]:.3f} s")


if __name__ == "__main__":
    main()
