"""Margins of two trees side by side: the same laws on the same plants, every margin compared (issue 11, one implementation).

    PYTHONPATH=OLD python benchmarks/margins_agreement.py --out old.npz    # in each tree (its tuner.judge.margins)
    PYTHONPATH=NEW python benchmarks/margins_agreement.py --out new.npz
    python benchmarks/margins_agreement.py --compare old.npz new.npz

Laws: the paper's pitch LQR and PID scaled by 0.3-1.6 (up to the edge of instability), the paper's yaw PI, and 24
MPC laws from a Sobol pool of weights (:mod:`tuner.design.mpc_search`). Plants: the paper rig's pitch vertices
(66) and 2,000 interior pitch plants drawn by the sweep (uniform, ±30 %, seed 7); for the yaw PI, the yaw
vertices and 2,000 yaw draws. ``--compare`` prints, per margin, the largest relative difference (to the larger
of 1 and the value) and the pairs where one side finds a crossing the other does not.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

if os.path.dirname(os.path.abspath(__file__)) in sys.path:  # benchmarks/runtime.py would shadow the runtime package
    sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[1] / "tuner" / "examples"
NAMES = ("gain_margin_upper_db", "gain_margin_lower_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")


def _batches(axis: str):  # type: ignore[no-untyped-def]
    from plant.rig import load_rig
    from plant.uncertainty import scenarios
    from tuner.judge.evaluator import scenario_batch
    from tuner.judge.spec import load_spec
    from tuner.sweep.run import SweepOptions, plan_sweep
    from tuner.sweep.sampling import draw
    from tuner.sweep.zoh import scenario_batch as drawn_batch

    rig, spec = load_rig("paper"), load_spec()
    vertices = scenario_batch(scenarios(rig, axis, spec.robustness), 0.01)
    files = {"pitch": "paper-lqr-pitch.json", "yaw": "paper-pi-yaw.json"}
    plan = plan_sweep([EXAMPLES / files[axis]], rig, spec, SweepOptions(samples=2000, spread=0.3, seed=7, progress=False))
    space = plan.designs[0].space
    return vertices, drawn_batch(draw(space, 7, 0, 2000), space, 0.01)


def _laws():  # type: ignore[no-untyped-def]
    from scipy.stats import qmc

    from plant.rig import load_rig
    from plant.uncertainty import scenarios
    from runtime.laws import LQRGains, PIDGains
    from tuner.design.mpc_search import BOUNDS, MpcJudge
    from tuner.judge.evaluator import scenario_batch
    from tuner.judge.linear_law import linear_law, mpc_linear_law
    from tuner.judge.mpc_twin import prediction_model
    from tuner.judge.spec import load_spec

    out = []
    for f in (0.3, 0.6, 1.0, 1.3, 1.6):
        out.append(("pitch", linear_law(LQRGains((33.1 * f, 7.9 * f), 50.0 * f).servo(50.0), 0.01)))
        out.append(("pitch", linear_law(PIDGains(40.0 * f, 30.0 * f, 8.0 * f).servo(50.0), 0.01)))
    out.append(("yaw", linear_law(PIDGains(2.0, 1.0, 0.0).servo(50.0), 0.01)))
    rig, spec = load_rig("paper"), load_spec()
    batch = scenario_batch(scenarios(rig, "pitch", spec.robustness), 0.01)
    judge = MpcJudge(prediction_model(rig, "pitch"), batch, spec.requirements("pitch"), rig.u_max)
    theta = BOUNDS[:, 0] + (BOUNDS[:, 1] - BOUNDS[:, 0]) * qmc.Sobol(len(BOUNDS), scramble=True, seed=3).random(32)
    built = [m for m in (judge.built(row) for row in theta) if m is not None][:24]
    out += [("pitch", mpc_linear_law(m)) for m in built]
    return out


def run(path: str) -> None:
    import time

    from tuner.judge.margins import loop_margins

    batches = {axis: _batches(axis) for axis in ("pitch", "yaw")}
    rows, spent, pairs = [], 0.0, 0
    for axis, law in _laws():
        for b in batches[axis]:
            t = time.perf_counter()
            m = loop_margins(law, b)
            spent += time.perf_counter() - t
            pairs += len(b)
            rows.append(np.stack([m.value(n) for n in NAMES] + [m.stable.astype(float)], axis=1))
    np.save(path, np.concatenate(rows))
    print(f"{pairs} pairs, {spent:.2f} s in loop_margins ({spent / pairs * 1e6:.0f} us a pair)")


def compare(old: str, new: str) -> None:
    a, b = np.load(old), np.load(new)
    assert a.shape == b.shape
    print(f"{a.shape[0]} pairs, {int((a[:, 5] != b[:, 5]).sum())} disagree on stability")
    for j, name in enumerate(NAMES):
        x, y = a[:, j], b[:, j]
        missed = np.isinf(x) != np.isinf(y)
        both = np.isfinite(x) & np.isfinite(y)
        rel = np.abs(x[both] - y[both]) / np.maximum(1.0, np.abs(x[both]))
        print(f"{name}: largest relative difference {rel.max():.1e}, pairs with a crossing on one side only {int(missed.sum())}")


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--out")
    p.add_argument("--compare", nargs=2)
    args = p.parse_args()
    if args.compare:
        compare(*args.compare)
    else:
        run(args.out)
