"""Build quadtune's numba kernel cache at install (`make`), so that the first `tune design` or `tune sweep` is warm.

The kernels compile on first use and are cached on disk under a directory named by a hash of the sources
(:func:`tuner._key_numba_cache_by_source`), so a cache built right after an install is the one the commands load.
``python -m tuner.warm_cache`` runs a reduced default design job (every family of every axis, :data:`EFFORT` of each
search's budget, on one process: each kernel compiles once) and a short sweep of its recommended files, into a
temporary directory that is removed after; nothing else is written. Its designs are thrown away: it exists only
for what it compiles (about 80 s of CPU on a 2-core AVX2 machine, against ~30 s per process of a cold `tune design`).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["EFFORT", "main"]

EFFORT = 0.3
"""Share of each search's budget: large enough that the screens take the threaded kernels too (a screen of
8,192 x 0.3 candidates on 17 scenarios is above the evaluator's one-thread size), small enough to stay a warm-up."""


def main() -> None:
    """Compile every kernel a default design job and a sweep run (module docstring); one line on stdout when done."""
    from plant.rig import AXES, load_rig
    from tuner.design.job import controllers_for, run_design_job
    from tuner.judge.spec import load_spec

    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        gains = Path(tmp) / "gains"
        plan = [(a, c) for a in AXES for c in controllers_for(a, "all")]
        run_design_job(load_rig("paper"), load_spec(None), plan, gains, effort=EFFORT, jobs=1)
        sweep = [sys.executable, "-m", "tuner", "sweep", str(gains / "recommended.txt"), "--samples", "200", "--out",
                 str(Path(tmp) / "sweep")]  # fmt: skip
        subprocess.run(sweep, check=False, capture_output=True)  # a failing design still sweeps (exit 1): compiled
    print(f"quadtune: numba kernels compiled and cached in {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
