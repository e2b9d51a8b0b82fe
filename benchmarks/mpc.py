"""Benchmark: the MPC's batched twin against OSQP per step, the MPC design's wall time, and the runtime's compute per tick.

- twin vs OSQP: the same work, the tuned law of a design (or a fixed tuning) on the 66 pitch
  scenarios for the spec's 5 s (501 ticks each): the compiled twin
  (:func:`tuner.judge.mpc_twin.evaluate_mpc`, exact box QP) in steps/s, against OSQP called per
  step through :class:`runtime.mpc.MpcLaw` (the runtime's law, judge settings) in steps/s;
  one run each, side by side, and their ratio. The twin's numba compilation is done before timing.
- design: the default `tune design` (every family, MPC included) in a subprocess, wall time to exit,
  and the MPC search's own ``design.wall_time`` per axis from its gain files (roll reuses pitch's
  search on the paper rig: 0 s).
- runtime: `tune deploy --sim` of MPC on pitch and roll and PI on yaw (lock-step, the nonlinear
  simulator, the default multistep profile), the loop's compute per tick p50/p99/max from the run
  log (wake to command sent, on this host), and the deploy summary's MPC lines.

Run: ``python benchmarks/mpc.py`` (prints one line per figure).
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))  # benchmarks/runtime.py would shadow the runtime package

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.mpc import JUDGE_SETTINGS, MpcGains
from runtime.runlog import read_log
from tuner.gainfile import load_gain_file
from tuner.judge.evaluator import scenario_batch
from tuner.judge.mpc_twin import evaluate_mpc
from tuner.judge.spec import load_spec


def osqp_steps(law: MpcGains, cases: list, step: float, ticks: int, ts: float) -> float:
    """Seconds to run the law on OSQP through every case for ``ticks`` ticks (the plant stepped in numpy)."""
    mpc = law.law(ts, settings=JUDGE_SETTINGS)
    started = time.perf_counter()
    for sc in cases:
        d = sc.discrete(ts)
        mpc.reset()
        x = np.zeros(d.phi.shape[0])
        us = np.zeros(ticks)
        for k in range(ticks):
            us[k] = mpc.step(float(d.cy @ x), float(d.cd @ x), step).u
            x = d.phi @ x + d.gamma * (us[k - d.delay] if k >= d.delay else 0.0)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", type=Path, help="a `tune design` output directory (default: run the default design now)")
    args = parser.parse_args()
    rig = load_rig("paper")
    req = load_spec(None).requirements("pitch")
    with tempfile.TemporaryDirectory() as tmp:
        out = args.gains
        if out is None:
            out = Path(tmp) / "gains"
            started = time.perf_counter()
            subprocess.run([sys.executable, "-m", "tuner", "design", "--out", str(out)], check=False, capture_output=True)
            print(f"default tune design (MPC included): {time.perf_counter() - started:.1f} s wall, to exit")
        for axis in ("pitch", "roll"):
            design = json.loads((out / f"{axis}-mpc.json").read_text())["design"]
            print(f"MPC design {axis}: {design['wall_time']:.1f} s (search, assessment, OSQP re-check)"
                  + (f", reused from {design['reused_from']}" if "reused_from" in design else ""))  # fmt: skip
        path = out / "pitch-mpc.json"
        law = load_gain_file(path).servo()
        assert isinstance(law, MpcGains)
        cases = scenarios(rig, "pitch")
        ticks = round(req.horizon / rig.sample_time) + 1
        batch = scenario_batch(cases, rig.sample_time)
        m = law.matrices(rig.sample_time)
        evaluate_mpc([m], batch, req.step, req.horizon)  # compile
        started = time.perf_counter()
        evaluate_mpc([m], batch, req.step, req.horizon)
        twin = time.perf_counter() - started
        osqp = osqp_steps(law, cases, req.step, ticks, rig.sample_time)
        steps = len(cases) * ticks
        print(f"twin {steps / twin:,.0f} steps/s, OSQP per step {steps / osqp:,.0f} steps/s, ratio {osqp / twin:.0f} "
              f"({len(cases)} scenarios x {ticks} ticks)")  # fmt: skip
        log = Path(tmp) / "run.csv"
        files = [str(out / f) for f in ("pitch-mpc.json", "roll-mpc.json", "yaw-pi.json")]
        proc = subprocess.run([sys.executable, "-m", "tuner", "deploy", *files, "--sim", "--log", str(log)],
                              capture_output=True, text=True, check=False)  # fmt: skip
        columns = read_log(log)
        run = columns["phase"] == "run"
        c = columns["compute_us"][run]
        print(f"runtime compute per tick (MPC on pitch and roll, PI on yaw; lock-step sim): p50 {np.percentile(c, 50):.0f} us, "
              f"p99 {np.percentile(c, 99):.0f} us, max {c.max():.0f} us over {run.sum()} ticks")  # fmt: skip
        for line in proc.stdout.splitlines():
            if line.startswith("mpc "):
                print(line)


if __name__ == "__main__":
    main()
