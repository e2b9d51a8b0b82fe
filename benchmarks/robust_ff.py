"""Benchmark: the robust-ff family's design time and its runtime tick, side by side with the MPC's and LQR-FF's.

- **design**: :func:`tuner.design.axis.design` of ``robust-ff`` and of ``mpc`` on the paper's pitch (default spec,
  66 scenarios), alternated in one run, ``--runs`` times each (the first of each family warms numba's cache and is
  dropped from the figures when ``--runs`` > 1). Wall time and the process's CPU time of each design.
- **tick**: the 100 Hz loop in lock-step on the in-process simulator (no sleeps), the default multistep on pitch and
  roll (10°, 5 s holds) and yaw (PI), with ``robust-ff`` on pitch and roll (a gain file given, or a law built from
  the shipped defaults' form), against the paper's LQR-FF. Compute per tick is wake-up to motor command sent.

Run: ``python benchmarks/robust_ff.py [--gains pitch-robust-ff.json] [--runs 3]``. The last line is
``robust-ff: design <S> s wall (<C> s CPU), mpc <M> s; tick p99 <P> us (lqr-ff <Q> us)``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from plant.rig import load_rig  # noqa: E402
from runtime.backends.sim_rig import SimRig  # noqa: E402
from runtime.clock import LockstepClock  # noqa: E402
from runtime.laws import LQRGains, PIDGains  # noqa: E402
from runtime.loop import LawSpec, Loop, Summary  # noqa: E402
from runtime.profile import multistep  # noqa: E402
from runtime.runlog import RunLog  # noqa: E402
from tuner.design.axis import design  # noqa: E402
from tuner.gainfile import load_gain_file  # noqa: E402
from tuner.judge.spec import load_spec  # noqa: E402


def timed_design(controller: str) -> tuple[float, float, bool, float]:
    """(wall s, CPU s, passed, worst settling s) of one design of ``controller`` on the paper's pitch."""
    rig, spec = load_rig(), load_spec(None)
    wall, cpu = time.perf_counter(), time.process_time()
    d = design(rig, spec, "pitch", controller)
    return time.perf_counter() - wall, time.process_time() - cpu, d.assessment.passed, d.assessment.worst["settling_time"]


def lockstep(laws: dict[str, LawSpec], log: Path) -> Summary:
    rig = load_rig()
    profile = multistep(
        {"pitch": (math.radians(10.0), 5.0), "roll": (math.radians(10.0), 5.0), "yaw": (math.radians(30.0), 15.0)}
    )
    clock = LockstepClock()
    return Loop(SimRig(rig, clock), clock, laws, profile, log=RunLog(log, overwrite=True)).run()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--gains", type=Path, help="a robust-ff gain file (pitch) for the tick; default: design one")
    parser.add_argument("--no-design", action="store_true", help="only the tick")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} cores")
    ours: list[tuple[float, float, bool, float]] = []
    mpc: list[tuple[float, float, bool, float]] = []
    if not args.no_design:
        for _ in range(args.runs):
            ours.append(timed_design("robust-ff"))
            mpc.append(timed_design("mpc"))
            print(f"  robust-ff {ours[-1][0]:.1f} s wall {ours[-1][1]:.1f} s CPU (pass {ours[-1][2]}, {ours[-1][3]:.3f} s); "
                  f"mpc {mpc[-1][0]:.1f} s wall {mpc[-1][1]:.1f} s CPU", flush=True)  # fmt: skip
        if args.runs > 1:
            ours, mpc = ours[1:], mpc[1:]
    if args.gains is not None:
        law = load_gain_file(args.gains).servo()
    else:
        law = design(load_rig(), load_spec(None), "pitch", "robust-ff").servo
    yaw = PIDGains(10.0, 50.0, 0.0).servo(50.0)
    lqr_ff = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)
    us = 1e6
    with tempfile.TemporaryDirectory() as tmp:
        ticks = {}
        for name, laws in (("robust-ff", {"pitch": law, "roll": law, "yaw": yaw}),
                           ("lqr-ff", {"pitch": lqr_ff, "roll": lqr_ff, "yaw": yaw})):  # fmt: skip
            runs = [lockstep(laws, Path(tmp) / f"{name}.csv") for _ in range(args.runs)]
            p50 = statistics.median(r.compute.p50 for r in runs) * us
            ticks[name] = (p50, statistics.median(r.compute.p99 for r in runs) * us)
            print(f"  tick {name}: p50 {p50:.0f} us, p99 {ticks[name][1]:.0f} us ({runs[0].ticks} ticks, {args.runs} runs)")
    wall = statistics.median(r[0] for r in ours) if ours else math.nan
    cpu = statistics.median(r[1] for r in ours) if ours else math.nan
    mpc_wall = statistics.median(r[0] for r in mpc) if mpc else math.nan
    print(f"robust-ff: design {wall:.1f} s wall ({cpu:.1f} s CPU), mpc {mpc_wall:.1f} s; "
          f"tick p99 {ticks['robust-ff'][1]:.0f} us (lqr-ff {ticks['lqr-ff'][1]:.0f} us)")  # fmt: skip


if __name__ == "__main__":
    main()
