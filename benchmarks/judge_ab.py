"""The sweep's compiled robustness judge of two trees in one process, interleaved: CPU a scenario, outputs compared.

    PYTHONPATH=. python benchmarks/judge_ab.py --base /tmp/base-tree [--samples 8192] [--rounds 7] [--threads 1]

``--base`` is another checkout of the repository; its ``tuner/sweep/robust_kernel.py`` is loaded beside this tree's
(everything else, the draws, the ZOH and the tables, is this tree's), so both kernels judge the same packed
scenarios of the paper's pitch LQR-FF file (uniform, the default spread, seed 0). The rounds alternate base and
new; each prints the median and the least ``time.process_time`` per scenario (all numba threads summed). On a
shared machine two processes run minutes apart differ by 20 % or more; one process, interleaved, by a few per
cent, which is what a change of the judge's inner loops has to be measured against. It also asserts that both
trees' outputs (margins, command noise, stability) are the same to the last bit.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time
from importlib import resources
from pathlib import Path

if os.path.dirname(os.path.abspath(__file__)) in sys.path:  # benchmarks/runtime.py would shadow the runtime package
    sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import numba
import numpy as np

from benchmarks.isa import isa
from plant.rig import load_rig
from tuner.judge.spec import load_spec
from tuner.sweep import robust_kernel
from tuner.sweep.robustness import robust_judge
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import draw
from tuner.sweep.zoh import scenario_batch

GAIN_FILE = Path(str(resources.files("tuner") / "examples")) / "paper-lqr-ff-pitch.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", type=Path, required=True, help="another checkout of the repository")
    parser.add_argument("--samples", type=int, default=8192)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    source = args.base / "tuner" / "sweep" / "robust_kernel.py"
    spec = importlib.util.spec_from_file_location("robust_kernel_base", source)
    if spec is None or spec.loader is None or not source.is_file():
        print(f"--base: {args.base}: no tuner/sweep/robust_kernel.py there (expected a checkout of quadtune)")
        raise SystemExit(2)
    base = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = base  # dataclasses look their module up
    spec.loader.exec_module(base)
    numba.set_num_threads(args.threads)
    plan = plan_sweep([GAIN_FILE], load_rig("paper"), load_spec(), SweepOptions(samples=args.samples))
    design = plan.designs[0]
    batch = scenario_batch(draw(design.space, plan.seed, 0, args.samples), design.space, plan.sample_time)
    judge = robust_judge(design, plan)
    assert judge is not None and judge.tables is not None
    tables = judge.tables
    kernels = {"base": base.judge_batch, "new": robust_kernel.judge_batch}
    outs = {name: judge_batch(tables, batch) for name, judge_batch in kernels.items()}  # compiles or loads the caches
    same = np.array_equal(outs["base"], outs["new"], equal_nan=True)
    cpu: dict[str, list[float]] = {name: [] for name in kernels}
    for _ in range(args.rounds):
        for name, judge_batch in kernels.items():
            start = time.process_time()
            judge_batch(tables, batch)
            cpu[name].append((time.process_time() - start) / args.samples * 1e6)
    for name, values in cpu.items():
        print(f"{name}: CPU a scenario median {statistics.median(values):.2f} us, least {min(values):.2f} us")
    print(f"outputs {'identical' if same else 'DIFFER'}; {args.samples} scenarios, {args.threads} thread(s), "
          f"{args.rounds} rounds [{isa()}, load {os.getloadavg()[0]:.1f}]")  # fmt: skip
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
