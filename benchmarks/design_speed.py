"""Benchmark: wall time of `tune design` per design, of the default job and of a front, old and new side by side.

Each figure is `tune design ...` run as a user runs it, in a subprocess, from start to exit (imports and the
numba cache load included), with the design's quality read from its gain file (worst-case spec margin, worst
settling time over the scenarios, pass). ``--old DIR`` is an export of an older commit (``git archive <commit> |
tar -x -C DIR``), run with ``PYTHONPATH=DIR`` and its own numba cache: the old and the new tree alternate run by
run, so that both see the same load; medians and the new/old ratio are printed. Each tree is run once untimed
first so that its numba cache is compiled.

- ``design``: one design per (axis, family): ``tune design --axis A --controller C`` for pitch PID, LQR, LQR-FF,
  2DOF, MPC and yaw PI (roll is pitch's search on the paper rig);
- ``job``: the paper's 7 designs as one job (PID, LQR, LQR-FF on pitch and roll, PI on yaw: what `--controller all`
  was before the 2DOF and MPC joined it; :data:`PAPER_JOB`) and the default job (`tune design`, every family);
- ``front``: ``tune design --front N`` (every axis and family), the new tree only unless ``--front-old``.

Run: ``python benchmarks/design_speed.py --old /tmp/old`` (``--what design,job,front``; ``default``: the default job
alone). One line per figure.
"""

from __future__ import annotations

import os
import sys

sys.path.remove(os.path.dirname(os.path.abspath(__file__)))  # benchmarks/runtime.py would shadow the runtime package
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository: benchmarks.isa

import argparse
import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks.isa import isa

NEW = Path(__file__).resolve().parent.parent
DESIGNS = [("pitch", "pid"), ("pitch", "lqr"), ("pitch", "lqr-ff"), ("pitch", "2dof"), ("pitch", "mpc"), ("yaw", "pi")]


DEFAULT_FILES = ["pitch-robust-ff.json", "roll-robust-ff.json", "yaw-pi.json"]
"""The default job's recommended files on the paper rig, whose quality each run's line is followed by."""


PAPER_JOB = """
import sys
from pathlib import Path
from plant.rig import load_rig
from tuner.design.job import run_design_job
from tuner.judge.spec import load_spec
plan = [(a, c) for a in ("pitch", "roll") for c in ("pid", "lqr", "lqr-ff")] + [("yaw", "pi")]
run_design_job(load_rig("paper"), load_spec(None), plan, Path(sys.argv[1]), force=True)
"""
"""The paper's 7 designs as one job (the CLI's --controller takes one family or all), run as `tune design` runs it."""


CACHES: dict[Path, Path] = {}
"""Each tree's numba cache directory (``--old-cache``/``--new-cache``; default ``<tree>/.numba-cache``)."""


def tune(tree: Path, args: list[str], out: Path) -> float:
    """Seconds of `tune design ARGS --out OUT --force` run from ``tree`` (``args`` = ["paper"]: :data:`PAPER_JOB`)."""
    cache = CACHES.get(tree, tree / ".numba-cache")
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache), "OPENBLAS_NUM_THREADS": "1"}
    command = ["-c", PAPER_JOB, str(out)] if args == ["paper"] else ["-m", "tuner", "design", *args, "--out", str(out), "--force"]
    start = time.perf_counter()
    subprocess.run([sys.executable, *command], env=env, cwd=tree, check=False, capture_output=True)
    return time.perf_counter() - start


def quality(path: Path) -> str:
    """Spec margin, worst settling and pass of a gain file, as one phrase."""
    if not path.exists():
        return "no file"
    p = json.loads(path.read_text())["predicted"]
    disk = (p.get("margins") or {}).get("worst", {}).get("disk_margin", {}).get("value")
    extra = f", disk {disk:.3f}" if disk is not None else ""
    return (f"margin {p['margin']:.4f}, worst settling {p['worst']['settling_time']:.3f} s, peak u {p['worst']['peak_u']:.1f}"
            f"{extra}, {'pass' if p['pass'] else 'FAIL'}")  # fmt: skip


_WARM: set[Path] = set()


def load() -> str:
    return "load " + "/".join(f"{v:.1f}" for v in os.getloadavg())


def compare(name: str, trees: dict[str, Path], args: list[str], runs: int, files: list[str], tmp: Path) -> None:
    times: dict[str, list[float]] = {k: [] for k in trees}
    said = load()
    for k, tree in trees.items():  # compile each tree's numba cache (once): its first run, said as the cold figure
        if tree not in _WARM:
            cache = CACHES.get(tree, tree / ".numba-cache")
            cold = not cache.is_dir() or not any(cache.rglob("*.nbi"))
            first = tune(tree, args, tmp / f"{k}-warm")
            print(f"{name}: {k} first run {first:.1f} s ({'cold: an empty numba cache' if cold else 'cache already warm'})",
                  flush=True)  # fmt: skip
            _WARM.add(tree)
    for i in range(runs):
        for k, tree in trees.items():
            times[k].append(tune(tree, args, tmp / f"{k}-{i}"))
    said += f" .. {load()}"
    med = {k: statistics.median(v) for k, v in times.items()}
    parts = [f"{k} {med[k]:.1f} s ({', '.join(f'{t:.1f}' for t in v)})" for k, v in times.items()]
    ratio = f"; new/old {med['new'] / med['old']:.2f}" if "old" in med else ""
    print(f"{name}: {'; '.join(parts)}{ratio}; {said}; {isa()}, {os.cpu_count()} CPUs", flush=True)
    for f in files:
        print("    " + "; ".join(f"{k} {f}: {quality(tmp / f'{k}-0' / f)}" for k in trees), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, help="an export of the older tree to compare with")
    parser.add_argument("--new", type=Path, default=NEW, help="the tree to time (default: this one; an export keeps edits out)")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--what", default="design,job,front")
    parser.add_argument("--front", type=int, default=10, help="points per front")
    parser.add_argument("--front-old", action="store_true", help="also time the old tree's front (slow)")
    parser.add_argument("--old-cache", type=Path, help="the old tree's numba cache directory (default: <old>/.numba-cache)")
    parser.add_argument("--new-cache", type=Path, help="the new tree's numba cache directory (default: <new>/.numba-cache)")
    args = parser.parse_args()
    new = args.new.resolve()
    trees = {"old": args.old.resolve(), "new": new} if args.old else {"new": new}
    for key, cache in (("old", args.old_cache), ("new", args.new_cache)):
        if cache is not None and key in trees:
            CACHES[trees[key]] = cache.resolve()
    what = args.what.split(",")
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        if "design" in what:
            for axis, c in DESIGNS:
                compare(f"design {axis} {c}", trees, ["--axis", axis, "--controller", c], args.runs, [f"{axis}-{c}.json"],
                        tmp / f"{axis}-{c}")  # fmt: skip
        if "job" in what:
            compare("7-design job (pid, lqr, lqr-ff, pi)", trees, ["paper"], args.runs, [], tmp / "job7")
        if "job" in what or "default" in what:  # `tune design --out DIR`, what `make run` runs
            compare("default job (every family)", trees, [], args.runs, DEFAULT_FILES, tmp / "job")
        if "front" in what:
            chosen = trees if args.front_old else {"new": new}
            compare(f"front of {args.front} (every axis and family)", chosen, ["--front", str(args.front)], 1, [], tmp / "front")


if __name__ == "__main__":
    main()
