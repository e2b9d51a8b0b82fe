"""Benchmark: the default `tune design` of an old tree and of this one, alternated; a line per run (wall, user CPU, load).

Each run is `benchmarks/design_speed.py`'s :func:`tune` (``python -m tuner design --out DIR --force`` with ``PYTHONPATH``
and ``NUMBA_CACHE_DIR`` per tree), no untimed first run: both caches must be warm already (the old tree's from its
``make``, this tree's a copy of a warm one whose kernel files are unchanged here).

Run: ``python benchmarks/design_pairs.py --old /tmp/s25d2-base --old-cache ~/.cache/quadtune/numba-<hash>
--new-cache /tmp/s25d2/nc --pairs 2``.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks.design_speed drops benchmarks/

import argparse
import time
from pathlib import Path

from benchmarks import design_speed
from benchmarks.isa import isa


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--old", type=Path, required=True)
    parser.add_argument("--old-cache", type=Path, required=True)
    parser.add_argument("--new-cache", type=Path, required=True)
    parser.add_argument("--pairs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("/tmp/design-pairs"))
    a = parser.parse_args()
    trees = {"old": a.old, "new": design_speed.NEW}
    design_speed.CACHES.update({a.old: a.old_cache, design_speed.NEW: a.new_cache})
    print(f"{isa()}, {os.cpu_count()} CPUs", flush=True)
    for i in range(a.pairs):
        for k, tree in trees.items():
            load, before = os.getloadavg()[0], os.times()
            wall = design_speed.tune(tree, [], a.out / f"{k}-{i}")
            after = os.times()
            print(f"pair {i + 1} {k}: {wall:.1f} s wall, user {after.children_user - before.children_user:.1f} s, "
                  f"load {load:.1f} -> {os.getloadavg()[0]:.1f}, {time.strftime('%H:%M:%S')}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
