"""Benchmark: the whole default `tune design` against the same search done with python-control step responses.

- design: ``tune design`` with no options (paper rig, paper spec, default uncertainty set; PID, LQR,
  LQR-FF for pitch and roll, PI for yaw), run as a user runs it, in a subprocess, wall time from
  start to exit (imports and the numba cache load included), median of ``--runs`` runs.
- baseline: the same number of step responses the search simulated (the ``design.evaluations``
  recorded in each gain file; roll reuses the pitch search and is not counted twice), each done
  with python-control instead: the sampled loop built by :func:`tuner.judge.reference.control_loop` and
  simulated by ``control.forced_response``. Timed on ``--pairs`` (candidate, scenario) pairs per
  axis and **scaled** to that count; the time of the search's own bookkeeping, IPOPT and the
  certificate is not added to the baseline, so the baseline is a lower bound.

Run: ``python benchmarks/design.py`` (``make bench``). The last line is
``design: <S> s, baseline: <B> s, ratio: <R>``.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the CLI sets it; python-control's best case too
# A script's own directory comes first on sys.path, and benchmarks/runtime.py would shadow the runtime package.
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import argparse
import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks.isa import isa
from plant.rig import load_rig
from plant.uncertainty import scenarios
from tuner.gainfile import load_gain_file
from tuner.judge.reference import step_response
from tuner.judge.spec import load_spec


def run_design(out: Path) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "tuner", "design", "--out", str(out)], check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--pairs", type=int, default=60, help="python-control pairs timed per axis")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        times = [run_design(Path(tmp) / f"run{i}") for i in range(args.runs)]
        gains_dir = Path(tmp) / "run0"
        files = sorted(gains_dir.glob("*.json"))
        counts: dict[str, int] = {}
        for path in files:
            doc = json.loads(path.read_text())
            if doc["design"].get("reused_from"):
                continue
            counts[doc["axis"]] = counts.get(doc["axis"], 0) + int(doc["design"]["evaluations"])
        rig, spec = load_rig(), load_spec()
        per_response: dict[str, float] = {}
        for axis in counts:
            gf = load_gain_file(next(p for p in files if p.name.startswith(f"{axis}-")))
            req = spec.requirements(axis)
            cases = scenarios(rig, axis, spec.robustness)
            pairs = [cases[i % len(cases)] for i in range(args.pairs)]
            start = time.perf_counter()
            for sc in pairs:
                step_response(gf.servo(), sc, rig.sample_time, req.step, req.horizon)
            per_response[axis] = (time.perf_counter() - start) / len(pairs)
    design_time = statistics.median(times)
    baseline = sum(counts[a] * per_response[a] for a in counts)
    for a in counts:
        print(f"{a}: {counts[a]:,} step responses simulated; python-control {per_response[a] * 1e3:.2f} ms per response")
    print(f"tune design runs: {', '.join(f'{t:.1f}' for t in times)} s (median {design_time:.1f} s);"
          f" baseline scaled from {args.pairs} pairs per axis")  # fmt: skip
    print(
        f"design: {design_time:.1f} s, baseline: {baseline:.0f} s, ratio: {baseline / design_time:.0f}"
        f" [{isa()}, load {os.getloadavg()[0]:.1f}]"
    )


if __name__ == "__main__":
    main()
